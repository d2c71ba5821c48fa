"""Exact point-to-triangle-mesh distance and 5 mm contact queries.

Two ways to answer "how far is point p from the mesh surface":

* :func:`brute_force_distance`: every point against every triangle (vectorised numpy, float64). The
  ground truth for tests and the benchmark; 50-100 ns per point-triangle pair on this machine.
* :class:`MeshQuery`: an accelerated query that gives the *same* answers. It is a KD-tree band filter
  over the vertices of a copy of the mesh midpoint-subdivided until no edge is longer than ``max_edge``
  (default 5 mm; the surface is unchanged, so every bound below holds), plus the exact point-triangle
  kernel :func:`point_triangle_sq_distance` on the few candidates the filter leaves.

Why a KD band and not a BVH: both were measured on this machine (docs/contacts.md#distance-query).
python-fcl has no batched per-point call, so one ``fcl.distance`` per point costs 8-15 ms per 778-point
frame (68-120 frames/s); the KD band with an exact test on the band answered the 5 mm question at
500-640 frames/s with 0 disagreements on the same meshes. MuJoCo (convex hulls) and nearest-vertex-only
KD queries are wrong on non-convex or coarse meshes and are not used.

The bounds. Let d(p) be the distance from p to the surface and d_v(p) the distance to the nearest vertex
of the subdivided mesh. Vertices lie on the surface, so d <= d_v. Every surface point lies on some
triangle within that triangle's covering radius of one of its own corners, so d_v <= d + R, with R the
largest covering radius over the triangles (for each triangle min(circumradius, longest edge), see
:func:`covering_radii`). Hence:

* d_v <= t: certainly in contact (distance <= t);
* d_v > t + R: certainly not in contact;
* in between (the band): the exact kernel decides, on the triangles whose bounding sphere (centroid c_T,
  radius r_T) reaches within t of p, found with a second KD-tree over the triangle centroids.

Contact semantics: **unsigned** distance to the surface <= threshold, as the release's 5 mm surface
distance. A vertex that penetrates the object counts when it is within the threshold of the surface from
either side; a vertex deeper than the threshold inside the object does not. We keep it unsigned because
inside tests on the release meshes are not robust (ARCTIC parts are open, thin-walled shells: the
anchor measured wrong signs with ray parity and hull methods), and a penetrating finger segment crosses
the surface, so the vertices near the crossing still flag the segment.

Example:
    >>> q = MeshQuery(vertices, faces)                       # doctest: +SKIP
    >>> in_contact = q.contact(points, threshold=0.005)      # (N,) bool, exact
    >>> d = q.distance(points, max_distance=0.01)            # exact where <= 1 cm, inf beyond
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

DEFAULT_MAX_EDGE = 0.005
"""Subdivision edge length (m) for the band filter; 5 mm was fastest in the anchor measurements."""

_BOUND_EPS = 1e-9
"""Slack (m) added to the covering radius so float rounding can never move a point out of the band."""

MAX_SUBDIVIDED_FACES = 2_000_000
"""Cap on the subdivided copy's size (memory); coarser meshes get a longer subdivision edge."""

_DUAL_TREE_MIN_POINTS = 4000
"""From this many band points on, a dual-tree pair search beats per-point ball queries (measured)."""

_BRUTE_BLOCK = 1 << 16
"""Point-triangle pairs per block in the brute force (keeps temporaries in cache)."""


# ---- the exact kernel ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Triangles:
    """Per-triangle data the kernel needs: corner a, edges ab, ac and their dot products."""

    a: np.ndarray  # (F, 3)
    ab: np.ndarray  # (F, 3)
    ac: np.ndarray  # (F, 3)
    aa: np.ndarray  # (F,)  ab . ab
    bb: np.ndarray  # (F,)  ac . ac
    abac: np.ndarray  # (F,)  ab . ac
    degenerate: np.ndarray  # (F,) bool: zero area (handled as three segments)

    @staticmethod
    def build(vertices: np.ndarray, faces: np.ndarray) -> _Triangles:
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        ab, ac = b - a, c - a
        aa = np.einsum("ij,ij->i", ab, ab)
        bb = np.einsum("ij,ij->i", ac, ac)
        abac = np.einsum("ij,ij->i", ab, ac)
        area2 = aa * bb - abac * abac  # |ab x ac|^2
        scale = np.maximum(aa, bb)
        degenerate = area2 <= 1e-12 * scale * scale
        return _Triangles(a, ab, ac, aa, bb, abac, degenerate)

    def take(self, idx: np.ndarray) -> _Triangles:
        return _Triangles(*(getattr(self, k)[idx] for k in _FIELDS))

    def as_row(self) -> _Triangles:
        """The same triangles with a leading axis of 1, to broadcast against points (n, 1, 3)."""
        return _Triangles(*(getattr(self, k)[None] for k in _FIELDS))


_FIELDS = ("a", "ab", "ac", "aa", "bb", "abac", "degenerate")


def _segment_sq_distance(p: np.ndarray, a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Squared distance from points p to segments a + s d, s in [0, 1] (broadcast over leading dims)."""
    dd = np.sum(d * d, axis=-1)
    ap = p - a
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(dd > 0, np.clip(np.sum(ap * d, axis=-1) / dd, 0.0, 1.0), 0.0)
    diff = ap - s[..., None] * d
    return np.sum(diff * diff, axis=-1)


def _triangle_sq_distance(p: np.ndarray, tri: _Triangles) -> np.ndarray:
    """Squared distance, p (N, 3) against tri (N,) pairwise, or p (n, 1, 3) against tri (1, F) broadcast.

    Closest-point region classification after Ericson (Real-Time Collision Detection, 5.1.5): the
    barycentric parameters (v, w) of the closest point q = a + v ab + w ac are picked per Voronoi region
    (vertex, edge or face), then |p - q|^2 is formed from the difference vector (no cancellation).
    """
    apx = p[..., 0] - tri.a[..., 0]
    apy = p[..., 1] - tri.a[..., 1]
    apz = p[..., 2] - tri.a[..., 2]
    abx, aby, abz = tri.ab[..., 0], tri.ab[..., 1], tri.ab[..., 2]
    acx, acy, acz = tri.ac[..., 0], tri.ac[..., 1], tri.ac[..., 2]
    d1 = abx * apx + aby * apy + abz * apz  # ab . ap
    d2 = acx * apx + acy * apy + acz * apz  # ac . ap
    d3 = d1 - tri.aa  # ab . bp
    d4 = d2 - tri.abac  # ac . bp
    d5 = d1 - tri.abac  # ab . cp
    d6 = d2 - tri.bb  # ac . cp
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    with np.errstate(invalid="ignore", divide="ignore"):
        denom = va + vb + vc
        v = vb / denom  # face region
        w = vc / denom
        # Regions in reverse order of Ericson's tests, so the first test that holds wins.
        e43, e56 = d4 - d3, d5 - d6
        on = (va <= 0) & (e43 >= 0) & (e56 >= 0)  # edge bc
        t = e43 / (e43 + e56)
        v, w = np.where(on, 1.0 - t, v), np.where(on, t, w)
        on = (vb <= 0) & (d2 >= 0) & (d6 <= 0)  # edge ac
        v, w = np.where(on, 0.0, v), np.where(on, d2 / (d2 - d6), w)
        on = (d6 >= 0) & (d5 <= d6)  # vertex c
        v, w = np.where(on, 0.0, v), np.where(on, 1.0, w)
        on = (vc <= 0) & (d1 >= 0) & (d3 <= 0)  # edge ab
        v, w = np.where(on, d1 / (d1 - d3), v), np.where(on, 0.0, w)
        on = (d3 >= 0) & (d4 <= d3)  # vertex b
        v, w = np.where(on, 1.0, v), np.where(on, 0.0, w)
        on = (d1 <= 0) & (d2 <= 0)  # vertex a
        v, w = np.where(on, 0.0, v), np.where(on, 0.0, w)
    dx = apx - v * abx - w * acx
    dy = apy - v * aby - w * acy
    dz = apz - v * abz - w * acz
    return dx * dx + dy * dy + dz * dz


def _degenerate_sq_distance(p: np.ndarray, tri: _Triangles) -> np.ndarray:
    """Squared distance to zero-area triangles: the nearest of their three edges."""
    a, ab, ac = tri.a, tri.ab, tri.ac
    return np.minimum.reduce(
        [_segment_sq_distance(p, a, ab), _segment_sq_distance(p, a, ac), _segment_sq_distance(p, a + ab, ac - ab)]
    )


def _pair_sq_distance(p: np.ndarray, tri: _Triangles) -> np.ndarray:
    """Squared distance of paired points p (N, 3) and triangles tri (N,), degenerate triangles included."""
    out = _triangle_sq_distance(p, tri)
    bad = tri.degenerate
    if bad.any():
        out[bad] = _degenerate_sq_distance(p[bad], tri.take(np.flatnonzero(bad)))
    return out


def point_triangle_sq_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Exact squared distance from ``points`` (N, 3) to triangles (a, b, c), each (N, 3), pairwise.

    Float64; zero-area triangles are measured as their three edges.
    """
    p = np.asarray(points, dtype=np.float64)
    corners = np.stack([a, b, c], axis=1).astype(np.float64)  # (N, 3, 3)
    tri = _Triangles.build(corners.reshape(-1, 3), np.arange(3 * len(p)).reshape(-1, 3))
    return _pair_sq_distance(p, tri)


def brute_force_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Exact unsigned distance (N,) from every point to the mesh, testing every triangle (the reference)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = _Triangles.build(vertices, faces)
    good, bad = np.flatnonzero(~tri.degenerate), np.flatnonzero(tri.degenerate)
    best = np.full(len(p), np.inf)
    if len(p) == 0 or len(tri.a) == 0:
        return np.sqrt(best)
    if len(good):
        regular = tri.take(good)
        n_faces = len(good)
        face_block = min(n_faces, _BRUTE_BLOCK)
        pts_block = max(1, _BRUTE_BLOCK // face_block)
        for f0 in range(0, n_faces, face_block):
            block = regular.take(np.arange(f0, min(f0 + face_block, n_faces))).as_row()
            for i0 in range(0, len(p), pts_block):
                sl = slice(i0, i0 + pts_block)
                best[sl] = np.minimum(best[sl], _triangle_sq_distance(p[sl, None, :], block).min(axis=1))
    if len(bad):
        degen = tri.take(bad).as_row()
        pts_block = max(1, _BRUTE_BLOCK // len(bad))
        for i0 in range(0, len(p), pts_block):
            sl = slice(i0, i0 + pts_block)
            best[sl] = np.minimum(best[sl], _degenerate_sq_distance(p[sl, None, :], degen).min(axis=1))
    return np.sqrt(best)


# ---- mesh preparation -------------------------------------------------------------------------------


def subdivide_mesh(
    vertices: np.ndarray, faces: np.ndarray, max_edge: float, max_faces: int = MAX_SUBDIVIDED_FACES
) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint-subdivide until no edge exceeds ``max_edge`` (the surface is unchanged). Float64 vertices.

    When that would exceed about ``max_faces`` triangles (a huge coarse mesh), the edge length is raised
    so it does not; the query stays exact, only its band gets wider.
    """
    from trimesh.remesh import subdivide_to_size

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return v, f
    edges = v[f[:, [1, 2, 0]]] - v[f]
    longest = np.sqrt(np.max(np.einsum("fei,fei->fe", edges, edges), axis=1))
    if float(longest.max()) <= max_edge:
        return v, f
    estimate = float(np.sum(np.maximum(1.0, 2.0 * (longest / max_edge) ** 2)))
    if estimate > max_faces:
        max_edge *= float(np.sqrt(estimate / max_faces))
    v2, f2 = subdivide_to_size(v, f, max_edge=max_edge, max_iter=64)
    return np.asarray(v2, dtype=np.float64), np.asarray(f2, dtype=np.int64)


def covering_radii(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) an upper bound on how far any point of each triangle is from its nearest corner.

    min(circumradius R, longest edge). The distance to the nearest corner peaks, over the triangle, at a
    vertex of the corners' Voronoi diagram (the circumcentre, at distance R) or on an edge, where every
    point is within half that edge (a chord, so <= R) of an endpoint; and no two points of the triangle
    are farther apart than its longest edge. Degenerate triangles get their longest edge.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    la = np.linalg.norm(b - c, axis=1)
    lb = np.linalg.norm(c - a, axis=1)
    lc = np.linalg.norm(a - b, axis=1)
    twice_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    longest = np.maximum.reduce([la, lb, lc])
    with np.errstate(divide="ignore", invalid="ignore"):
        circum = np.where(twice_area > 0, la * lb * lc / (2.0 * twice_area), np.inf)
    return np.minimum(circum, longest)


# ---- the accelerated query ---------------------------------------------------------------------------


def _expand(lists: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flatten a ragged object array of index lists into (owner, index) pairs."""
    counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    owner = np.repeat(np.arange(len(lists)), counts)
    flat = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=int(counts.sum()))
    return owner, flat


def _min_per_owner(owner: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """(n,) minimum of ``values`` per owner index, +inf for owners with no value."""
    out = np.full(n, np.inf)
    np.minimum.at(out, owner, values)
    return out


class MeshQuery:
    """Exact distance and contact queries against one triangle mesh (object frame), built once per mesh.

    Args:
        vertices: (V, 3) mesh vertices (m).
        faces: (F, 3) vertex indices.
        max_edge: subdivide the copy used for the filter until no edge exceeds this (m).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, max_edge: float = DEFAULT_MAX_EDGE):
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
            raise ValueError(f"vertices: shape {vertices.shape} (expected (V, 3), V >= 1)")
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"faces: shape {faces.shape} (expected (F, 3), F >= 1)")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise ValueError(f"faces: index out of range [0, {len(vertices)})")
        if not np.isfinite(max_edge) or max_edge <= 0:
            raise ValueError(f"max_edge: {max_edge!r} (expected a positive length in m)")
        self.max_edge = float(max_edge)
        self.num_input_faces = len(faces)
        v, f = subdivide_mesh(vertices, faces, self.max_edge)
        used = np.unique(f)
        self.vertices, self.faces = v, f
        self._vertex_tree = cKDTree(v[used])
        self.covering_radius = float(np.max(covering_radii(v, f))) + _BOUND_EPS
        corners = v[f]  # (F, 3, 3)
        centroids = corners.mean(axis=1)
        self._centroid_tree = cKDTree(centroids)
        self._centroids = centroids
        self._face_radius = np.sqrt(np.max(np.sum((corners - centroids[:, None]) ** 2, axis=2), axis=1)) + _BOUND_EPS
        self._max_face_radius = float(self._face_radius.max())
        self._triangles = _Triangles.build(v, f)
        self.lower = v[used].min(axis=0)
        self.upper = v[used].max(axis=0)

    @property
    def num_faces(self) -> int:
        """Triangles after subdivision."""
        return len(self.faces)

    def _exact_min_sq(self, points: np.ndarray, reach: np.ndarray) -> np.ndarray:
        """Exact squared distance over the triangles whose bounding sphere comes within ``reach`` of each point.

        Exact wherever the true distance is <= reach; otherwise a value > reach^2 (or inf).
        """
        n = len(points)
        if n == 0:
            return np.zeros(0)
        if n >= _DUAL_TREE_MIN_POINTS and np.all(reach == reach[0]):
            # Many points, one radius: a dual-tree search gives the pairs straight from C (no Python lists).
            near = cKDTree(points).sparse_distance_matrix(
                self._centroid_tree, float(reach[0]) + self._max_face_radius, output_type="ndarray"
            )
            owner, face, centre_dist = near["i"].astype(np.int64), near["j"].astype(np.int64), near["v"]
        else:
            lists = self._centroid_tree.query_ball_point(points, reach + self._max_face_radius, return_sorted=False)
            owner, face = _expand(lists)
            centre_dist = np.linalg.norm(points[owner] - self._centroids[face], axis=1)
        keep = centre_dist - self._face_radius[face] <= reach[owner]
        owner, face = owner[keep], face[keep]
        d2 = _pair_sq_distance(points[owner], self._triangles.take(face))
        return _min_per_owner(owner, d2, n)

    def contact(self, points: np.ndarray, threshold: float) -> np.ndarray:
        """(N,) bool: unsigned distance from each point to the surface <= ``threshold`` (exact)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.zeros(len(p), dtype=bool)
        thr = float(threshold)
        near = np.flatnonzero(np.all((p >= self.lower - thr) & (p <= self.upper + thr), axis=1))
        if len(near) == 0:
            return out
        outer = thr + self.covering_radius
        d_v, _ = self._vertex_tree.query(p[near], k=1, distance_upper_bound=outer * (1 + 1e-12) + 1e-12)
        out[near[d_v <= thr]] = True
        band = near[(d_v > thr) & (d_v <= outer)]
        if len(band):
            d2 = self._exact_min_sq(p[band], np.full(len(band), thr))
            out[band] = d2 <= thr * thr
        return out

    def distance(self, points: np.ndarray, max_distance: float = np.inf) -> np.ndarray:
        """(N,) exact unsigned distance to the surface where it is <= ``max_distance``; +inf beyond it."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        cap = float(max_distance)
        bound = cap + self.covering_radius if np.isfinite(cap) else np.inf
        upper = bound * (1 + 1e-12) + 1e-12 if np.isfinite(bound) else np.inf
        d_v, _ = self._vertex_tree.query(p, k=1, distance_upper_bound=upper)
        out = np.full(len(p), np.inf)
        todo = np.flatnonzero(np.isfinite(d_v))
        if len(todo):
            reach = np.minimum(d_v[todo], cap)
            d = np.sqrt(self._exact_min_sq(p[todo], reach))
            out[todo] = np.where(d <= cap, d, np.inf)
        return out


def sample_surface_points(
    vertices: np.ndarray, faces: np.ndarray, n: int, offset_range: tuple[float, float], rng: np.random.Generator
) -> np.ndarray:
    """``n`` points on the surface (area-weighted), moved along the face normal by U(offset_range) (m).

    The benchmark's and tests' query points (the anchor's workload: U(-1 cm, +3 cm)).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    normal = np.cross(b - a, c - a)
    area = np.linalg.norm(normal, axis=1)
    face = rng.choice(len(f), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    bary = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
    on_surface = bary[:, :1] * a[face] + bary[:, 1:2] * b[face] + bary[:, 2:] * c[face]
    unit = normal[face] / np.maximum(area[face], 1e-300)[:, None]
    return on_surface + rng.uniform(*offset_range, size=n)[:, None] * unit
