"""The robot of a clip together with its objects, for object-aware retargeting and for penetration checks.

:func:`build_object_spec` adds each object (part) of a clip to the robot scene of
:func:`contrack.robot.scene.build_robot_spec` as a **mocap body** carrying the object's convex hulls
(:func:`contrack.datasets.hulls.convex_hulls`, the decomposition the simulator uses, cached on disk). A mocap
body has no joint, so the IK's configuration vector (``nq == nv``, the arms' hinges only) is unchanged; its
world pose is written per frame into ``data.mocap_pos`` / ``data.mocap_quat``
(:meth:`ObjectPoses.apply`). Hull geoms get the object contact bits, so MuJoCo's distance queries between a
hand collision primitive and a hull (``mj_geomDistance``, exact signed distance between convex shapes)
work out of the box, and hull geoms carry ``margin = gap = 0``: distances are the true ones.

The hulls are what the simulator collides the hand with, so a posture that keeps the hand primitives out
of the hulls is penetration-free where it matters for replay and training. A hull of a non-convex part
fills its concavities (``docs/retargeting_quality.md`` measures by how much on the release clips).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from contrack.core.rotations import quat_to_matrix, xyzw_to_wxyz
from contrack.datasets.clip import ObjectTrack
from contrack.datasets.hulls import HullConfig, convex_hulls
from contrack.robot.mjcf import RobotModelConfig
from contrack.robot.scene import BoundLayout, PhysicsOptions, RobotLayout, build_robot_spec, object_contact_kwargs


def object_body_name(i: int) -> str:
    return f"object_{i}"


@dataclass(frozen=True)
class ObjectPoses:
    """World poses of O objects over T frames: (T, O, 3) positions, (T, O, 4) w x y z, (T, O, 3, 3)."""

    pos: np.ndarray
    quat_wxyz: np.ndarray
    rot: np.ndarray

    @classmethod
    def from_tracks(cls, objects: Sequence[ObjectTrack]) -> ObjectPoses:
        if not objects:
            return cls(np.zeros((0, 0, 3)), np.zeros((0, 0, 4)), np.zeros((0, 0, 3, 3)))
        pos = np.stack([np.asarray(o.translations, np.float64) for o in objects], axis=1)
        xyzw = np.stack([np.asarray(o.orientations_xyzw, np.float64) for o in objects], axis=1)
        xyzw = xyzw / np.linalg.norm(xyzw, axis=-1, keepdims=True)
        return cls(pos, xyzw_to_wxyz(xyzw), quat_to_matrix(xyzw))

    def apply(self, data: mujoco.MjData, mocap_ids: np.ndarray, t: int) -> None:
        """Write frame ``t``'s object poses into ``data`` (call ``mj_kinematics`` afterwards)."""
        if len(mocap_ids):
            data.mocap_pos[mocap_ids] = self.pos[t]
            data.mocap_quat[mocap_ids] = self.quat_wxyz[t]


@dataclass
class ObjectModel:
    """The compiled robot + objects model and its index tables.

    Attributes:
        model: the compiled model (robot hinges first; objects are mocap bodies).
        layout / ids: the robot layout and its bound index arrays.
        mocap_ids: (O,) mocap index of each object body.
        hull_geoms: per object, the geom ids of its hulls.
    """

    model: mujoco.MjModel
    layout: RobotLayout
    ids: BoundLayout
    mocap_ids: np.ndarray
    hull_geoms: list[np.ndarray]


def build_object_model(
    is_rhand: Sequence[int] | np.ndarray,
    base_translation: np.ndarray,
    objects: Sequence[ObjectTrack] = (),
    hull_meshes: Sequence[Sequence[tuple[np.ndarray, np.ndarray]]] | None = None,
    detection_distance: float = 0.0,
) -> ObjectModel:
    """Robot (no arm visuals, no ground) plus one mocap body of convex hulls per object.

    Args:
        is_rhand, base_translation: the clip's hands and arm bases.
        objects: the clip's object tracks (their meshes are decomposed, or read from the hull cache).
        hull_meshes: per object, (vertices, faces) of its hulls, instead of decomposing the meshes.
        detection_distance: hull ``margin`` (m): ``mj_collision`` reports every hand-hull pair closer
            than this, with its true signed distance (multi-contact CCD off, one contact per pair).
            Objects never collide with each other here.
    """
    spec, layout = build_robot_spec(
        is_rhand,
        base_translation,
        config=RobotModelConfig(arm_visuals=False),
        physics=PhysicsOptions(multiccd=False),
        ground=False,
    )
    hulls = list(hull_meshes) if hull_meshes is not None else [convex_hulls(o.vertices, o.faces) for o in objects]
    max_vertices = HullConfig().max_hull_vertices  # as the simulator's scene
    for i, pieces in enumerate(hulls):
        body = spec.worldbody.add_body(name=object_body_name(i), mocap=True)
        for k, (verts, faces) in enumerate(pieces):
            mesh = spec.add_mesh(name=f"{object_body_name(i)}_hull{k}")
            mesh.uservert = np.asarray(verts, np.float32).reshape(-1)
            mesh.userface = np.asarray(faces, np.int32).reshape(-1)
            mesh.maxhullvert = max_vertices
            body.add_geom(
                name=f"{object_body_name(i)}_hull{k}",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=mesh.name,
                margin=float(detection_distance),
                gap=0.0,
                **object_contact_kwargs(),
            )
        for j in range(i):
            spec.add_exclude(bodyname1=object_body_name(j), bodyname2=object_body_name(i))
    model = spec.compile()
    mocap, geoms = [], []
    for i in range(len(hulls)):
        b = model.body(object_body_name(i)).id
        mocap.append(int(model.body_mocapid[b]))
        geoms.append(np.arange(model.body_geomadr[b], model.body_geomadr[b] + model.body_geomnum[b]))
    return ObjectModel(model, layout, layout.bind(model), np.asarray(mocap, int), geoms)


__all__ = ["ObjectModel", "ObjectPoses", "build_object_model", "object_body_name"]
