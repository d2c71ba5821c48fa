"""Per-frame differential IK with mink on our MuJoCo model of the xArm7 + XHAND1 arms.

Each hand has two tasks: the palm 6-D pose (a :class:`mink.FrameTask` on the body ``{side}_hand_link``,
moved mostly by the arm) and its five fingertip positions (one :class:`SitePositionsTask` over every tip
site of every hand, moved by the fingers; the palm task keeps the arm from using them). A small posture
task settles the arm's redundant direction and undetermined finger joints. Joint position limits are
mink's :class:`mink.ConfigurationLimit`; joint velocity limits bound the change between consecutive frames
(:class:`contrack.retarget.limits.FrameVelocityLimit`).

Object-aware (an :class:`contrack.retarget.object_model.ObjectModel` given, and a :class:`FrameScene`
with the objects' poses per frame): the hand primitives are kept out of the object hulls and the
annotated link groups pulled to their contacts (:mod:`contrack.retarget.object_terms`). With a reference
motion (``refine``) each frame starts from it and a posture task pulls toward it.

Frame by frame, warm-started from the previous frame's solution, the QP step is repeated within a trust
region until the frame's problem is solved: every tolerance of
:class:`contrack.retarget.config.RetargetConfig` met (often after one or two steps at 120 Hz), the step
vanished, or the objective stopped decreasing (a stationary point, reachable target or not); or until the
iteration cap (not converged). The posture task joins only the first step of a frame, so it steers the
redundancy without biasing the converged solution. Frame 0 is solved without
velocity limits from several arm seeds (:data:`ARM_SEEDS`); per hand the converged solution closest to
the neutral posture is kept.

The frame loop, the frame-0 seeding and the stopping rules live in :class:`FrameRetargeter`, shared with
the placo backend (:mod:`contrack.retarget.placo_ik`); a backend supplies the QP step and the state.

``hand_only=True`` freezes the arms where ``q_start`` puts them and drops the palm task: the fingers
alone track the fingertips, as hand-only retargeters (dex-retargeting) do.

Example:
    >>> ik = MinkRetargeter(is_rhand=[0, 1], base_translation=[[0, .4, 0], [0, -.4, 0]], fps=120.0)  # doctest: +SKIP
    >>> sol = ik.solve(targets)            # HandTargets -> IKSolution, sol.qpos (T, H, 19)  # doctest: +SKIP
"""

from __future__ import annotations

import abc
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from contrack.contacts.link_groups import link_body_names
from contrack.core.rotations import matrix_to_quat, xyzw_to_wxyz
from contrack.retarget.config import RetargetConfig
from contrack.retarget.limits import FrameVelocityLimit
from contrack.retarget.object_model import ObjectModel, ObjectPoses
from contrack.retarget.object_terms import (
    ContactTargets,
    ContactTask,
    HandObjectDistances,
    ObjectClearanceLimit,
    PenetrationTask,
)
from contrack.retarget.targets import HandTargets
from contrack.retarget.tasks import SitePositionsTask
from contrack.robot.mjcf import RobotModelConfig
from contrack.robot.scene import BoundLayout, RobotLayout, build_robot_spec
from contrack.robot.spec import N_ARM, N_ARM_HAND, joint_limits

ARM_NEUTRAL = np.array([0.0, 0.3, 0.0, 0.6, np.pi, 1.5, 0.0])
"""Arm posture of the posture task: palm in front of the shoulder, fingers forward and slightly down,
forearm turned by pi (joint 5), as the release clips' arm solutions are (their medians: joint 2 ~ 0.2,
joint 4 ~ 0.6, joint 5 ~ pi, joint 6 ~ 1.5). Joint 1 is turned toward the first palm target."""

ARM_SEEDS = (
    ARM_NEUTRAL,
    ARM_NEUTRAL + [0, 0, 0, 0, 0, 0, np.pi / 2],
    ARM_NEUTRAL - [0, 0, 0, 0, 0, 0, np.pi / 2],
    ARM_NEUTRAL + [0, 0, 0, 0, 0, 0, np.pi],
    ARM_NEUTRAL - [0, 0, 0, 0, 0, 0, np.pi],
    np.array([0.0, -0.247, 0.0, 0.909, 0.0, 1.156, 0.0]),  # xArm "home" (docs/robot.md#neutral-postures)
)
"""Arm starting points for frame 0 (joint 1 turned toward the target): the neutral posture with the
palm rolled by 0, +-pi/2, +-pi about the forearm, and the xArm home pose. Frame 0 is solved from each; per
hand, the converged solution closest to :data:`ARM_NEUTRAL` wins."""

HAND_NEUTRAL = np.array([0.3, 0.3, 0.3, 0.0, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3])
"""A slightly curled XHAND1 (clip order): away from the straight-finger singularity at zero."""

ProgressFn = Callable[[int, int], None]


@dataclass(frozen=True)
class IKSolution:
    """Result of a per-frame solve.

    Attributes:
        qpos: (T, H, 19) joint angles, clip order, within the joint limits.
        iterations: (T,) QP steps taken per frame.
        converged: (T,) the frame's problem is solved: every tolerance met, the QP step vanished, or the
            objective stopped decreasing (a stationary point; see :meth:`FrameRetargeter._iterate`).
        frame_seconds: (T,) wall time spent on each frame.
        targets_met: (T,) every tracking tolerance met (reachable targets only).
    """

    qpos: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    frame_seconds: np.ndarray
    targets_met: np.ndarray | None = None

    @property
    def seconds(self) -> float:
        """Wall time of the whole solve."""
        return float(self.frame_seconds.sum())


def neutral_pose(
    sides: Sequence[str], base_translation: np.ndarray, palm_pos: np.ndarray, arm: np.ndarray = ARM_NEUTRAL
) -> np.ndarray:
    """(H, 19) start pose: ``arm`` (default :data:`ARM_NEUTRAL`) with joint 1 turned toward the palm
    targets ``palm_pos`` (H, 3), and :data:`HAND_NEUTRAL`; clipped to the joint limits."""
    base = np.asarray(base_translation, float).reshape(-1, 3)
    q = np.zeros((len(sides), N_ARM_HAND))
    q[:, :N_ARM] = arm
    q[:, N_ARM:] = HAND_NEUTRAL
    d = np.asarray(palm_pos, float).reshape(-1, 3) - base
    q[:, 0] = np.arctan2(d[:, 1], d[:, 0])
    return clip_to_limits(sides, q)


def velocity_bounds(sides: Sequence[str], fps: float, scale: float, hand_only: bool) -> np.ndarray:
    """(H, 19) largest joint change per frame: ``scale * v_max / fps`` (inf if scale is 0; arm 0 if hand_only)."""
    out = np.empty((len(sides), N_ARM_HAND))
    for h, side in enumerate(sides):
        out[h] = scale * joint_limits(side).velocity / fps if scale > 0 else np.inf  # type: ignore[arg-type]
    if hand_only:
        out[:, :N_ARM] = 0.0
    return out


def palm_quat_wxyz(palm_rot: np.ndarray) -> np.ndarray:
    """(..., 4) MuJoCo-order quaternions of rotation matrices (..., 3, 3)."""
    return xyzw_to_wxyz(matrix_to_quat(np.asarray(palm_rot, float)))


@dataclass(frozen=True)
class FrameScene:
    """What a frame sees besides its targets (all optional).

    Attributes:
        objects: world poses of the objects per frame (object-aware IK: the backend keeps the hand out of
            them and pulls the annotated link groups to their contact points).
        contacts: the contact annotation (link groups per object, object-frame points).
        reference: (T, H, 19) a given motion to stay close to (``refine``): each frame starts from it
            (within the velocity limits of the previous frame) and a posture task pulls toward it.
    """

    objects: ObjectPoses | None = None
    contacts: ContactTargets | None = None
    reference: np.ndarray | None = None


class FrameRetargeter(abc.ABC):
    """The per-frame retargeting loop, independent of the IK backend.

    A backend implements :meth:`_set_q`, :meth:`_get_q`, :meth:`_set_targets`, :meth:`_begin_frame`,
    :meth:`_step`, :meth:`_hand_errors` and :meth:`_objective`; this class sequences frames, seeds frame 0
    and decides when a frame is done (every tolerance met, the step vanished, the objective stopped
    decreasing, or the iteration cap).
    """

    def __init__(self, layout: RobotLayout, fps: float, config: RetargetConfig, hand_only: bool):
        self.layout = layout
        self.config = cfg = config
        self.fps = float(fps)
        self.hand_only = hand_only
        self.max_change = velocity_bounds(layout.sides, self.fps, cfg.velocity_limit_scale, hand_only)
        self._tol = np.array([cfg.tip_tolerance, cfg.palm_position_tolerance, cfg.palm_orientation_tolerance])
        # Met tolerances bound the tracking objective; above (4x) this it is not worth checking them.
        self._met_bound = (
            4.0
            * layout.n_hands
            * (
                5 * (cfg.tip_cost * cfg.tip_tolerance) ** 2
                + (cfg.palm_position_cost * cfg.palm_position_tolerance) ** 2
                + (cfg.palm_orientation_cost * cfg.palm_orientation_tolerance) ** 2
            )
        )

    @property
    def sides(self) -> tuple[str, ...]:
        return self.layout.sides

    # ---- backend interface -----------------------------------------------------------------------
    @abc.abstractmethod
    def _set_q(self, qpos: np.ndarray) -> None:
        """Set the state to the clip-order posture (H, 19) and update kinematics."""

    @abc.abstractmethod
    def _get_q(self) -> np.ndarray:
        """The current clip-order posture (H, 19) (a copy)."""

    @abc.abstractmethod
    def _set_targets(self, palm_pos: np.ndarray, palm_rot: np.ndarray, palm_quat: np.ndarray, tips: np.ndarray) -> None:
        """Targets of one frame: (H, 3), (H, 3, 3), (H, 4) (w x y z, the same rotation), (H, 5, 3)."""

    @abc.abstractmethod
    def _begin_frame(self, reference: np.ndarray | None) -> None:
        """Bound this frame's solution to ``reference +- max_change`` (None: no velocity bound)."""

    @abc.abstractmethod
    def _step(self, with_posture: bool) -> float:
        """One QP step applied to the state; returns the largest joint change (rad)."""

    @abc.abstractmethod
    def _hand_errors(self) -> np.ndarray:
        """(H, 3) worst tip distance (m), palm position error (m), palm rotation chord (~rad)."""

    @abc.abstractmethod
    def _objective(self) -> float:
        """The frame's objective at the current state: every weighted residual squared, the posture
        task of the first step excepted."""

    def _object_excess(self) -> float:
        """How far the object terms are from satisfied (m): deepest penetration past the clearance, largest
        contact gap past its dead band; 0 without object terms."""
        return 0.0

    def _targets_met(self) -> bool:
        return bool(
            (self._hand_errors() / self._tol).max() <= 1.0 and self._object_excess() <= self.config.tip_tolerance
        )

    def _set_frame_scene(self, t: int) -> None:
        """Backends with object terms point them at frame ``t`` of the scene given to :meth:`solve`."""
        if self._scene.objects is not None or self._scene.contacts is not None or self._scene.reference is not None:
            raise ValueError(f"{type(self).__name__} has no object or reference terms (use the mink solver)")

    # ---- the loop --------------------------------------------------------------------------------
    def solve(
        self,
        targets: HandTargets,
        q_start: np.ndarray | None = None,
        progress: ProgressFn | None = None,
        scene: FrameScene | None = None,
    ) -> IKSolution:
        """Track ``targets`` frame by frame.

        Args:
            targets: world-frame targets (T frames, this retargeter's hands); see :func:`check_targets`.
            q_start: (H, 19) posture to start frame 0 from. Default: frame 0 is solved from every arm
                seed of :data:`ARM_SEEDS` and, per hand, the converged solution closest to the neutral
                posture is kept (``scene.reference[0]`` when a reference is given). With ``hand_only``
                the arm joints of ``q_start`` stay fixed throughout.
            progress: called as ``progress(frame, T)`` every 50 frames and at the end.
            scene: objects, contact annotation and reference motion (:class:`FrameScene`).
        """
        cfg = self.config
        T, H = targets.num_frames, targets.num_hands
        if self.layout.n_hands != H:
            raise ValueError(f"targets have {H} hands, the retargeter {self.layout.n_hands}")
        self._scene = scene or FrameScene()
        reference = self._scene.reference
        if reference is not None:
            reference = clip_to_limits(self.sides, np.asarray(reference, np.float64).transpose(1, 0, 2)).transpose(
                1, 0, 2
            )
            if q_start is None:
                q_start = reference[0]
        self._neutral = neutral_pose(self.sides, self.layout.base_translation, targets.palm_pos[0])
        self._set_posture_target(self._neutral)
        palm_pos = np.asarray(targets.palm_pos, float)
        palm_rot = np.asarray(targets.palm_rot, float)
        palm_quat = palm_quat_wxyz(palm_rot)
        tips = np.asarray(targets.tips, float)

        qpos = np.empty((T, H, N_ARM_HAND))
        iterations = np.zeros(T, dtype=np.int32)
        converged = np.zeros(T, dtype=bool)
        met = np.zeros(T, dtype=bool)
        frame_seconds = np.zeros(T)
        for t in range(T):
            tic = time.perf_counter()
            self._set_targets(palm_pos[t], palm_rot[t], palm_quat[t], tips[t])
            self._set_frame_scene(t)
            if t == 0:
                iterations[0], converged[0] = self._first_frame(q_start)
            else:
                if reference is not None:  # start from the given motion, inside this frame's velocity box
                    self._set_q(np.clip(reference[t], qpos[t - 1] - self.max_change, qpos[t - 1] + self.max_change))
                self._begin_frame(qpos[t - 1])
                iterations[t], converged[t] = self._iterate(cfg.max_iterations)
            met[t] = self._targets_met()
            qpos[t] = self._get_q()
            if t > 0:
                # The QP meets the velocity box to its tolerance (~1e-6 rad); make it exact.
                held = np.clip(qpos[t], qpos[t - 1] - self.max_change, qpos[t - 1] + self.max_change)
                if not np.array_equal(held, qpos[t]):
                    qpos[t] = held
                    self._set_q(held)
            frame_seconds[t] = time.perf_counter() - tic
            if progress is not None and (t % 50 == 0 or t == T - 1):
                progress(t + 1, T)
        # QP tolerances can leave a joint ~1e-6 rad past a limit; report the solution within them.
        qpos = clip_to_limits(self.sides, qpos.transpose(1, 0, 2)).transpose(1, 0, 2)
        return IKSolution(qpos, iterations, converged, frame_seconds, met)

    def _set_posture_target(self, qpos: np.ndarray) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Backends with a posture task point it at ``qpos`` (H, 19)."""

    def _first_frame(self, q_start: np.ndarray | None) -> tuple[int, bool]:
        """Solve frame 0 without velocity limits, from ``q_start`` or from every arm seed."""
        cfg = self.config
        if q_start is not None or self.hand_only:
            self._set_q(self._neutral if q_start is None else np.asarray(q_start, float))
            self._begin_frame(None)
            return self._iterate(cfg.first_frame_iterations)
        best_q = self._neutral.copy()
        best_score = np.full(self.layout.n_hands, np.inf)
        total = 0
        for arm in ARM_SEEDS:
            seed = self._neutral.copy()
            seed[:, 1:N_ARM] = arm[1:]
            self._set_q(clip_to_limits(self.sides, seed))
            self._begin_frame(None)
            total += self._iterate(cfg.seed_iterations)[0]
            q = self._get_q()
            # Unconverged hands score by their relative error (x 1e6), converged ones by posture distance.
            miss = np.maximum(self._hand_errors() / self._tol - 1.0, 0.0).max(axis=1)
            score = np.sum((q[:, :N_ARM] - self._neutral[:, :N_ARM]) ** 2, axis=1) + 1e6 * miss
            better = score < best_score
            best_q[better], best_score[better] = q[better], score[better]
        self._set_q(best_q)
        self._begin_frame(None)
        k, ok = self._iterate(cfg.first_frame_iterations)
        return total + k, ok

    def _iterate(self, cap: int) -> tuple[int, bool]:
        """QP steps until done or ``cap``; returns (steps, converged).

        Each step is taken within a trust region (no joint moves more than the radius, at first
        ``max_step``). From the second step on, a step that raises the frame's objective is undone and
        the radius divided by 4: the distance rows of the object terms are linear only near the current
        posture, and a contact set that changes within a step would otherwise make the steps oscillate.

        Converged (the frame's problem is solved, whether or not its targets are reachable): every
        tracking tolerance is met and no object term is active (or the objective is below
        ``objective_floor``), the QP step vanished or the trust region shrank below ``step_tolerance``,
        or from the second step on the objective decreased by less than ``objective_tolerance``
        (relative): a stationary point, as when a joint position or speed limit, or the object, holds a
        target out of reach. Not converged: the cap was reached while the objective still fell. The first
        step carries the posture task, so the objective is compared from the second step on.
        """
        cfg = self.config
        radius = cfg.max_step
        self._set_trust_region(radius)
        f = self._objective()
        if f <= cfg.objective_floor or (f <= self._met_bound and self._targets_met()):
            return 0, True
        for k in range(1, cap + 1):
            before = self._get_q() if k >= 2 else None
            step = self._step(with_posture=k == 1)
            trial = self._objective()
            if before is not None and trial > f:
                self._set_q(before)  # undo, and try again closer by
                radius *= 0.25
                if radius < cfg.step_tolerance:
                    self._set_trust_region(cfg.max_step)
                    return k, True
                self._set_trust_region(radius)
                continue
            previous, f = f, trial
            if f <= cfg.objective_floor or step < cfg.step_tolerance or (f <= self._met_bound and self._targets_met()):
                self._set_trust_region(cfg.max_step)
                return k, True
            if k >= 2 and (previous - f) <= cfg.objective_tolerance * previous:
                self._set_trust_region(cfg.max_step)
                return k, True
        self._set_trust_region(cfg.max_step)
        return cap, False

    def _set_trust_region(self, radius: float) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Backends bound every joint's change in one step by ``radius`` (rad)."""


def clip_to_limits(sides: Sequence[str], qpos: np.ndarray) -> np.ndarray:
    """(H, 19) postures clipped to each side's joint limits."""
    out = np.array(qpos, dtype=np.float64)
    for h, side in enumerate(sides):
        lim = joint_limits(side)  # type: ignore[arg-type]
        out[h] = np.clip(out[h], lim.lower, lim.upper)
    return out


class MinkRetargeter(FrameRetargeter):
    """Per-frame IK with mink on our MuJoCo model (see the module docstring).

    The model, configuration, tasks and limits are built once; :meth:`solve` only writes targets in place.
    """

    def __init__(
        self,
        is_rhand: Sequence[int] | np.ndarray,
        base_translation: np.ndarray,
        fps: float,
        config: RetargetConfig | None = None,
        hand_only: bool = False,
        object_model: ObjectModel | None = None,
    ):
        cfg = config or RetargetConfig()
        if object_model is None:
            spec, layout = build_robot_spec(
                is_rhand, base_translation, config=RobotModelConfig(arm_visuals=False), ground=False
            )
            model = spec.compile()
        else:
            model, layout = object_model.model, object_model.layout
        super().__init__(layout, fps, cfg, hand_only)
        self.model: mujoco.MjModel = model
        self.ids: BoundLayout = self.layout.bind(self.model)
        self.object_model = object_model
        self.configuration = mink.Configuration(self.model)
        self._qadr = self.ids.qpos_adr.reshape(-1)
        self._dofadr = self.ids.dof_adr.reshape(-1)
        H = self.layout.n_hands

        self.palm_tasks = (
            []
            if hand_only
            else [
                mink.FrameTask(int(b), "body", cfg.palm_position_cost, cfg.palm_orientation_cost)
                for b in self.ids.palm_body
            ]
        )
        for task in self.palm_tasks:
            task.set_target(mink.SE3.identity())
        self.tip_task = SitePositionsTask(self.model, self.ids.tip_site.reshape(-1), cfg.tip_cost)
        posture_cost = np.zeros(self.model.nv)
        posture_cost[self._dofadr] = np.tile(posture_costs(cfg, hand_only), H)
        self.posture_task = mink.PostureTask(self.model, cost=posture_cost)
        self.tasks: list[mink.Task] = [*self.palm_tasks, self.tip_task]
        self.first_step_tasks = [*self.tasks, self.posture_task] if posture_cost.any() else self.tasks

        max_change = np.full(self.model.nv, np.inf)
        max_change[self._dofadr] = self.max_change.reshape(-1)
        self.velocity_limit = FrameVelocityLimit(self.model, max_change, cfg.max_step)
        self.limits: list[mink.Limit] = [
            mink.ConfigurationLimit(self.model, gain=cfg.limit_gain),
            self.velocity_limit,
        ]
        self._palm_pos = np.zeros((H, 3))
        self._palm_rot = np.tile(np.eye(3).reshape(1, 9), (H, 1))

        # the given motion to stay close to (refine): a posture task in every step, target set per frame
        self.reference_task: mink.PostureTask | None = None
        # object terms (object_model given): clearance limit, push-out and contact tasks
        self.distances: HandObjectDistances | None = None
        self.contact_task: ContactTask | None = None
        self.penetration_task: PenetrationTask | None = None
        if object_model is not None:
            self.distances = HandObjectDistances(object_model)
            self.penetration_task = PenetrationTask(self.distances, cfg.object_clearance, cfg.penetration_cost)
            geom_of_body = dict(
                zip(self.ids.collision_body.reshape(-1).tolist(), self.ids.collision_geom.reshape(-1).tolist())
            )
            link_geoms = np.array(
                [[geom_of_body[self.model.body(b).id] for b in link_body_names(side)] for side in self.sides]
            )
            self.contact_task = ContactTask(
                self.model, link_geoms, cfg.contact_cost, cfg.contact_tolerance, cfg.contact_mode, self.distances
            )
            self.limits.append(ObjectClearanceLimit(self.distances, cfg.object_clearance, cfg.clearance_gain))
            self.tasks += [self.penetration_task, self.contact_task]
            self.first_step_tasks += [self.penetration_task, self.contact_task]

    def full_q(self, qpos: np.ndarray) -> np.ndarray:
        """Model ``qpos`` (nq,) of a clip-order posture (H, 19)."""
        q = self.model.qpos0.copy()
        q[self._qadr] = np.asarray(qpos, float).reshape(-1)
        return q

    def _set_q(self, qpos: np.ndarray) -> None:
        self.configuration.update(self.full_q(qpos))
        self._update_object_terms()

    def _update_object_terms(self) -> None:
        if self.distances is not None:
            self.distances.update(self.configuration.data)
            assert self.contact_task is not None
            self.contact_task.update(self.configuration.data)

    def _set_frame_scene(self, t: int) -> None:
        scene = self._scene
        if scene.reference is not None:
            if self.reference_task is None:
                cost = np.zeros(self.model.nv)
                cost[self._dofadr] = np.tile(reference_costs(self.config), self.layout.n_hands)
                self.reference_task = mink.PostureTask(self.model, cost=cost)
            if self.reference_task not in self.tasks:
                self.tasks.append(self.reference_task)
                self.first_step_tasks.append(self.reference_task)
            target = self.full_q(scene.reference[t])
            self.reference_task.set_target(target)
            self.posture_task.set_target(target)  # the first-step posture pull goes to the given motion too
        elif self.reference_task is not None and self.reference_task in self.tasks:
            self.tasks.remove(self.reference_task)
            self.first_step_tasks.remove(self.reference_task)
        if self.object_model is None:
            if scene.objects is not None or scene.contacts is not None:
                raise ValueError("object terms need a retargeter built with an object model")
            return
        if scene.objects is not None:
            scene.objects.apply(self.configuration.data, self.object_model.mocap_ids, t)
        assert self.contact_task is not None
        hand, link, obj, points = contact_points_world(scene.contacts, scene.objects, t)
        self.contact_task.set_targets(hand, link, points, obj)
        self._update_object_terms()

    def _get_q(self) -> np.ndarray:
        return self.configuration.q[self._qadr].reshape(self.layout.n_hands, N_ARM_HAND)

    def _set_posture_target(self, qpos: np.ndarray) -> None:
        self.posture_task.set_target(self.full_q(qpos))

    def _set_targets(self, palm_pos: np.ndarray, palm_rot: np.ndarray, palm_quat: np.ndarray, tips: np.ndarray) -> None:
        for h, task in enumerate(self.palm_tasks):
            target = task.transform_target_to_world
            assert target is not None  # every palm task gets its target in __init__
            pose = target.wxyz_xyz
            pose[:4], pose[4:] = palm_quat[h], palm_pos[h]
        self.tip_task.targets[:] = tips.reshape(-1, 3)
        self._palm_pos[:] = palm_pos
        self._palm_rot[:] = palm_rot.reshape(-1, 9)

    def _begin_frame(self, reference: np.ndarray | None) -> None:
        if reference is None:
            self.velocity_limit.release(self.configuration.q)
        else:
            self.velocity_limit.set_reference(self.full_q(reference))

    def _step(self, with_posture: bool) -> float:
        cfg, conf = self.config, self.configuration
        tasks = self.first_step_tasks if with_posture else self.tasks
        dq = mink.solve_ik(conf, tasks, 1.0, cfg.qp_solver, cfg.damping, limits=self.limits)
        conf.integrate_inplace(dq, 1.0)
        self._update_object_terms()
        return float(np.abs(dq).max())

    def _set_trust_region(self, radius: float) -> None:
        self.velocity_limit.max_step = float(radius)

    def _objective(self) -> float:
        conf = self.configuration
        total = 0.0
        for task in self.tasks:
            if isinstance(task, (PenetrationTask, ContactTask)):
                total += task.value()
            else:
                e = task.cost * task.compute_error(conf)
                total += float(e @ e)
        return total

    def _object_excess(self) -> float:
        if self.distances is None:
            return 0.0
        assert self.contact_task is not None
        pen = float((self.config.object_clearance - self.distances.dist).max(initial=0.0))
        gap = float(self.contact_task._err.max(initial=0.0))
        return max(pen, gap)

    def _hand_errors(self) -> np.ndarray:
        data, H = self.configuration.data, self.layout.n_hands
        out = np.zeros((H, 3))
        out[:, 0] = self.tip_task.distances(self.configuration).reshape(H, -1).max(axis=1)
        if not self.hand_only:
            palm = self.ids.palm_body
            out[:, 1] = np.linalg.norm(data.xpos[palm] - self._palm_pos, axis=1)
            # ||R - R*||_F = 2 sqrt(2) sin(angle / 2) ~ sqrt(2) angle
            out[:, 2] = np.linalg.norm(data.xmat[palm] - self._palm_rot, axis=1) / np.sqrt(2.0)
        return out


def reference_costs(config: RetargetConfig) -> np.ndarray:
    """(19,) cost per joint of the pull toward a given motion (``refine``), clip order."""
    return np.r_[np.full(N_ARM, config.reference_arm_cost), np.full(N_ARM_HAND - N_ARM, config.reference_hand_cost)]


def contact_points_world(
    contacts: ContactTargets | None, objects: ObjectPoses | None, t: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Frame ``t``'s active contacts: hand, link and object indices (K,) and world points (K, 3)."""
    if contacts is None or objects is None:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3))
    h, o, l = np.nonzero(contacts.flags[t])
    local = contacts.points[t, h, o, l]
    world = np.einsum("kij,kj->ki", objects.rot[t, o], local) + objects.pos[t, o]
    return h, l, o, world


def posture_costs(config: RetargetConfig, hand_only: bool) -> np.ndarray:
    """(19,) posture cost per joint, clip order (arm joints 0 when they are frozen)."""
    arm = 0.0 if hand_only else config.arm_posture_cost
    return np.r_[np.full(N_ARM, arm), np.full(N_ARM_HAND - N_ARM, config.hand_posture_cost)]
