"""The robot scene of a clip: one xArm7 + XHAND1 per hand at ``base_translation``, plus a ground plane.

:func:`build_robot_spec` returns an uncompiled ``mujoco.MjSpec`` so the simulator can add objects
(:func:`add_free_body`) before compiling, and a :class:`RobotLayout` that knows the names of every
per-hand element. After compiling, :meth:`RobotLayout.bind` resolves those names to the index arrays
the simulator needs (:class:`BoundLayout`)::

    spec, layout = build_robot_spec(is_rhand, base_translation)
    box = add_free_body(spec, "box", pos=(0.4, 0.0, 0.1))
    box.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03] * 3, **object_contact_kwargs())
    model = spec.compile()
    ids = layout.bind(model)
    data.qpos[ids.qpos_adr] = qpos[t]           # (H, 19), clip order
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from contrack.robot.mjcf import (
    OBJECT_CONAFFINITY,
    OBJECT_CONTYPE,
    RobotModelConfig,
    add_arm_hand,
    collision_geom_name,
    new_spec,
    tip_site_names,
)
from contrack.robot.spec import COLLISION_LINK_SUFFIXES, PALM_LINK, Side, model_joint_names, side_of

GROUND_NAME = "ground"


@dataclass(frozen=True)
class PhysicsOptions:
    """Global MuJoCo options of the scene. ``implicitfast`` integrates the servos' damping implicitly.

    ``multiccd`` is MuJoCo's multi-contact convex collision (on by default in MuJoCo); the clip scene turns
    it off (:class:`contrack.sim.config.SceneConfig`, ``docs/contact_physics.md``).
    """

    timestep: float = 1.0 / 120.0
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    integrator: mujoco.mjtIntegrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    multiccd: bool = True


@dataclass(frozen=True)
class BoundLayout:
    """Index arrays of the robot in one compiled model; hands in file order, joints in clip order.

    Attributes:
        qpos_adr: (H, 19) addresses into ``data.qpos``.
        dof_adr: (H, 19) addresses into ``data.qvel`` / ``data.qfrc_*``.
        actuator_id: (H, 19) indices into ``data.ctrl``.
        joint_id: (H, 19) joint ids.
        palm_body: (H,) body id of ``{side}_hand_link``.
        tip_site: (H, 5) site ids of the fingertips, :data:`contrack.robot.spec.FINGERS` order.
        collision_geom: (H, 12) geom ids, one primitive per link of
            :data:`contrack.robot.spec.COLLISION_LINK_SUFFIXES`, in that order.
        collision_body: (H, 12) body ids of those links.
    """

    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuator_id: np.ndarray
    joint_id: np.ndarray
    palm_body: np.ndarray
    tip_site: np.ndarray
    collision_geom: np.ndarray
    collision_body: np.ndarray

    @property
    def robot_geoms(self) -> np.ndarray:
        """All robot collision geom ids, flattened."""
        return self.collision_geom.reshape(-1)


@dataclass(frozen=True)
class RobotLayout:
    """Names of each hand's elements in the scene, hands in file order.

    ``sides[h]`` is ``"left"`` or ``"right"``; ``base_translation[h]`` the world position of that arm base.
    """

    sides: tuple[Side, ...]
    base_translation: np.ndarray

    @property
    def n_hands(self) -> int:
        return len(self.sides)

    def joint_names(self, h: int) -> list[str]:
        """The 19 joint (= actuator) names of hand ``h`` in clip order."""
        return model_joint_names(self.sides[h])

    def palm_name(self, h: int) -> str:
        return PALM_LINK.format(side=self.sides[h])

    def tip_names(self, h: int) -> list[str]:
        return tip_site_names(self.sides[h])

    def collision_geom_names(self, h: int) -> list[str]:
        return [collision_geom_name(self.sides[h], s) for s in COLLISION_LINK_SUFFIXES]

    def bind(self, model: mujoco.MjModel) -> BoundLayout:
        """Resolve every name in ``model`` (compiled from this layout's spec, objects allowed)."""
        joints = np.array([[model.joint(n).id for n in self.joint_names(h)] for h in range(self.n_hands)], int)
        joints = joints.reshape(self.n_hands, -1)
        geoms = np.array(
            [[model.geom(n).id for n in self.collision_geom_names(h)] for h in range(self.n_hands)], int
        ).reshape(self.n_hands, -1)
        return BoundLayout(
            qpos_adr=model.jnt_qposadr[joints],
            dof_adr=model.jnt_dofadr[joints],
            actuator_id=np.array(
                [[model.actuator(n).id for n in self.joint_names(h)] for h in range(self.n_hands)], int
            ).reshape(self.n_hands, -1),
            joint_id=joints,
            palm_body=np.array([model.body(self.palm_name(h)).id for h in range(self.n_hands)], int),
            tip_site=np.array(
                [[model.site(n).id for n in self.tip_names(h)] for h in range(self.n_hands)], int
            ).reshape(self.n_hands, -1),
            collision_geom=geoms,
            collision_body=model.geom_bodyid[geoms],
        )


def sides_of(is_rhand: Sequence[int] | np.ndarray) -> tuple[Side, ...]:
    """Sides in file order; raises ``ValueError`` unless there is at most one hand per side."""
    sides = tuple(side_of(v) for v in np.asarray(is_rhand).reshape(-1))
    if not sides or len(set(sides)) != len(sides):
        raise ValueError(f"is_rhand must name one or two hands, at most one per side (got {list(sides)})")
    return sides


def build_robot_spec(
    is_rhand: Sequence[int] | np.ndarray,
    base_translation: np.ndarray,
    config: RobotModelConfig | None = None,
    physics: PhysicsOptions | None = None,
    ground: bool = True,
) -> tuple[mujoco.MjSpec, RobotLayout]:
    """One arm per hand at ``base_translation[h]`` (identity orientation), in file order, and a ground plane.

    Args:
        is_rhand: (H,) 1 for a right hand, 0 for a left hand (at most one of each).
        base_translation: (H, 3) arm base positions in the world frame.
        config: robot model parameters (gains, armature, ...).
        physics: timestep, gravity, integrator.
        ground: add an infinite plane ``ground`` at z = 0 with object contact bits.
    """
    sides = sides_of(is_rhand)
    base = np.asarray(base_translation, dtype=np.float64).reshape(-1, 3)
    if base.shape[0] != len(sides):
        raise ValueError(f"base_translation has {base.shape[0]} rows for {len(sides)} hands")
    opts = physics or PhysicsOptions()

    spec = new_spec()
    spec.modelname = "contrack_robot_" + "_".join(sides)
    set_physics_options(spec, opts)
    if ground:
        spec.worldbody.add_geom(
            name=GROUND_NAME,
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.0, 0.0, 0.05],
            rgba=[0.55, 0.55, 0.5, 1.0],
            **object_contact_kwargs(),
        )
    for side, pos in zip(sides, base):
        add_arm_hand(spec, spec.worldbody, side, pos, config)
    return spec, RobotLayout(sides=sides, base_translation=base.copy())


def set_physics_options(spec: mujoco.MjSpec, options: PhysicsOptions) -> None:
    """Write ``options`` into ``spec.option`` (timestep, gravity, integrator, the multi-contact CCD flag)."""
    spec.option.timestep = options.timestep
    spec.option.gravity = options.gravity
    spec.option.integrator = options.integrator
    multiccd = int(mujoco.mjtDisableBit.mjDSBL_MULTICCD)
    spec.option.disableflags = (spec.option.disableflags & ~multiccd) | (0 if options.multiccd else multiccd)


def object_contact_kwargs() -> dict[str, int]:
    """``contype``/``conaffinity`` for object geoms: they touch the robot's hands, the ground and each other."""
    return {"contype": OBJECT_CONTYPE, "conaffinity": OBJECT_CONAFFINITY}


def add_free_body(
    spec: mujoco.MjSpec,
    name: str,
    pos: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    quat: Sequence[float] | np.ndarray = (1.0, 0.0, 0.0, 0.0),
) -> mujoco.MjsBody:
    """Add a world child body with a free joint ``{name}_free``; the caller adds geoms (and inertia)."""
    body = spec.worldbody.add_body(name=name, pos=list(pos), quat=list(quat))
    body.add_freejoint(name=f"{name}_free")
    return body
