"""Programmatic MuJoCo model of one xArm7 + XHAND1 arm (``mujoco.MjSpec``, no XML files).

:func:`add_arm_hand` grows one side's kinematic tree under a parent body of an existing spec; the scene
builder (:mod:`contrack.robot.scene`) calls it once per hand. :func:`robot_spec` builds a standalone one-arm
spec, handy for tests and viewers.

Naming (see :func:`contrack.robot.spec.model_joint_names`): arm bodies and joints carry the side prefix
(``left_link3``, ``left_joint3``); hand names already carry it (``left_hand_mid_link1``). Actuators are
named after their joint. Fingertip frames are sites named like the release URDF's tip links
(``left_hand_mid_tip``), and the palm is the body ``left_hand_link``.

Contacts. Only the 12 hand links of :data:`contrack.robot.spec.COLLISION_LINK_SUFFIXES` get a collision
primitive. Contact filtering uses MuJoCo's bit rule (two geoms may touch when
``contype_a & conaffinity_b or contype_b & conaffinity_a``):

* robot collision geoms: ``contype = ROBOT_CONTYPE`` (bit 0), ``conaffinity = ROBOT_CONAFFINITY`` (0),
  so no robot geom can ever touch another robot geom, of the same hand or the other one;
* objects and the ground: ``contype = OBJECT_CONTYPE`` (bit 1), ``conaffinity = OBJECT_CONAFFINITY``
  (bits 0 and 1), so they touch the robot and each other. MuJoCo's default geom (``1``/``1``) also
  touches the robot and objects;
* visual geoms: ``contype = conaffinity = 0``, in :data:`VISUAL_GROUP`; collision geoms are in
  :data:`COLLISION_GROUP`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from contrack.robot import model_data as md
from contrack.robot.spec import (
    ARM_EFFORT,
    ARM_KD,
    ARM_KP,
    COLLISION_LINK_SUFFIXES,
    FINGERS,
    HAND_EFFORT,
    HAND_KD,
    HAND_KP,
    MOUNT_RPY,
    MOUNT_XYZ,
    N_ARM,
    TIP_LINKS,
    Side,
    joint_limits,
    model_joint_names,
)

# ---- contact bits and geom groups -----------------------------------------------------------------

ROBOT_CONTYPE = 1 << 0
"""contype of every robot collision geom."""
ROBOT_CONAFFINITY = 0
"""conaffinity of every robot collision geom: zero, so robot geoms never touch each other."""
OBJECT_CONTYPE = 1 << 1
"""contype for object (and ground) geoms."""
OBJECT_CONAFFINITY = (1 << 0) | (1 << 1)
"""conaffinity for object (and ground) geoms: touch the robot (bit 0) and other objects (bit 1)."""

VISUAL_GROUP = 2
"""Geom group of visual-only geoms (arm links, marker sites)."""
COLLISION_GROUP = 3
"""Geom group of the hand collision primitives."""


@dataclass(frozen=True)
class RobotModelConfig:
    """Simulation parameters of the robot model that are not kinematic facts.

    The actuator gains default to docs/robot.md#actuators (:mod:`contrack.robot.spec`). Joint damping is zero by
    default, as in the release URDF (``<dynamics damping="0">``): the servos' ``kd`` is the damping.
    Armature (reflected rotor inertia) keeps the light finger links numerically well conditioned at a
    120 Hz step; the values are engineering choices, not vendor data, and may be tuned.

    ``gravcomp`` is MuJoCo's per-body gravity compensation for the arm links and the hand, applied through
    the actuators (so it counts against their force range), like the xArm controller's own gravity and
    payload compensation; 0 disables it.
    """

    arm_kp: float = ARM_KP
    arm_kd: float = ARM_KD
    arm_effort: float = ARM_EFFORT
    hand_kp: float = HAND_KP
    hand_kd: float = HAND_KD
    hand_effort: float = HAND_EFFORT
    arm_armature: float = 0.1
    hand_armature: float = 0.01
    arm_damping: float = 0.0
    hand_damping: float = 0.0
    arm_frictionloss: float = 0.0
    hand_frictionloss: float = 0.0
    gravcomp: float = 1.0
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    condim: int = 3
    arm_visuals: bool = True


# ---- small geometry helpers -----------------------------------------------------------------------


def rpy_to_quat(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) as a MuJoCo quaternion (w, x, y, z)."""
    r, p, y = (0.5 * float(a) for a in rpy)
    qx = np.array([np.cos(r), np.sin(r), 0.0, 0.0])
    qy = np.array([np.cos(p), 0.0, np.sin(p), 0.0])
    qz = np.array([np.cos(y), 0.0, 0.0, np.sin(y)])
    out = np.empty(4)
    mujoco.mju_mulQuat(out, qy, qx)
    mujoco.mju_mulQuat(out, qz, out.copy())
    return out


def _fit_primitive(lo: md.Vec3, hi: md.Vec3, kind: str) -> dict:
    """A box or capsule filling a bounding box: MjsGeom keyword arguments (type, size, pos or fromto).

    Capsules run along the named axis; the radius is the mean of the two cross-section half-extents, and
    the end caps reach the box faces, so the capsule spans the box exactly along its axis.
    """
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    center, half = 0.5 * (lo_a + hi_a), 0.5 * (hi_a - lo_a)
    if kind == "box":
        return {"type": mujoco.mjtGeom.mjGEOM_BOX, "size": half, "pos": center}
    axis = "xyz".index(kind.split("-")[1])
    radius = float(np.mean(np.delete(half, axis)))
    a, b = center.copy(), center.copy()
    a[axis], b[axis] = lo_a[axis] + radius, hi_a[axis] - radius
    return {"type": mujoco.mjtGeom.mjGEOM_CAPSULE, "size": [radius, 0.0, 0.0], "fromto": np.concatenate([a, b])}


def _longest_axis_capsule(lo: md.Vec3, hi: md.Vec3) -> dict:
    kind = "capsule-" + "xyz"[int(np.argmax(np.subtract(hi, lo)))]
    return _fit_primitive(lo, hi, kind)


def _set_inertial(body: mujoco.MjsBody, inertial: md.InertialData, gravcomp: float) -> None:
    body.explicitinertial = True
    body.mass = inertial.mass
    body.ipos = inertial.com
    body.fullinertia = inertial.inertia
    body.gravcomp = gravcomp


# ---- builders -------------------------------------------------------------------------------------


def arm_body_name(side: Side, link: str) -> str:
    """Name of an arm body in our model, e.g. ``arm_body_name("left", "link3") == "left_link3"``."""
    return f"{side}_{link}"


def hand_body_name(side: Side, link_suffix: str) -> str:
    """Name of a hand body, e.g. ``hand_body_name("left", "hand_mid_link1") == "left_hand_mid_link1"``."""
    return f"{side}_{link_suffix}"


def collision_geom_name(side: Side, link_suffix: str) -> str:
    """Name of the collision primitive of a hand link: ``{side}_{link_suffix}_collision``."""
    return f"{side}_{link_suffix}_collision"


def tip_site_names(side: Side) -> list[str]:
    """Fingertip site names in :data:`contrack.robot.spec.FINGERS` order."""
    return [TIP_LINKS[f].format(side=side) for f in FINGERS]


def add_arm_hand(
    spec: mujoco.MjSpec,
    parent: mujoco.MjsBody,
    side: Side,
    pos: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
    config: RobotModelConfig | None = None,
) -> mujoco.MjsBody:
    """Add one xArm7 + XHAND1 with its 19 position actuators; the arm base sits at ``pos`` in ``parent``.

    The base has the parent's orientation. Returns the palm body (``{side}_hand_link``).
    """
    cfg = config or RobotModelConfig()
    limits = joint_limits(side)
    names = model_joint_names(side)

    base = parent.add_body(name=arm_body_name(side, md.ARM_BASE_LINK), pos=np.asarray(pos, float))
    _set_inertial(base, md.ARM_INERTIALS[md.ARM_BASE_LINK], 0.0)
    bodies = {md.ARM_BASE_LINK: base}
    for i, jd in enumerate(md.ARM_JOINTS):
        body = bodies[jd.parent].add_body(name=arm_body_name(side, jd.child), pos=jd.xyz, quat=rpy_to_quat(jd.rpy))
        _set_inertial(body, md.ARM_INERTIALS[jd.child], cfg.gravcomp)
        body.add_joint(
            name=names[i],
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=jd.axis,
            range=[limits.lower[i], limits.upper[i]],
            armature=cfg.arm_armature,
            damping=cfg.arm_damping,
            frictionloss=cfg.arm_frictionloss,
            actgravcomp=cfg.gravcomp > 0,
        )
        bodies[jd.child] = body
    if cfg.arm_visuals:
        for link, (lo, hi) in md.ARM_VISUAL_BOXES.items():
            bodies[link].add_geom(
                name=f"{arm_body_name(side, link)}_visual",
                **_longest_axis_capsule(lo, hi),
                contype=0,
                conaffinity=0,
                group=VISUAL_GROUP,
                rgba=[0.85, 0.85, 0.87, 1.0],
            )

    palm = bodies["link7"].add_body(
        name=hand_body_name(side, md.PALM), pos=MOUNT_XYZ, quat=rpy_to_quat(MOUNT_RPY[side])
    )
    _add_hand(palm, side, cfg)

    for i, name in enumerate(names):
        arm = i < N_ARM
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=cfg.arm_kp if arm else cfg.hand_kp, kv=cfg.arm_kd if arm else cfg.hand_kd)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [limits.lower[i], limits.upper[i]]
        effort = cfg.arm_effort if arm else cfg.hand_effort
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-effort, effort]
    return palm


def _add_hand(palm: mujoco.MjsBody, side: Side, cfg: RobotModelConfig) -> None:
    """Grow the XHAND1 tree (12 hinges, 5 tip sites, 12 collision primitives) under its palm body."""
    inertials = md.HAND_INERTIALS[side]
    limits = joint_limits(side)
    names = model_joint_names(side)
    _set_inertial(palm, inertials[md.PALM], cfg.gravcomp)
    bodies = {md.PALM: palm}
    for k, jd in enumerate(md.HAND_JOINTS[side]):
        i = N_ARM + k
        body = bodies[jd.parent].add_body(name=hand_body_name(side, jd.child), pos=jd.xyz, quat=rpy_to_quat(jd.rpy))
        _set_inertial(body, inertials[jd.child], cfg.gravcomp)
        body.add_joint(
            name=names[i],
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=jd.axis,
            range=[limits.lower[i], limits.upper[i]],
            armature=cfg.hand_armature,
            damping=cfg.hand_damping,
            frictionloss=cfg.hand_frictionloss,
            actgravcomp=cfg.gravcomp > 0,
        )
        bodies[jd.child] = body

    for finger, site in zip(FINGERS, tip_site_names(side)):
        bodies[md.TIP_PARENTS[finger]].add_site(
            name=site,
            pos=md.TIP_OFFSETS[side][finger],
            size=[0.003, 0.0, 0.0],
            group=VISUAL_GROUP,
            rgba=[0.9, 0.2, 0.2, 1.0],
        )
    palm.add_site(name=f"{side}_hand_ee_link", pos=md.EE_OFFSET, size=[0.003, 0.0, 0.0], group=VISUAL_GROUP)

    boxes = md.hand_collision_boxes(side)
    for link in COLLISION_LINK_SUFFIXES:
        lo, hi, kind = boxes[link]
        bodies[link].add_geom(
            name=collision_geom_name(side, link),
            **_fit_primitive(lo, hi, kind),
            contype=ROBOT_CONTYPE,
            conaffinity=ROBOT_CONAFFINITY,
            group=COLLISION_GROUP,
            condim=cfg.condim,
            friction=cfg.friction,
            rgba=[0.2, 0.2, 0.22, 1.0],
        )


def new_spec() -> mujoco.MjSpec:
    """An empty spec with the compiler settings our builders assume.

    Angles in radians, automatic joint limits from ranges. Inertia from geoms stays on "auto": every robot
    body has an explicit inertial (its geoms add no mass), while an object body added without one gets
    its inertia from its geoms.
    """
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    return spec


def robot_spec(side: Side, config: RobotModelConfig | None = None) -> mujoco.MjSpec:
    """A standalone spec holding one arm + hand with its base at the world origin (no ground, default options)."""
    spec = new_spec()
    spec.modelname = f"xarm7_xhand_{side}"
    add_arm_hand(spec, spec.worldbody, side, config=config)
    return spec
