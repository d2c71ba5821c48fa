"""Small mesh I/O helpers for the readers and the synthetic data (trimesh, vertex order preserved)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from contrack.core.errors import field_error


def load_mesh(
    path: str | Path, *, field: str, scale: float = 1.0, expected: str = "a triangle mesh"
) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V,3) float64, faces (F,3) int64) of a .ply / .obj file, in file order, times ``scale``.

    Raises:
        UserError: the file is missing or holds no triangle mesh.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise field_error(path, field, "file not found", expected)
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for bad files
        raise field_error(path, field, f"cannot read mesh ({exc})", expected) from None
    verts = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) == 0:
        raise field_error(path, field, "no vertices", expected)
    faces = faces.reshape(-1, 3)
    check_mesh(verts, faces, path, field)
    return verts * scale, faces


def check_mesh(vertices: np.ndarray, faces: np.ndarray, path: str | Path, field: str) -> None:
    """A triangle mesh read from a file: at least 4 finite vertices, a face, whole face indices in range."""
    if len(vertices) < 4 or len(faces) == 0:
        raise field_error(
            path, field, f"{len(vertices)} vertices, {len(faces)} faces", "a mesh with at least 4 vertices and 1 face"
        )
    if not np.isfinite(vertices).all() or (np.abs(vertices) > 1e6).any():
        raise field_error(path, field, "non-finite or huge vertex coordinates", "finite vertices")
    if not np.isfinite(faces).all() or (faces % 1 != 0).any() or faces.min() < 0 or faces.max() >= len(vertices):
        raise field_error(
            path, field, "face indices not whole numbers in range", f"vertex indices 0..{len(vertices) - 1}"
        )


def save_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """Write a .ply (binary) or .obj file, keeping vertex order."""
    import trimesh

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=False)
    mesh.export(path)
    return path


__all__ = ["load_mesh", "save_mesh"]
