"""How deep the robot hand's collision primitives go into the object, per frame, with python-fcl.

Each hand collision geom of our MuJoCo model (capsules and boxes, :data:`contrack.robot.spec.COLLISION_LINK_SUFFIXES`)
is written as a *core* swept by a ball: a capsule is its axis segment swept by its radius ``r``, a box the
box shrunk by its smallest half extent ``r`` (a rectangle or a smaller box) swept by ``r`` (a rounded box:
the same on faces, rounded at edges and corners). Each object mesh becomes an ``fcl.BVHModel`` (winding
made consistent and outward by trimesh first). Per frame, geom and object:

1. a bounding-sphere test rejects far pairs (vectorised over all frames);
2. ``fcl.distance`` gives the distance ``d`` from the core to the mesh surface, the nearest triangle and
   the nearest points; the triangle's outward normal says whether the core is outside or inside;
3. the depth of the primitive is ``r - d`` (core outside, ``d < r``), ``r + d`` (core inside), and where
   the core itself crosses the surface ``r`` plus how far the core reaches past the planes of the triangles
   it crosses (the smallest such plane depth, from ``fcl.collide``'s triangle contacts).

Step 3 is exact for a capsule (a capsule 3 mm into a face reports 3 mm) and for a box pressed into a face.
fcl's own EPA contact depths are not used: against the open triangles of a mesh they are unreliable
(measured: 8 mm for a box 3 mm deep, 21 mm for a capsule 6 mm deep). On an open or badly oriented mesh
the inside test can be wrong; then a core within ``r`` of the surface reads ``r + d`` instead of ``r - d``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import fcl
import mujoco
import numpy as np
import trimesh

MAX_CONTACTS = 100_000
"""Upper bound on triangle contacts fcl reports per primitive (all of them in practice)."""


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
    """One object mesh as an fcl BVH, with its outward triangle normals and bounding sphere (object frame)."""

    bvh: fcl.CollisionObject
    normals: np.ndarray  # (F, 3)
    offsets: np.ndarray  # (F,) n . v0
    center: np.ndarray  # (3,)
    radius: float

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
        center = 0.5 * (v.min(axis=0) + v.max(axis=0))
        return cls(
            bvh=fcl.CollisionObject(model, fcl.Transform()),
            normals=normals,
            offsets=np.einsum("fi,fi->f", normals, v[f[:, 0]]),
            center=center,
            radius=float(np.linalg.norm(v - center, axis=1).max()),
        )


class PenetrationMeter:
    """Per-frame penetration depth of a set of robot primitives into a set of object meshes.

    Args:
        primitives: the robot primitives (G).
        meshes: (vertices, faces) per object (O), object frame.
    """

    def __init__(self, primitives: Sequence[Primitive], meshes: Sequence[tuple[np.ndarray, np.ndarray]]):
        self.primitives = list(primitives)
        self._cores = [fcl.CollisionObject(p.core_geometry(), fcl.Transform()) for p in self.primitives]
        self.meshes = [MeshCollider.from_mesh(v, f) for v, f in meshes]
        self._distance = fcl.DistanceRequest(enable_nearest_points=True)
        self._collide = fcl.CollisionRequest(num_max_contacts=MAX_CONTACTS, enable_contact=False)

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
        T, G = geom_pos.shape[:2]
        out = np.zeros((T, G))
        radii = np.array([p.bounding_radius for p in self.primitives])
        for o, mesh in enumerate(self.meshes):
            centers = np.einsum("tij,j->ti", object_rot[:, o], mesh.center) + object_pos[:, o]
            near = np.linalg.norm(geom_pos - centers[:, None], axis=-1) <= mesh.radius + radii[None]
            for t, g in zip(*np.nonzero(near)):
                d = self._pair_depth(g, geom_pos[t, g], geom_rot[t, g], mesh, object_pos[t, o], object_rot[t, o])
                out[t, g] = max(out[t, g], d)
        return out

    def _pair_depth(
        self, g: int, pos: np.ndarray, rot: np.ndarray, mesh: MeshCollider, obj_pos: np.ndarray, obj_rot: np.ndarray
    ) -> float:
        prim, core = self.primitives[g], self._cores[g]
        r = prim.radius
        core.setTransform(fcl.Transform(rot, pos))
        mesh.bvh.setTransform(fcl.Transform(obj_rot, obj_pos))
        result = fcl.DistanceResult()
        dist = fcl.distance(mesh.bvh, core, self._distance, result)
        if dist >= 0.0:
            tri = result.b1
            on_mesh, on_core = np.asarray(result.nearest_points[0]), np.asarray(result.nearest_points[1])
            outside = float(obj_rot @ mesh.normals[tri] @ (on_core - on_mesh)) >= 0.0
            if outside:
                return max(r - dist, 0.0)
            return r + dist
        # The core crosses the surface: r plus how far the core reaches past the crossed triangles' planes.
        hits = fcl.CollisionResult()
        fcl.collide(mesh.bvh, core, self._collide, hits)
        tris = np.unique([c.b1 for c in hits.contacts])
        tris = tris[tris >= 0]
        if tris.size == 0:
            return r
        normals = mesh.normals[tris] @ obj_rot.T  # world
        offsets = mesh.offsets[tris] + normals @ obj_pos
        return r + float(max((offsets - prim.core_lowest(normals, pos, rot)).min(), 0.0))
