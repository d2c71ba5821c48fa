"""Configuration of the retargeting stage: one dataclass of plain numbers, every field a CLI override.

:class:`RetargetConfig` collects the weights and tolerances of the per-frame IK (both backends), the
velocity-limit handling, the human-to-robot mapping and the arm base placement. The whole-clip smoothing
program (:mod:`contrack.retarget.smooth`) has its own :class:`SmoothConfig`. :class:`RetargetSettings` is
the ``retarget`` command's configuration tree: every field of both, ``--set tip_cost=2`` /
``--set smooth.acceleration_cost=1e-4`` (:mod:`contrack.core.config_tree`); ``refine`` starts from
:func:`refine_settings`. Units: m, rad, s.

Cost convention (both backends): a task's weighted residual is ``cost * error``, so a position cost of
1 per metre and an orientation cost of ``c`` per radian make 1 rad of palm rotation weigh as much as
``c`` metres of palm position.

Example:
    >>> cfg = RetargetConfig(tip_tolerance=5e-6)
    >>> cfg.replace(solver="placo").solver
    'placo'
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

Solver = Literal["mink", "placo"]
SOLVERS: tuple[str, ...] = ("mink", "placo")
ContactMode = Literal["point", "surface"]


@dataclass(frozen=True)
class RetargetConfig:
    """Weights, tolerances and limits of the per-frame retargeting IK.

    Tasks (per hand):
        palm_position_cost: weight of the palm origin position error (1/m).
        palm_orientation_cost: weight of the palm orientation error (1/rad).
        tip_cost: weight of each fingertip position error (1/m).
        arm_posture_cost: pull of the 7 arm joints toward :data:`contrack.retarget.ik.ARM_NEUTRAL`
            (1/rad). It acts in the first QP step of each frame only, so it moves the arm along its
            redundant direction (elbow swivel) by a fraction ``cost^2 / (cost^2 + damping)`` per frame
            and the later steps of the frame converge on the tasks without its bias.
        hand_posture_cost: the same pull for the 12 hand joints toward
            :data:`contrack.retarget.ik.HAND_NEUTRAL` (1/rad); it matters only where the fingertip
            targets leave a finger joint undetermined (straight fingers).
        damping: Levenberg-Marquardt damping of every QP step (added to the Hessian diagonal). It
            slows steps, never biases the converged solution.

    Iterations (per frame; a frame stops at the first iteration that meets every tolerance, when the
    step becomes smaller than ``step_tolerance``, or when the objective stops decreasing):
        max_iterations: iteration cap per frame after the first.
        first_frame_iterations: cap for frame 0, solved without velocity limits from the best seed.
        seed_iterations: cap for each of the frame-0 seeds (:data:`contrack.retarget.ik.ARM_SEEDS`).
        max_step: largest joint change per iteration (rad), a trust region that keeps Gauss-Newton
            steps from far targets stable.
        tip_tolerance, palm_position_tolerance (m), palm_orientation_tolerance (rad): convergence.
        step_tolerance: converged when no joint moved more than this (rad) in an iteration (a target
            outside the reachable set, a joint against a limit).
        objective_tolerance: converged when, from the second step on, the frame's objective fell by
            less than this fraction in one step (a stationary point). A step that raises the objective
            is undone and the trust region shrunk (:meth:`contrack.retarget.ik.FrameRetargeter._iterate`).
        objective_floor: converged when the objective is below this (weighted residuals squared).

    Limits:
        velocity_limit_scale: joint speeds stay within ``scale x`` the URDF velocity limits between
            consecutive frames (0 disables the velocity limit).
        limit_gain: mink ``ConfigurationLimit`` gain: the fraction of the remaining distance to a joint
            limit one iteration may use.

    Objects (``object_aware``; the per-frame mink IK and the ``--smooth`` program, see
    :mod:`contrack.retarget.object_terms`):
        object_aware: keep the hand collision primitives out of the objects' convex hulls and pull the
            link groups the contact annotation names to their contact points (``--no-object``: off).
        object_clearance: smallest allowed distance (m) between a hand primitive and a hull (negative:
            that much penetration is allowed).
        detection_distance: hand-hull pairs closer than this (m) enter the clearance limit.
        clearance_gain: a pair may close at most this fraction of its gap above the clearance per step.
        penetration_cost: weight (1/m) of the push out of a penetrating pair (much larger than the
            tracking costs, so tracking cannot hold a primitive inside).
        contact_cost: weight (1/m) of the pull of a link group toward its annotated contact point.
        contact_tolerance: dead band (m) of that pull: no pull once the link's surface is this close.
        contact_mode: ``"point"`` (toward the annotated point; retargeting human data) or ``"surface"``
            (toward the nearest surface of the annotated object, for links within the detection
            distance; ``refine``).
        contact_threshold: link groups within this distance (m) of an object count as in contact
            (diagnostics; the 5 mm of the contact annotation).

    Reference motion (``refine``):
        reference_arm_cost, reference_hand_cost: pull (1/rad) of every step toward the given motion.

    Human to robot:
        hand_scale: robot / human hand size; ``None`` estimates it per subject
            (:func:`contrack.retarget.targets.estimate_hand_scale`).
        palm_offset: robot palm origin in the human wrist frame after alignment, expressed in the robot
            palm frame (m); see :mod:`contrack.retarget.targets`.

    Base placement (:mod:`contrack.retarget.placement`):
        base_y: bimanual default bases at ``(0, -base_y, 0)`` (right) and ``(0, +base_y, 0)`` (left).
        reach_max, reach_min: the palm origin must stay in this shell around the shoulder (m).

    Backends:
        solver: ``"mink"`` (default) or ``"placo"``.
        qp_solver: the qpsolvers backend mink uses.
    """

    palm_position_cost: float = 2.0
    palm_orientation_cost: float = 0.4
    tip_cost: float = 1.0
    arm_posture_cost: float = 3e-4
    hand_posture_cost: float = 1e-4
    damping: float = 1e-6

    max_iterations: int = 12
    first_frame_iterations: int = 400
    seed_iterations: int = 100
    max_step: float = 0.3
    tip_tolerance: float = 1e-5
    palm_position_tolerance: float = 1e-5
    palm_orientation_tolerance: float = 1e-4
    step_tolerance: float = 1e-7
    objective_tolerance: float = 0.01
    objective_floor: float = 1e-14

    object_aware: bool = True
    object_clearance: float = 0.0
    detection_distance: float = 0.02
    clearance_gain: float = 0.85
    penetration_cost: float = 20.0
    contact_cost: float = 2.0
    contact_tolerance: float = 0.002
    contact_mode: ContactMode = "point"
    contact_threshold: float = 0.005

    reference_arm_cost: float = 0.05
    reference_hand_cost: float = 0.02

    velocity_limit_scale: float = 1.0
    limit_gain: float = 0.95

    hand_scale: float | None = None
    palm_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    base_y: float = 0.4
    reach_max: float = 0.65
    reach_min: float = 0.2

    solver: Solver = "mink"
    qp_solver: str = "daqp"

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS} (got {self.solver!r})")
        for name in (
            "palm_position_cost",
            "palm_orientation_cost",
            "tip_cost",
            "arm_posture_cost",
            "hand_posture_cost",
            "damping",
            "velocity_limit_scale",
            "detection_distance",
            "penetration_cost",
            "contact_cost",
            "contact_tolerance",
            "contact_threshold",
            "reference_arm_cost",
            "reference_hand_cost",
            "objective_tolerance",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0 (got {getattr(self, name)})")
        if self.contact_mode not in ("point", "surface"):
            raise ValueError(f"contact_mode must be 'point' or 'surface' (got {self.contact_mode!r})")
        if self.max_iterations < 1 or self.first_frame_iterations < 1:
            raise ValueError("max_iterations and first_frame_iterations must be >= 1")
        if not 0 < self.clearance_gain <= 1:
            raise ValueError(f"clearance_gain must be in (0, 1] (got {self.clearance_gain})")
        if not 0 < self.limit_gain <= 1:
            raise ValueError(f"limit_gain must be in (0, 1] (got {self.limit_gain})")
        if self.hand_scale is not None and not self.hand_scale > 0:
            raise ValueError(f"hand_scale must be > 0 (got {self.hand_scale})")

    def replace(self, **changes: Any) -> RetargetConfig:
        """A copy with ``changes`` applied (``None`` values are ignored, so CLI defaults pass through)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


HESSIANS: tuple[str, ...] = ("gauss-newton", "exact", "limited-memory")


@dataclass(frozen=True)
class SmoothConfig:
    """Weights and solver settings of the whole-clip program.

    Attributes:
        acceleration_cost: weight of the joint acceleration (per rad/s^2): an acceleration of
            ``1 / acceleration_cost`` rad/s^2 costs as much as 1 m of tracking error at cost 1. The
            default makes 10 rad/s^2 weigh like 0.2 mm.
        reference_velocity_cost: weight (per rad/s) of a joint velocity differing from the given
            motion's (``refine`` only): 1 rad/s costs like 5 mm of tracking error at cost 1.
        max_iterations: IPOPT iteration cap.
        tolerance: IPOPT convergence tolerance (``tol``, on the mm^2-scaled objective).
        acceptable_tolerance: IPOPT ``acceptable_tol``: it stops there once three iterations in a row
            meet it and the objective changes by less than 1e-4 relative.
        hessian: ``"gauss-newton"`` (default: ``2 J^T J`` of the residuals, positive semidefinite and
            exact at zero residual; measured 3-5x fewer iterations than the alternatives on release
            clips), ``"exact"`` (casadi's exact Lagrangian Hessian) or ``"limited-memory"`` (IPOPT's
            L-BFGS).
        print_level: IPOPT verbosity (0 = silent).
        ipopt_options: further IPOPT options as ``(name, value)`` pairs (override the defaults).
    """

    acceleration_cost: float = 2e-5
    reference_velocity_cost: float = 0.005
    max_iterations: int = 200
    tolerance: float = 1e-5
    acceptable_tolerance: float = 1e-3
    hessian: str = "gauss-newton"
    print_level: int = 0
    ipopt_options: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if self.hessian not in HESSIANS:
            raise ValueError(f"hessian must be one of {HESSIANS} (got {self.hessian!r})")
        if self.acceleration_cost < 0:
            raise ValueError(f"acceleration_cost must be >= 0 (got {self.acceleration_cost})")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class RetargetSettings(RetargetConfig):
    """The ``retarget`` and ``refine`` commands' configuration tree: the per-frame IK settings at the top
    (``tip_cost``) and the whole-clip program's under ``smooth`` (used with ``--smooth``, or when one of them
    is set)."""

    smooth: SmoothConfig = field(default_factory=SmoothConfig)

    def split(self) -> tuple[RetargetConfig, SmoothConfig]:
        """The :class:`RetargetConfig` and :class:`SmoothConfig` these settings hold."""
        ik = RetargetConfig(**{f.name: getattr(self, f.name) for f in dataclasses.fields(RetargetConfig)})
        return ik, self.smooth


def refine_settings() -> RetargetSettings:
    """The settings ``refine`` starts from: the retarget defaults with the annotated link groups pulled to the
    nearest surface of their object (``contact_mode = "surface"``), since a clip without human data has no
    contact points of its own."""
    return RetargetSettings(contact_mode="surface")
