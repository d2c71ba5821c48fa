"""Signed distance and penetration depth of the robot hand's collision primitives against object meshes (python-fcl).

Each hand collision geom of our MuJoCo model (capsules and boxes, :data:`contrack.robot.spec.COLLISION_LINK_SUFFIXES`)
is written as a *core* swept by a ball: a capsule is its axis segment swept by its radius ``r``, a box the
box shrunk by its smallest half extent ``r`` (a rectangle or a smaller box) swept by ``r`` (a rounded box:
the same on faces, rounded at edges and corners). Each object mesh becomes an ``fcl.BVHModel`` (winding
made consistent and outward by trimesh first). Per frame, geom and object:

1. a bounding-sphere test rejects far pairs (vectorised over all frames);
2. ``fcl.distance`` gives the distance ``d`` from the core to the mesh surface and the nearest points. If
   ``d > 0`` the core does not cross the surface, so it lies wholly outside or wholly inside. On a closed
   mesh the side is read off the nearest point with the **pseudo-normal** of the mesh feature it lies on
   (the face normal inside a triangle, the sum of the two face normals on an edge, the angle-weighted
   normal at a vertex), which is exact for a closed, consistently oriented mesh wherever the nearest point
   falls. On an open mesh (holes) the generalised winding number of the point decides (0.5 threshold),
   which degrades gracefully where the surface has gaps. Outside, the signed distance is ``d - r``;
3. a core that crosses the surface or lies inside: the depth is ``r`` plus the largest inside distance of
   any core point, ``max_p -sdf(p)``. The signed distance ``sdf`` of a point is one ``fcl.distance`` to a
   point sphere plus the pseudo-normal side test. ``-sdf`` is 1-Lipschitz, so the maximum over the core is
   found by a grid whose cells are refined where the bound ``value + covering radius`` can still beat the
   best value by more than :data:`DEPTH_RESOLUTION`. Refining at most :data:`MAX_REFINED_CELLS` cells
   per round (the deepest samples) keeps a flat inside distance (a finger lying in a face) cheap; the
   result is never deeper than the truth.

The signed distance of a primitive is then ``d - r`` (clear, positive) or ``-depth`` (penetrating). A
capsule 3 mm into a face reads 3 mm; a capsule sunk diagonally past an edge reads its true depth, not its
depth below one face's plane. On an open mesh "inside" has no exact meaning; the winding number is the
usual robust stand-in. ``docs/retargeting_quality.md`` compares this
meter with MuJoCo's distances to the simulator's convex hulls on the release clips, and explains what
the previous version of this meter got wrong (face-normal side test at edges and vertices, plane depth of
crossing cores).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import fcl
import mujoco
import numpy as np
import trimesh

CORE_EPS = 1e-9
"""Radius / thickness (m) of the degenerate core shapes given to fcl."""


@dataclass(frozen=True)
class Primitive:
    """A robot collision primitive in its geom frame: a capsule along local z or a box.

    ``half`` is (half-length, radius) for a capsule and the three half extents for a box.
    """

    kind: str  # "capsule" | "box"
    half: np.ndarray

    @property
    def bounding_radius(self) -> float:
        return float(self.half.sum()) if self.kind == "capsule" else float(np.linalg.norm(self.half))

    @property
    def radius(self) -> float:
        """The sweep radius ``r`` of the core."""
        return float(self.half[1]) if self.kind == "capsule" else float(self.half.min())

    @property
    def core_half(self) -> np.ndarray:
        """Half extents of the core: (half-length,) for a capsule, the shrunk box for a box."""
        return self.half[:1].copy() if self.kind == "capsule" else self.half - self.half.min()

    def core_geometry(self) -> fcl.CollisionGeometry:
        if self.kind == "capsule":
            return fcl.Capsule(CORE_EPS, float(2.0 * self.half[0]))
        return fcl.Box(*np.maximum(2.0 * self.core_half, CORE_EPS).tolist())

    def core_lowest(self, normals: np.ndarray, center: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """``min_p n . p`` over the core for each row of ``normals`` (N, 3), world frame."""
        local = normals @ rot  # n in the geom frame
        c = normals @ center
        if self.kind == "capsule":
            return c - np.abs(local[:, 2]) * self.half[0]
        return c - np.abs(local) @ self.core_half


def primitives_of(model: mujoco.MjModel, geom_ids: Sequence[int] | np.ndarray) -> list[Primitive]:
    """Descriptions of MuJoCo capsule / box geoms (capsule axis = geom z, as in MuJoCo)."""
    out = []
    for g in geom_ids:
        size = np.asarray(model.geom_size[g], dtype=np.float64)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            out.append(Primitive("capsule", np.array([size[1], size[0]])))
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            out.append(Primitive("box", size.copy()))
        else:
            raise ValueError(f"geom {g}: only capsules and boxes are supported")
    return out


@dataclass
class MeshCollider:
    """One object mesh as an fcl BVH (object frame) with the pseudo-normals of its faces, edges and vertices."""

    bvh: fcl.CollisionObject
    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3)
    normals: np.ndarray  # (F, 3) outward face normals
    edge_normals: np.ndarray  # (F, 3, 3): pseudo-normal of edge (f[k], f[k+1]) of each face
    vertex_normals: np.ndarray  # (V, 3) angle-weighted pseudo-normals
    boundary_vertices: np.ndarray  # (V,) bool: on an edge with one face (the rim of an open mesh)
    center: np.ndarray  # (3,)
    radius: float
    hull_planes: np.ndarray  # (P, 4): outward unit normal n and offset c of the convex hull, n . x <= c inside
    _corner_cache: np.ndarray | None = None

    @classmethod
    def from_mesh(cls, vertices: np.ndarray, faces: np.ndarray) -> MeshCollider:
        mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=True)
        mesh.fix_normals()
        v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        model = fcl.BVHModel()
        model.beginModel(len(v), len(f))
        model.addSubModel(v, f)
        model.endModel()
        normals = np.asarray(mesh.face_normals, np.float64)
        edge_ids = np.asarray(mesh.faces_unique_edges, np.int64)  # (F, 3): edges (f0 f1), (f1 f2), (f2 f0)
        per_edge = np.zeros((len(mesh.edges_unique), 3))
        np.add.at(per_edge, edge_ids.reshape(-1), np.repeat(normals, 3, axis=0))
        per_vertex = np.zeros((len(v), 3))
        np.add.at(
            per_vertex, f.reshape(-1), (np.asarray(mesh.face_angles)[..., None] * normals[:, None]).reshape(-1, 3)
        )
        faces_per_edge = np.bincount(edge_ids.reshape(-1), minlength=len(mesh.edges_unique))
        boundary_vertices = np.zeros(len(v), bool)
        boundary_vertices[np.asarray(mesh.edges_unique)[faces_per_edge == 1].reshape(-1)] = True
        center = 0.5 * (v.min(axis=0) + v.max(axis=0))
        hull = mesh.convex_hull
        hull_n = np.asarray(hull.face_normals, np.float64)
        hull_c = np.einsum("fi,fi->f", hull_n, np.asarray(hull.vertices)[np.asarray(hull.faces)[:, 0]])
        return cls(
            bvh=fcl.CollisionObject(model, fcl.Transform()),
            vertices=v,
            faces=f,
            normals=normals,
            edge_normals=per_edge[edge_ids],
            vertex_normals=per_vertex,
            boundary_vertices=boundary_vertices,
            hull_planes=np.c_[hull_n, hull_c],
            center=center,
            radius=float(np.linalg.norm(v - center, axis=1).max()),
        )

    @property
    def is_closed(self) -> bool:
        return not self.boundary_vertices.any()

    def outside(self, face: int, near: np.ndarray, point: np.ndarray) -> bool:
        """Whether ``point`` (object frame) is outside, given its nearest surface point ``near`` on ``face``.

        On a closed mesh the pseudo-normal of the feature ``near`` lies on decides (exact). An open mesh
        (holes; measured on three ARCTIC objects) has no such guarantee, not even away from its rims (a
        folded sheet gives an edge two opposite normals); there the generalised winding number decides.
        """
        if not self.is_closed:
            return bool(self.outside_hull(point[None])[0] or self.winding_number(point[None])[0] < 0.5)
        a, b, c = self.vertices[self.faces[face]]
        bary = _barycentric(near, a, b, c)
        small = bary < BARYCENTRIC_EPS
        if small.sum() >= 2:  # at a corner: the vertex whose weight is not small
            normal = self.vertex_normals[self.faces[face][int(np.argmax(bary))]]
        elif small.any():  # on the edge opposite the small weight: corner k -> edge (k+1, k+2)
            normal = self.edge_normals[face][(int(np.argmin(bary)) + 1) % 3]
        else:
            normal = self.normals[face]
        return float(normal @ (point - near)) >= 0.0

    def outside_hull(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: outside the mesh's convex hull (so certainly outside the mesh), 1 um tolerance."""
        n, c = self.hull_planes[:, :3], self.hull_planes[:, 3]
        return (np.asarray(points) @ n.T - c > 1e-6).any(axis=1)

    def winding_number(self, points: np.ndarray) -> np.ndarray:
        """(N,) generalised winding numbers of ``points`` (N, 3) (1 inside a closed outward mesh, 0 outside;
        robust to holes), the solid angle of every triangle summed (in blocks of points)."""
        points = np.atleast_2d(points)
        out = np.empty(len(points))
        block = max(1, WINDING_BLOCK // max(len(self.faces), 1))
        for i in range(0, len(points), block):
            tri = self._corners[None] - points[i : i + block, None, None, :]  # (n, F, 3, 3)
            a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
            la, lb, lc = (np.sqrt(np.einsum("nfi,nfi->nf", x, x)) for x in (a, b, c))
            det = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
            den = (
                la * lb * lc
                + np.einsum("nfi,nfi->nf", a, b) * lc
                + np.einsum("nfi,nfi->nf", b, c) * la
                + np.einsum("nfi,nfi->nf", c, a) * lb
            )
            out[i : i + block] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
        return out

    @property
    def _corners(self) -> np.ndarray:
        if self._corner_cache is None:
            self._corner_cache = self.vertices[self.faces]
        return self._corner_cache


WINDING_BLOCK = 1 << 18
"""Point-triangle pairs per block of the winding-number sum."""

BARYCENTRIC_EPS = 1e-7
"""A nearest point with a barycentric weight below this lies on an edge (one weight) or a vertex (two)."""

DEPTH_RESOLUTION = 5e-5
"""The depth of a crossing core is refined until no cell can add more than this (m)."""

COARSE_SPACING = 0.004
"""Grid spacing (m) of the first pass over a crossing core."""

MAX_REFINED_CELLS = 4
"""Cells refined per round (the deepest samples); more only where the inside distance is flat."""


def _barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    ab, ac, ap = b - a, c - a, p - a
    d00, d01, d11 = ab @ ab, ab @ ac, ac @ ac
    d20, d21 = ap @ ab, ap @ ac
    den = d00 * d11 - d01 * d01
    if den <= 0.0:  # degenerate triangle: treat the point as at the nearest corner
        w = np.zeros(3)
        w[int(np.argmin([np.linalg.norm(p - x) for x in (a, b, c)]))] = 1.0
        return w
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return np.array([1.0 - v - w, v, w])


class PenetrationMeter:
    """Per-frame signed distance and penetration depth of robot primitives against object meshes.

    Args:
        primitives: the robot primitives (G).
        meshes: (vertices, faces) per object (O), object frame.
    """

    def __init__(self, primitives: Sequence[Primitive], meshes: Sequence[tuple[np.ndarray, np.ndarray]]):
        self.primitives = list(primitives)
        self._cores = [fcl.CollisionObject(p.core_geometry(), fcl.Transform()) for p in self.primitives]
        self.meshes = [MeshCollider.from_mesh(v, f) for v, f in meshes]
        self._point = fcl.CollisionObject(fcl.Sphere(CORE_EPS), fcl.Transform())
        self._distance = fcl.DistanceRequest(enable_nearest_points=True)

    def depth(
        self,
        geom_pos: np.ndarray,
        geom_rot: np.ndarray,
        object_pos: np.ndarray,
        object_rot: np.ndarray,
    ) -> np.ndarray:
        """(T, G) deepest penetration (m, >= 0) of each primitive into any object.

        Args:
            geom_pos, geom_rot: (T, G, 3), (T, G, 3, 3) primitive poses in world.
            object_pos, object_rot: (T, O, 3), (T, O, 3, 3) object poses in world.
        """
        sd = self.signed_distance(geom_pos, geom_rot, object_pos, object_rot, max_distance=0.0)
        return np.maximum(-sd, 0.0).max(axis=2) if sd.shape[2] else np.zeros(sd.shape[:2])

    def signed_distance(
        self,
        geom_pos: np.ndarray,
        geom_rot: np.ndarray,
        object_pos: np.ndarray,
        object_rot: np.ndarray,
        max_distance: float = 0.01,
    ) -> np.ndarray:
        """(T, G, O) signed distance (m) of each primitive to each object: the gap when clear, minus the
        penetration depth when not; ``inf`` where the gap is larger than ``max_distance``."""
        T, G = geom_pos.shape[:2]
        O = len(self.meshes)
        out = np.full((T, G, O), np.inf)
        radii = np.array([p.bounding_radius for p in self.primitives])
        for o, mesh in enumerate(self.meshes):
            centers = np.einsum("tij,j->ti", object_rot[:, o], mesh.center) + object_pos[:, o]
            reach = mesh.radius + radii[None] + max(max_distance, 0.0)
            near = np.linalg.norm(geom_pos - centers[:, None], axis=-1) <= reach
            for t, g in zip(*np.nonzero(near)):
                # the primitive in the object frame
                rot = object_rot[t, o].T @ geom_rot[t, g]
                pos = object_rot[t, o].T @ (geom_pos[t, g] - object_pos[t, o])
                sd = self._pair_signed_distance(g, pos, rot, mesh)
                out[t, g, o] = sd if sd <= max_distance else np.inf
        return out

    def point_signed_distance(
        self, mesh: MeshCollider, points: np.ndarray, anchors: tuple[np.ndarray, np.ndarray] | None = None
    ) -> np.ndarray:
        """(N,) signed distance (m, negative inside) of object-frame points to ``mesh``.

        ``anchors`` (points (M, 3), their signed distances (M,)) lend their side to every point closer to
        them than their distance to the surface (no surface lies between): on an open mesh that saves the
        winding number of most refined samples.
        """
        points = np.asarray(points, np.float64)
        dist, faces, near = np.empty(len(points)), np.empty(len(points), int), np.empty_like(points)
        mesh.bvh.setTransform(fcl.Transform())
        for i, p in enumerate(points):
            self._point.setTranslation(p)
            result = fcl.DistanceResult()
            dist[i] = max(fcl.distance(mesh.bvh, self._point, self._distance, result), 0.0) + CORE_EPS
            faces[i], near[i] = result.b1, result.nearest_points[0]
        if mesh.is_closed:
            outside = np.array([mesh.outside(f, n, p) for f, n, p in zip(faces, near, points)], bool)
            return np.where(outside, dist, -dist)
        sign = np.zeros(len(points))
        sign[mesh.outside_hull(points)] = 1.0
        if anchors is not None and len(anchors[0]):
            apts, asd = anchors
            gap = np.linalg.norm(points[:, None] - apts[None], axis=-1)
            lend = gap < np.abs(asd)[None]
            has = (sign == 0) & lend.any(axis=1)
            sign[has] = np.sign(asd[np.argmax(lend[has], axis=1)])
        for i in np.flatnonzero(sign == 0):  # the rest: a winding number, lent on to the points it covers
            if sign[i] != 0:
                continue
            sign[i] = 1.0 if mesh.winding_number(points[i : i + 1])[0] < 0.5 else -1.0
            cover = (sign == 0) & (np.linalg.norm(points - points[i], axis=1) < dist[i])
            sign[cover] = sign[i]
        return sign * dist

    def _pair_signed_distance(self, g: int, pos: np.ndarray, rot: np.ndarray, mesh: MeshCollider) -> float:
        prim, core = self.primitives[g], self._cores[g]
        r = prim.radius
        core.setTransform(fcl.Transform(rot, pos))
        mesh.bvh.setTransform(fcl.Transform())
        result = fcl.DistanceResult()
        dist = fcl.distance(mesh.bvh, core, self._distance, result)
        if dist > 0.0:
            on_mesh, on_core = np.asarray(result.nearest_points[0]), np.asarray(result.nearest_points[1])
            if mesh.outside(result.b1, on_mesh, on_core):
                return dist - r
        # The core crosses the surface or lies inside: r plus the deepest inside distance of a core point.
        return -(r + max(self._deepest(prim, pos, rot, mesh), 0.0))

    def _deepest(self, prim: Primitive, pos: np.ndarray, rot: np.ndarray, mesh: MeshCollider) -> float:
        """``max_p -sdf(p)`` over the core (object frame): a grid, then cells refined by 4 per dimension
        around the samples whose bound ``value + covering radius`` beats the best value by more than
        :data:`DEPTH_RESOLUTION` (at most :data:`MAX_REFINED_CELLS` of them, the deepest, per round)."""
        half = prim.core_half if prim.kind == "box" else np.array([0.0, 0.0, prim.half[0]])
        axes = np.flatnonzero(half > CORE_EPS)
        if axes.size == 0:
            return float(-self.point_signed_distance(mesh, pos[None])[0])
        counts = np.maximum(np.ceil(2 * half[axes] / COARSE_SPACING).astype(int), 1)
        cells = np.stack(
            np.meshgrid(*[np.linspace(-h, h, n + 1) for h, n in zip(half[axes], counts)], indexing="ij"), axis=-1
        ).reshape(-1, axes.size)
        steps = 2 * half[axes] / counts
        fine = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, 5)] * axes.size, indexing="ij"), axis=-1)
        fine = fine.reshape(-1, axes.size)
        best, anchors = -np.inf, None
        while True:
            local = np.zeros((len(cells), 3))
            local[:, axes] = cells
            points = local @ rot.T + pos
            values = -self.point_signed_distance(mesh, points, anchors)
            anchors = (points, -values)
            best = max(best, float(values.max()))
            cover = 0.5 * float(np.linalg.norm(steps))  # every core point lies this close to a sample
            promising = np.flatnonzero(values + cover > best + DEPTH_RESOLUTION)
            if promising.size == 0:
                return best
            promising = promising[np.argsort(-values[promising])[:MAX_REFINED_CELLS]]
            cells = (cells[promising, None] + fine[None] * steps).reshape(-1, axes.size)
            cells = np.clip(cells, -half[axes], half[axes])
            steps = steps / 4.0
