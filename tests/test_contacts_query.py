"""Exact point-to-mesh distance: analytic known answers, accelerated query == brute force."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import trimesh

from contrack.contacts.mesh_query import (
    MeshQuery,
    brute_force_distance,
    covering_radii,
    point_triangle_sq_distance,
    sample_surface_points,
    subdivide_mesh,
)

THR = 0.005
HALF = np.array([0.02, 0.03, 0.04])  # box half-extents (m)


def box_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A 4 x 6 x 8 cm box, 12 triangles (coarse: edges up to 10 cm)."""
    m = trimesh.creation.box(extents=2 * HALF)
    return np.asarray(m.vertices), np.asarray(m.faces)


def _box_points(distance: float) -> np.ndarray:
    """Points at exactly ``distance`` from the box surface: off a face, an edge and a corner, and inside."""
    unit = np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0)
    edge = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    return np.array(
        [
            [HALF[0] + distance, 0.003, -0.011],  # off the +x face
            [0.001, -HALF[1] - distance, 0.02],  # off the -y face
            [0.0, 0.0, HALF[2] + distance],  # off the +z face, above a diagonal of its triangulation
            [HALF[0], HALF[1], 0.01] + distance * edge,  # off the +x+y edge
            HALF * np.array([1, -1, 1]) + distance * unit * np.array([1, -1, 1]),  # off a corner
            [HALF[0] - distance, 0.0, 0.0],  # inside, `distance` below the +x face (others farther)
            [0.0, HALF[1] - distance, 0.005],  # inside, below the +y face
        ]
    )


@pytest.mark.parametrize("query_kind", ["accelerated", "brute"])
def test_box_4p9_mm_in_contact_5p1_mm_not(query_kind):
    v, f = box_mesh()
    q = MeshQuery(v, f)

    def dist(p):
        return q.distance(p) if query_kind == "accelerated" else brute_force_distance(p, v, f)

    near, far = _box_points(0.0049), _box_points(0.0051)
    np.testing.assert_allclose(dist(near), 0.0049, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dist(far), 0.0051, rtol=0, atol=1e-12)
    if query_kind == "accelerated":
        assert q.contact(near, THR).all()
        assert not q.contact(far, THR).any()
        # Inside points count only within the threshold of the surface (unsigned distance, documented).
        assert q.contact(np.array([[HALF[0] - 0.0049, 0, 0]]), THR).all()
        assert not q.contact(np.array([[HALF[0] - 0.0051, 0, 0]]), THR).any()


def test_sphere_4p9_mm_in_contact_5p1_mm_not():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    q = MeshQuery(v, f)
    # Along a vertex's radial direction the nearest surface point is that vertex (convex, symmetric fan).
    dirs = v[[0, 17, 101, 300]] / np.linalg.norm(v[[0, 17, 101, 300]], axis=1, keepdims=True)
    for d, label in ((0.0049, True), (0.0051, False)):
        pts = dirs * (0.04 + d)
        np.testing.assert_allclose(brute_force_distance(pts, v, f), d, rtol=0, atol=1e-12)
        np.testing.assert_allclose(q.distance(pts), d, rtol=0, atol=1e-12)
        assert (q.contact(pts, THR) == label).all()


def test_point_triangle_kernel_regions():
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    cases = {
        (0.2, 0.2, 0.3): 0.3**2,  # face region: height above the plane
        (-1.0, -1.0, 0.0): 2.0,  # vertex a
        (2.0, -0.5, 0.0): 1.0 + 0.25,  # vertex b
        (-0.5, 3.0, 1.0): 0.25 + 4.0 + 1.0,  # vertex c
        (0.5, -2.0, 0.0): 4.0,  # edge ab
        (-3.0, 0.5, 0.0): 9.0,  # edge ac
        (1.0, 1.0, 0.0): 0.5,  # edge bc
        (0.25, 0.25, 0.0): 0.0,  # on the triangle
    }
    p = np.array(list(cases))
    n = len(p)
    got = point_triangle_sq_distance(p, np.tile(a, (n, 1)), np.tile(b, (n, 1)), np.tile(c, (n, 1)))
    np.testing.assert_allclose(got, list(cases.values()), rtol=0, atol=1e-15)
    # A zero-area triangle is measured as its edges (here the segment from (0,0,0) to (2,0,0)).
    seg = point_triangle_sq_distance(
        np.array([[1.0, 1.0, 0.0], [3.0, 0.0, 0.0]]),
        np.zeros((2, 3)),
        np.tile([1.0, 0, 0], (2, 1)),
        np.tile([2.0, 0, 0], (2, 1)),
    )
    np.testing.assert_allclose(seg, [1.0, 1.0], rtol=0, atol=1e-15)


def test_subdivision_keeps_surface_and_bounds_cover():
    v, f = box_mesh()
    v2, f2 = subdivide_mesh(v, f, 0.005)
    assert len(f2) > 100 * len(f)
    edges = v2[f2[:, [1, 2, 0]]] - v2[f2]
    assert np.sqrt((edges**2).sum(-1)).max() <= 0.005 + 1e-12
    np.testing.assert_allclose(trimesh.Trimesh(v2, f2).area, trimesh.Trimesh(v, f).area, rtol=1e-12)
    # Covering radius really bounds the distance from any triangle point to its nearest corner.
    rng = np.random.default_rng(1)
    r = covering_radii(v2, f2)
    bary = rng.dirichlet([1, 1, 1], size=len(f2))
    pts = np.einsum("fk,fkj->fj", bary, v2[f2])
    nearest = np.min(np.linalg.norm(v2[f2] - pts[:, None], axis=2), axis=1)
    assert np.all(nearest <= r + 1e-15)


def _compare(v: np.ndarray, f: np.ndarray, n: int, offsets: tuple[float, float], seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = MeshQuery(v, f)
    pts = sample_surface_points(v, f, n, offsets, rng)
    pts = np.vstack([pts, rng.uniform(v.min(0) - 0.02, v.max(0) + 0.02, size=(n // 4, 3))])  # plus a loose cloud
    ref = brute_force_distance(pts, v, f)
    assert (ref <= THR).any() and (ref > THR).any()
    assert np.count_nonzero(q.contact(pts, THR) != (ref <= THR)) == 0
    assert np.abs(q.distance(pts) - ref).max() <= 1e-9
    capped = q.distance(pts, max_distance=0.01)
    within = ref <= 0.01
    assert np.abs(capped[within] - ref[within]).max() <= 1e-9
    assert np.isinf(capped[ref > 0.01 + 1e-12]).all()


def test_accelerated_equals_brute_force_coarse_nonconvex_mesh():
    # Annulus: non-convex, 10 cm-long thin triangles (the filter must subdivide), points inside and out.
    m = trimesh.creation.annulus(r_min=0.02, r_max=0.045, height=0.03, sections=10)
    _compare(np.asarray(m.vertices), np.asarray(m.faces), 3000, (-0.01, 0.03), seed=2)


def test_accelerated_equals_brute_force_fine_mesh():
    m = trimesh.creation.icosphere(subdivisions=4, radius=0.03)  # 5120 faces, ~2 mm edges
    _compare(np.asarray(m.vertices), np.asarray(m.faces), 1500, (-0.01, 0.03), seed=3)


def test_accelerated_equals_brute_force_release_arctic_box(release_clips):
    path = next(p for p in release_clips if "arctic" in p.name and "box" in p.name)
    with h5py.File(path, "r") as fh:
        v, f = fh["object_tracks/0/vertices"][()], fh["object_tracks/0/faces"][()]
    _compare(v.astype(np.float64), f, 1500, (-0.01, 0.03), seed=4)


def test_far_points_and_bad_meshes():
    v, f = box_mesh()
    q = MeshQuery(v, f)
    far = np.array([[1.0, 1.0, 1.0], [-2.0, 0.0, 0.0]])
    assert not q.contact(far, THR).any()
    np.testing.assert_allclose(q.distance(far), brute_force_distance(far, v, f), rtol=0, atol=1e-12)
    assert np.isinf(q.distance(far, max_distance=0.1)).all()
    assert q.contact(np.zeros((0, 3)), THR).shape == (0,)
    with pytest.raises(ValueError, match="faces"):
        MeshQuery(v, np.array([[0, 1, 99]]))
