"""Convex decomposition of object meshes (coacd), cached on disk.

:func:`convex_hulls` turns an object mesh into at most ``max_hulls`` convex pieces (each a vertex array
and a triangle array, in the object frame), the collision model of the object: the simulator's scene
(:mod:`contrack.sim.scene`) and the object-aware retargeting (:mod:`contrack.retarget.object_model`) both
collide the hand with them, so they live here, with the clip's object meshes, below both. A convex
mesh (watertight, genus 0, hull volume within ``convex_tolerance`` of the mesh volume) becomes its own hull
without running coacd. coacd runs in a child process (it aborts the process on some degenerate meshes;
that becomes one error line). Results are cached under :func:`cache_dir` keyed by a SHA-256 of the vertices,
the faces and the decomposition parameters, so building a clip's scene a second time takes seconds.

The cache folder is ``$CONTRACK_CACHE/hulls`` when ``CONTRACK_CACHE`` is set, else
``~/.cache/contrack/hulls``. Files are written atomically (``.npz``). trimesh is imported where it is
used, so that importing :class:`HullConfig` (part of the env configuration) stays light.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from contrack.core.atomic import atomic_path
from contrack.core.errors import UserError

if TYPE_CHECKING:
    import trimesh

Hull = tuple[np.ndarray, np.ndarray]
"""(vertices (V, 3) float64, faces (F, 3) int32) of one convex piece."""

_CACHE_VERSION = 2  # 2: genus and winding checked before a mesh is taken as convex


@dataclass(frozen=True)
class HullConfig:
    """Convex decomposition of object meshes (coacd), as the release: at most 8 hulls of at most 32 vertices.

    A watertight mesh whose convex hull has at most ``convex_tolerance`` more volume than the mesh is taken
    as convex and becomes one hull without running coacd (the DexterHand box and cylinder, the GRAB cube).
    """

    max_hulls: int = 8
    max_hull_vertices: int = 32  # release: hull vertex limit 32 (also MuJoCo ``maxhullvert``)
    threshold: float = 0.05  # coacd concavity threshold (coacd default)
    preprocess_resolution: int = 50  # coacd default
    resolution: int = 2000  # coacd default
    mcts_iterations: int = 150  # coacd default
    seed: int = 0
    convex_tolerance: float = 0.02


def cache_dir() -> Path:
    """Folder of the hull cache (``$CONTRACK_CACHE/hulls`` or ``~/.cache/contrack/hulls``)."""
    root = os.environ.get("CONTRACK_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "contrack"
    return base / "hulls"


def mesh_key(vertices: np.ndarray, faces: np.ndarray, config: HullConfig) -> str:
    """SHA-256 hex digest of the mesh (float32 vertices, uint32 faces) and the decomposition parameters."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype=np.float32).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.uint32).tobytes())
    params = {"version": _CACHE_VERSION, **dataclasses.asdict(config)}
    h.update(json.dumps(params, sort_keys=True).encode())
    return h.hexdigest()


def is_convex(mesh: trimesh.Trimesh, tolerance: float) -> bool:
    """Watertight, of genus 0, and its convex hull adds at most ``tolerance`` (relative) volume.

    The volume is taken after making the face winding consistent (on a copy): a mesh with some faces
    wound the other way reports a wrong volume, larger than its hull's (the DexterHand ring does), and a
    ring (Euler number 0) is never convex whatever its volumes say.
    """
    import trimesh

    if not mesh.is_watertight or mesh.euler_number != 2:
        return False
    oriented = mesh.copy()
    trimesh.repair.fix_normals(oriented)
    volume = abs(float(oriented.volume))
    if volume <= 0:
        return False
    return float(oriented.convex_hull.volume) <= (1.0 + tolerance) * volume


def _hull_of(points: np.ndarray) -> Hull:
    import trimesh

    hull = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
    return np.asarray(hull.vertices, dtype=np.float64), np.asarray(hull.faces, dtype=np.int32)


_COACD_CHILD = """
import json, sys
import numpy as np
import coacd
src, dst, params = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
with np.load(src) as z:
    mesh = coacd.Mesh(z["vertices"], z["faces"])
coacd.set_log_level("error")
parts = coacd.run_coacd(mesh, **params)
np.savez(dst, count=len(parts), **{f"{k}{i}": np.asarray(a) for i, p in enumerate(parts) for k, a in zip("vf", p)})
"""


def _isolated_coacd(vertices: np.ndarray, faces: np.ndarray, config: HullConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    """coacd on one mesh, in a child Python process: coacd aborts the whole process (a C++ assertion) on some
    degenerate meshes, which becomes one UserError line here instead of killing the command."""
    params = {
        "threshold": config.threshold,
        "max_convex_hull": config.max_hulls,
        "preprocess_resolution": config.preprocess_resolution,
        "resolution": config.resolution,
        "mcts_iterations": config.mcts_iterations,
        "decimate": True,
        "max_ch_vertex": config.max_hull_vertices,
        "seed": config.seed,
    }
    with tempfile.TemporaryDirectory(prefix="contrack-coacd-") as folder:
        src, dst = Path(folder) / "mesh.npz", Path(folder) / "hulls.npz"
        np.savez(src, vertices=vertices, faces=faces)
        proc = subprocess.run(
            [sys.executable, "-c", _COACD_CHILD, str(src), str(dst), json.dumps(params)],
            capture_output=True,
            text=True,
            check=False,
        )
        if proc.returncode != 0 or not dst.is_file():
            how = f"killed by signal {-proc.returncode}" if proc.returncode < 0 else f"exit {proc.returncode}"
            last = (proc.stderr.strip().splitlines() or [""])[-1][:200]
            raise UserError(
                f"object mesh ({len(vertices)} vertices, {len(faces)} faces): the convex decomposition (coacd) failed "
                f"({how}{': ' + last if last else ''}) "
                "(expected a mesh coacd can decompose: a corrupted or degenerate mesh?)"
            )
        with np.load(dst) as z:
            return [(z[f"v{i}"], z[f"f{i}"]) for i in range(int(z["count"]))]


def decompose(vertices: np.ndarray, faces: np.ndarray, config: HullConfig) -> list[Hull]:
    """Run the decomposition (no cache): one hull for a convex mesh, else coacd with ``config``."""
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=False)
    with np.errstate(invalid="ignore", divide="ignore"):  # a degenerate (zero-volume) mesh is simply not convex
        convex = is_convex(mesh, config.convex_tolerance)
    if convex:
        return [_hull_of(mesh.vertices)]
    parts = _isolated_coacd(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32), config)
    hulls = [_hull_of(v) for v, _f in parts if len(v) >= 4]
    if not hulls:  # degenerate input: fall back to the hull of the whole mesh
        hulls = [_hull_of(mesh.vertices)]
    return hulls[: config.max_hulls]


def convex_hulls(
    vertices: np.ndarray, faces: np.ndarray, config: HullConfig | None = None, use_cache: bool = True
) -> list[Hull]:
    """The convex pieces of a mesh, from the cache when present (computed and stored otherwise)."""
    config = config or HullConfig()
    key = mesh_key(vertices, faces, config)
    path = cache_dir() / f"{key}.npz"
    if use_cache and path.is_file():
        try:
            with np.load(path) as z:
                n = int(z["count"])
                return [(z[f"v{i}"].astype(np.float64), z[f"f{i}"].astype(np.int32)) for i in range(n)]
        except (OSError, KeyError, ValueError):
            pass  # unreadable cache entry: recompute and overwrite
    hulls = decompose(vertices, faces, config)
    if use_cache:
        arrays: dict[str, np.ndarray] = {"count": np.array(len(hulls))}
        for i, (v, f) in enumerate(hulls):
            arrays[f"v{i}"], arrays[f"f{i}"] = v, f
        with atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, allow_pickle=False, **arrays)
    return hulls
