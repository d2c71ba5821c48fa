"""The MuJoCo model of a clip: robot arms, objects with convex hulls, the fitted ARCTIC hinge, contact sensors.

:func:`build_scene` starts from the robot builder (:func:`contrack.robot.scene.build_robot_spec`: one
xArm7 + XHAND1 per hand at ``base_translation`` and a ground plane at z = 0), then adds

* **objects**: object ``i`` is body ``object_<i>``, a free body whose collision geoms are the convex hulls
  of the clip mesh (:mod:`contrack.datasets.hulls`, at most 8), density 200 kg/m^3 (mass and inertia from the
  hulls, as PhysX does in the release). For an articulation ``articulation_<i>_<j>`` (ARCTIC) part ``j``
  is instead a **child body of part i** joined by a hinge fitted from the tracks
  (:mod:`contrack.sim.hinge`), limited to the clip's range, with the contact between the two parts
  excluded. A child body keeps the physics exact (a real joint with limits, no equality drift) and the
  state small (one angle); its world pose is recovered from the parent pose and the angle
  (:class:`contrack.sim.state.StateLayout`).
* **friction** (see :class:`contrack.sim.config.SceneConfig`): hand and object geoms 4.0, ground
  priority 1 with 1.0, so that MuJoCo's max-combination gives hand-object 4.0 and object-ground 1.0.
* **contact bits**: objects use :func:`contrack.robot.scene.object_contact_kwargs` (contype bit 1,
  conaffinity bits 0-1): they touch the hand collision geoms (contype bit 0, conaffinity 0, so robot geoms
  never touch each other), the ground and other objects; the arm has no collision geometry.
* **contact sensors**: one MuJoCo contact sensor (``mjSENS_CONTACT``) per (hand, object, link group),
  ``body1`` = the link group's body, ``body2`` = the object's body, data ``found pos``, no reduction,
  :attr:`SceneConfig.contact_slots` slots. It reports every MuJoCo contact between the two bodies' geoms;
  the link's contact point is the mean of the reported positions. Object geoms carry
  ``gap = SceneConfig.sensing_distance`` (5 mm) and ``margin = SceneConfig.object_margin`` (0): pairs that
  close are reported without any force until they touch. Multi-contact CCD is off
  (``SceneConfig.multiccd``): one contact per geom pair, at the true signed distance
  (``docs/contact_physics.md``).
* **link position sensors**: one ``framepos`` sensor per (hand, link group) at the centre of the link's
  collision primitive (world frame), added after the contact sensors: where the contact guidance of the
  sampling baseline pulls an object's reference contact points (:mod:`contrack.sim.virtual_object`). They
  read positions only and change no physics.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from contrack.contacts.link_groups import link_body_names, link_names
from contrack.core.rotations import xyzw_to_wxyz
from contrack.datasets.clip import Clip
from contrack.datasets.hulls import convex_hulls
from contrack.robot.mjcf import RobotModelConfig
from contrack.robot.scene import (
    GROUND_NAME,
    BoundLayout,
    PhysicsOptions,
    RobotLayout,
    add_free_body,
    build_robot_spec,
    object_contact_kwargs,
)
from contrack.sim.config import SceneConfig, SimConfig
from contrack.sim.hinge import HingeFit, fit_hinge

CONTACT_DATASPEC = (1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)) | (1 << int(mujoco.mjtConDataField.mjCONDATA_POS))
"""Contact-sensor fields: per slot ``[found, x, y, z]`` (found = number of matching contacts; world pos)."""
CONTACT_SLOT_SIZE = 4


def object_body_name(i: int) -> str:
    return f"object_{i}"


def contact_sensor_name(h: int, o: int, link: str) -> str:
    return f"contact_h{h}_o{o}_{link}"


def link_position_sensor_name(h: int, link: str) -> str:
    return f"linkpos_h{h}_{link}"


def _collision_geom(spec: mujoco.MjSpec, body_name: str) -> str:
    """The name of the one collision primitive (``contype != 0``) of a robot link body."""
    names = [g.name for g in spec.body(body_name).geoms if g.contype != 0]
    if len(names) != 1:
        raise ValueError(f"link body {body_name} has {len(names)} collision geoms (expected 1)")
    return names[0]


@dataclass(frozen=True)
class SceneObject:
    """One object (part) of the scene. ``hinge`` is set for a child part (its parent is ``hinge.parent``)."""

    index: int
    body_name: str
    body_id: int
    geom_ids: np.ndarray
    qpos_adr: int  # free joint (7) or hinge (1) address
    dof_adr: int  # free joint (6) or hinge (1)
    hinge: HingeFit | None = None


@dataclass
class TrackingScene:
    """A compiled clip scene and the index tables the environment needs.

    Attributes:
        model: the compiled model (dt = ``SimConfig.physics_dt``).
        layout / ids: the robot layout and its bound index arrays (hands in file order, clip joint order).
        objects: one :class:`SceneObject` per clip object, in clip order.
        link_names: the 10 link groups, tensor order.
        sensor_adr: (H, O, L) start of each contact sensor in ``sensordata``; each has
            ``contact_slots`` slots of ``[found, x, y, z]``.
        link_pos_adr: (H, L) start of each link position sensor (3 values, world frame) in ``sensordata``.
        ground_geom: geom id of the ground plane.
    """

    model: mujoco.MjModel
    layout: RobotLayout
    ids: BoundLayout
    objects: list[SceneObject]
    link_names: list[str]
    sensor_adr: np.ndarray
    contact_slots: int
    ground_geom: int
    link_pos_adr: np.ndarray
    hinges: list[HingeFit] = field(default_factory=list)

    @property
    def num_hands(self) -> int:
        return self.layout.n_hands

    @property
    def num_objects(self) -> int:
        return len(self.objects)


def object_contact_distances(cfg: SceneConfig) -> dict[str, float]:
    """MuJoCo ``margin`` / ``gap`` of an object geom: force below ``object_margin``, sensed below
    ``object_margin + sensing_distance`` (see :class:`SceneConfig`)."""
    return {"margin": cfg.object_margin, "gap": cfg.sensing_distance}


def scene_physics_options(cfg: SceneConfig, sim: SimConfig) -> PhysicsOptions:
    """The global MuJoCo options of a clip scene (timestep from ``sim``, multi-contact CCD from ``cfg``)."""
    return PhysicsOptions(timestep=sim.physics_dt, multiccd=cfg.multiccd)


def fit_clip_hinges(clip: Clip) -> list[HingeFit]:
    """A :class:`HingeFit` per ``articulation_<i>_<j>`` of the clip (raw-rate tracks)."""
    fits = []
    for i, j in sorted(clip.articulations):
        oi, oj = clip.objects[i], clip.objects[j]
        fits.append(fit_hinge(i, j, oi.translations, oi.orientations_xyzw, oj.translations, oj.orientations_xyzw))
    return fits


def build_scene(
    clip: Clip,
    scene_config: SceneConfig | None = None,
    sim_config: SimConfig | None = None,
    robot_config: RobotModelConfig | None = None,
) -> TrackingScene:
    """Compile the MuJoCo model of ``clip`` (see the module docstring)."""
    cfg = scene_config or SceneConfig()
    sim = sim_config or SimConfig()
    friction = (cfg.object_friction, cfg.torsional_friction, cfg.rolling_friction)
    robot_cfg = replace(robot_config or RobotModelConfig(), friction=friction, condim=cfg.condim)
    physics = scene_physics_options(cfg, sim)
    spec, layout = build_robot_spec(clip.is_rhand, clip.base_translation, config=robot_cfg, physics=physics)
    spec.option.iterations = sim.solver_iterations
    spec.option.tolerance = sim.solver_tolerance

    ground = spec.geom(GROUND_NAME)
    ground.priority = 1
    ground.friction = [cfg.ground_friction, cfg.torsional_friction, cfg.rolling_friction]

    hinges = fit_clip_hinges(clip)
    child_of = {fit.child: fit for fit in hinges}
    if len(child_of) != len(hinges) or any(fit.child in {f.parent for f in hinges} for fit in hinges):
        raise ValueError("articulations must join distinct parent/child parts without chains")

    bodies: dict[int, mujoco.MjsBody] = {}
    order = [i for i in range(clip.num_objects) if i not in child_of] + sorted(child_of)
    for i in order:
        track = clip.objects[i]
        name = object_body_name(i)
        fit = child_of.get(i)
        if fit is None:
            body = add_free_body(
                spec,
                name,
                pos=track.translations[0].astype(float),
                quat=xyzw_to_wxyz(track.orientations_xyzw[0].astype(float)),
            )
        else:
            body = bodies[fit.parent].add_body(name=name, pos=fit.body_pos)
            lower, upper = fit.lower, fit.upper
            if upper - lower < 1e-6:
                lower, upper = lower - 1e-6, upper + 1e-6
            body.add_joint(
                name=f"{name}_hinge",
                type=mujoco.mjtJoint.mjJNT_HINGE,
                axis=fit.axis,
                pos=fit.anchor_child,
                range=[lower, upper],
                damping=cfg.hinge_damping,
            )
            spec.add_exclude(bodyname1=object_body_name(fit.parent), bodyname2=name)
        bodies[i] = body
        for k, (verts, faces) in enumerate(convex_hulls(track.vertices, track.faces, cfg.hulls)):
            mesh = spec.add_mesh(name=f"{name}_hull{k}")
            mesh.uservert = verts.reshape(-1).astype(np.float32)
            mesh.userface = faces.reshape(-1).astype(np.int32)
            mesh.maxhullvert = cfg.hulls.max_hull_vertices
            body.add_geom(
                name=f"{name}_hull{k}",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=mesh.name,
                density=cfg.density,
                friction=friction,
                condim=cfg.condim,
                rgba=[0.8, 0.5, 0.2, 1.0],
                **object_contact_kwargs(),
                **object_contact_distances(cfg),
            )

    links = link_names()
    for h in range(layout.n_hands):
        link_bodies = link_body_names(layout.sides[h])
        for o in range(clip.num_objects):
            for link, body_name in zip(links, link_bodies):
                sensor = spec.add_sensor(
                    name=contact_sensor_name(h, o, link),
                    type=mujoco.mjtSensor.mjSENS_CONTACT,
                    objtype=mujoco.mjtObj.mjOBJ_BODY,
                    objname=body_name,
                    reftype=mujoco.mjtObj.mjOBJ_BODY,
                    refname=object_body_name(o),
                )
                sensor.intprm = np.array([CONTACT_DATASPEC, 0, cfg.contact_slots], dtype=np.int32)
    for h in range(layout.n_hands):
        for link, body_name in zip(links, link_body_names(layout.sides[h])):
            spec.add_sensor(
                name=link_position_sensor_name(h, link),
                type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                objtype=mujoco.mjtObj.mjOBJ_GEOM,
                objname=_collision_geom(spec, body_name),
            )

    model = spec.compile()
    ids = layout.bind(model)
    objects = []
    for i in range(clip.num_objects):
        body_id = model.body(object_body_name(i)).id
        jnt = int(model.body_jntadr[body_id])
        geoms = np.arange(model.body_geomadr[body_id], model.body_geomadr[body_id] + model.body_geomnum[body_id])
        objects.append(
            SceneObject(
                index=i,
                body_name=object_body_name(i),
                body_id=body_id,
                geom_ids=geoms,
                qpos_adr=int(model.jnt_qposadr[jnt]),
                dof_adr=int(model.jnt_dofadr[jnt]),
                hinge=child_of.get(i),
            )
        )
    sensor_adr = np.array(
        [
            [
                [model.sensor_adr[model.sensor(contact_sensor_name(h, o, link)).id] for link in links]
                for o in range(clip.num_objects)
            ]
            for h in range(layout.n_hands)
        ],
        dtype=np.int64,
    ).reshape(layout.n_hands, clip.num_objects, len(links))
    return TrackingScene(
        model=model,
        layout=layout,
        ids=ids,
        objects=objects,
        link_names=links,
        sensor_adr=sensor_adr,
        contact_slots=cfg.contact_slots,
        ground_geom=model.geom(GROUND_NAME).id,
        link_pos_adr=np.array(
            [
                [model.sensor_adr[model.sensor(link_position_sensor_name(h, link)).id] for link in links]
                for h in range(layout.n_hands)
            ],
            dtype=np.int64,
        ).reshape(layout.n_hands, len(links)),
        hinges=hinges,
    )
