"""``contrack bench contacts``: the exact 5 mm contact query against brute force on release meshes.

Frames/s per hand-object pair (778 points per frame) of the accelerated exact query on the largest release
mesh (GRAB cubemedium, ~108k faces) and on the coarse ARCTIC box part, against brute force on a subset of
frames in the same run (largest distance difference, label disagreements). The meshes are read from the
release clips (:func:`contrack.core.shared_data.shared_dir`).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from contrack.contacts.mesh_query import MeshQuery, brute_force_distance, sample_surface_points
from contrack.contacts.segments import vertex_contacts, world_to_object
from contrack.core.errors import UserError
from contrack.core.rotations import normalize, quat_to_matrix
from contrack.core.shared_data import shared_dir

MANO_VERTICES = 778
BENCH_OFFSETS_M = (-0.01, 0.03)
"""Query points: surface samples moved along the normal by U(-1 cm, +3 cm) (the anchor's workload)."""
BRUTE_SECONDS = 7.0
"""Default brute-force time per mesh: frames are checked one by one until this is spent (at least 2)."""


def _release_clip_dir() -> Path:
    clips = shared_dir() / "reference" / "clips" / "xhand"
    if not clips.is_dir() or not any(clips.glob("*.h5")):
        raise UserError(
            f"{clips}: release clips not found (the contacts bench reads its meshes from "
            "../shared/reference/clips/xhand; "
            "set CONTRACK_SHARED to the shared folder)"
        )
    return clips


def _mesh(path: Path, part: str) -> tuple[str, np.ndarray, np.ndarray]:
    """(name, vertices, faces) of one object track, e.g. ``grab_cubemedium``, ``arctic_box_part0``.

    Release file names read ``<dataset>-<subject>_<object>_<action>...-<robot>-<range>.h5``.
    """
    dataset, sequence = path.name.split("-")[:2]
    obj = sequence.split("_")[1] if "_" in sequence else sequence
    with h5py.File(path, "r") as f:
        g = f["object_tracks"][part]
        name = f"{dataset}_{obj}" + (f"_part{part}" if len(f["object_tracks"]) > 1 else "")
        return name, g["vertices"][()], g["faces"][()]


def bench_meshes() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The two bench meshes: the release mesh with most faces, and the coarser part of the ARCTIC box."""
    clips = sorted(_release_clip_dir().glob("*.h5"))
    largest, best = None, -1
    for path in clips:
        with h5py.File(path, "r") as f:
            for part in f["object_tracks"]:
                n = f["object_tracks"][part]["faces"].shape[0]
                if n > best:
                    largest, best = (path, part), n
    boxes = [p for p in clips if "arctic" in p.name and "box" in p.name]
    if largest is None or not boxes:
        raise UserError(f"{clips[0].parent}: no ARCTIC box clip among the release clips")
    parts = {}
    with h5py.File(boxes[0], "r") as f:
        for part in f["object_tracks"]:
            v, fa = f["object_tracks"][part]["vertices"][()].astype(np.float64), f["object_tracks"][part]["faces"][()]
            e = v[fa[:, [1, 2, 0]]] - v[fa]
            parts[part] = float(np.sqrt(np.einsum("fei,fei->fe", e, e).max()))
    coarse = max(parts, key=lambda name: parts[name])
    out = {}
    for path, part in (largest, (boxes[0], coarse)):
        name, v, f = _mesh(path, part)
        out[name] = (v, f)
    return out


def _random_poses(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-0.5, 0.5, size=(n, 3)), normalize(rng.normal(size=(n, 4)))


def bench_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    frames: int,
    brute_frames: int,
    threshold: float,
    brute_seconds: float = np.inf,
    seed: int = 0,
) -> dict[str, Any]:
    """Time the accelerated query (stage path: world -> object frame, batched contact labels) and brute force.

    Brute force runs on the first ``brute_frames`` frames, stopping early (after at least 2, or all when
    fewer) once ``brute_seconds`` are spent.
    """
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    query = MeshQuery(vertices, faces)
    setup = time.perf_counter() - t0
    local = sample_surface_points(vertices, faces, frames * MANO_VERTICES, BENCH_OFFSETS_M, rng)
    local = local.reshape(frames, MANO_VERTICES, 3)
    trans, quat = _random_poses(rng, frames)
    world = np.einsum("tij,tnj->tni", quat_to_matrix(quat), local) + trans[:, None]
    query.contact(local[0], threshold)  # warm-up
    t0 = time.perf_counter()
    labels = vertex_contacts(query, world_to_object(world, trans, quat), threshold)
    accel_s = time.perf_counter() - t0
    n_loop = min(frames, 100)
    t0 = time.perf_counter()
    for k in range(n_loop):
        query.contact(local[k], threshold)
    loop_s = time.perf_counter() - t0
    d_brute_frames: list[np.ndarray] = []
    t0 = time.perf_counter()
    while len(d_brute_frames) < min(brute_frames, frames):
        d_brute_frames.append(brute_force_distance(local[len(d_brute_frames)], vertices, faces))
        if len(d_brute_frames) >= 2 and time.perf_counter() - t0 > brute_seconds:
            break
    brute_s = time.perf_counter() - t0
    brute_frames = len(d_brute_frames)
    d_brute = np.concatenate(d_brute_frames)
    sub = local[:brute_frames].reshape(-1, 3)
    t0 = time.perf_counter()
    d_accel = query.distance(sub)
    dist_s = time.perf_counter() - t0
    truth = d_brute <= threshold
    label_dis = int(np.count_nonzero(labels[:brute_frames].reshape(-1) != truth))
    dist_dis = int(np.count_nonzero((d_accel <= threshold) != truth))
    return {
        "vertices": int(len(vertices)),
        "faces": int(len(faces)),
        "faces_subdivided": query.num_faces,
        "covering_radius_m": query.covering_radius,
        "setup_s": setup,
        "frames": frames,
        "fps_bvh": frames / accel_s,
        "fps_bvh_per_frame_calls": n_loop / loop_s,
        "fps_exact_distance": brute_frames / dist_s,
        "fps_bruteforce": brute_frames / brute_s,
        "bruteforce_frames": brute_frames,
        "max_abs_diff_m": float(np.max(np.abs(d_accel - d_brute))),
        "label_disagreements": label_dis,
        "distance_label_disagreements": dist_dis,
        "contact_fraction": float(truth.mean()),
    }


def _pin_one_core() -> str:
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"cpu {cpu}"
    return "not pinned"


def bench_contacts(frames: int, bruteforce_frames: int, threshold: float) -> dict[str, Any]:
    """The whole benchmark on one pinned core: per-mesh results and the worst figures (the JSON line).

    ``bruteforce_frames`` 0 checks as many frames by brute force as fit in :data:`BRUTE_SECONDS` per mesh.
    """
    if frames < 1:
        raise UserError(f"--frames: {frames} (expected >= 1)")
    meshes = bench_meshes()
    pinned = _pin_one_core()
    start = time.perf_counter()
    results = {}
    for name, (v, f) in meshes.items():
        if bruteforce_frames:
            results[name] = bench_mesh(v, f, frames, bruteforce_frames, threshold)
        else:
            results[name] = bench_mesh(v, f, frames, frames, threshold, brute_seconds=BRUTE_SECONDS)
    return {
        "fps_bvh": min(r["fps_bvh"] for r in results.values()),
        "fps_bruteforce": min(r["fps_bruteforce"] for r in results.values()),
        "max_abs_diff_m": max(r["max_abs_diff_m"] for r in results.values()),
        "label_disagreements": sum(
            r["label_disagreements"] + r["distance_label_disagreements"] for r in results.values()
        ),
        "method": "kd_band_exact (KD-tree band filter on a 5 mm subdivision + exact point-triangle distance)",
        "points_per_frame": MANO_VERTICES,
        "threshold_m": threshold,
        "single_core": pinned,
        "bench_seconds": time.perf_counter() - start,
        "meshes": results,
    }
