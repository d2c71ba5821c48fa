"""The same per-frame IK solved with placo, as a second backend (``--solver placo``).

placo (Rhoban; Pinocchio kinematics, its own QP) works on a URDF, so the robot scene is generated from
our model data (:func:`contrack.retarget.urdf.cached_scene_urdf`) at run time. The problem per QP step
is the mink backend's, term by term:

* palm: a soft frame task per hand (placo weight = mink cost squared, position and orientation);
* fingertips: a soft position task per tip frame;
* posture: a soft joints task toward the neutral posture, weighted only in a frame's first step;
* damping: placo's regularisation task with the same magnitude;
* joint position limits: placo's joint-limit constraint, with each joint's limits narrowed per frame to
  ``[q_prev - v_max dt, q_prev + v_max dt]`` (the velocity limit across frames);
* trust region: placo's velocity-limit constraint with ``dt = 1`` and every velocity limit set to
  ``max_step`` (so one step moves no joint more than ``max_step``).

Frames, seeds and stopping rules are those of :class:`contrack.retarget.ik.FrameRetargeter`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from contrack.retarget.config import RetargetConfig
from contrack.retarget.ik import FrameRetargeter, posture_costs
from contrack.retarget.urdf import cached_scene_urdf, tip_frame_name
from contrack.robot.scene import RobotLayout, sides_of
from contrack.robot.spec import FINGERS, N_ARM, N_ARM_HAND, PALM_LINK, joint_limits, model_joint_names


class PlacoRetargeter(FrameRetargeter):
    """Per-frame IK with placo on a URDF generated from our model (see the module docstring)."""

    def __init__(
        self,
        is_rhand: Sequence[int] | np.ndarray,
        base_translation: np.ndarray,
        fps: float,
        config: RetargetConfig | None = None,
        hand_only: bool = False,
    ):
        import placo

        cfg = config or RetargetConfig()
        base = np.asarray(base_translation, dtype=np.float64).reshape(-1, 3)
        layout = RobotLayout(sides=sides_of(is_rhand), base_translation=base.copy())
        super().__init__(layout, fps, cfg, hand_only)
        self.urdf_path = cached_scene_urdf(is_rhand, base)
        self.robot = placo.RobotWrapper(str(self.urdf_path), placo.Flags.ignore_collisions)
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        self.solver.dt = 1.0
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)

        self.joint_names = [model_joint_names(side) for side in self.sides]  # type: ignore[arg-type]
        self._qidx = np.array([[self.robot.get_joint_offset(n) for n in names] for names in self.joint_names])
        self._lower = np.stack([joint_limits(side).lower for side in self.sides])  # type: ignore[arg-type]
        self._upper = np.stack([joint_limits(side).upper for side in self.sides])  # type: ignore[arg-type]
        for names in self.joint_names:
            for n in names:
                self.robot.set_velocity_limit(n, cfg.max_step)
            if hand_only:
                for n in names[:N_ARM]:
                    self.solver.mask_dof(n)

        self.palm_frames = [PALM_LINK.format(side=side) for side in self.sides]
        self.tip_frames = [[tip_frame_name(side, f) for f in FINGERS] for side in self.sides]  # type: ignore[arg-type]
        self.palm_tasks = []
        if not hand_only:
            for frame in self.palm_frames:
                task = self.solver.add_frame_task(frame, np.eye(4))
                task.configure(frame, "soft", cfg.palm_position_cost**2, cfg.palm_orientation_cost**2)
                self.palm_tasks.append(task)
        self.tip_tasks = []
        for frames in self.tip_frames:
            for frame in frames:
                task = self.solver.add_position_task(frame, np.zeros(3))
                task.configure(frame, "soft", cfg.tip_cost**2)
                self.tip_tasks.append(task)
        costs = posture_costs(cfg, hand_only)
        self._posture_groups = []
        for lo, hi, name in ((0, N_ARM, "arm"), (N_ARM, N_ARM_HAND, "hand")):
            weight = float(costs[lo]) ** 2
            if weight > 0:
                task = self.solver.add_joints_task()
                task.configure(f"posture_{name}", "soft", 0.0)
                self._posture_groups.append((task, lo, hi, name, weight))
        if cfg.damping > 0:
            self.solver.add_regularization_task(cfg.damping)
        self._palm_pos = np.zeros((layout.n_hands, 3))
        self._palm_rot = np.tile(np.eye(3), (layout.n_hands, 1, 1))

    # ---- backend interface -----------------------------------------------------------------------
    def _set_q(self, qpos: np.ndarray) -> None:
        self.robot.state.q[self._qidx.reshape(-1)] = np.asarray(qpos, float).reshape(-1)
        self.robot.update_kinematics()

    def _get_q(self) -> np.ndarray:
        return np.array(self.robot.state.q[self._qidx])

    def _set_posture_target(self, qpos: np.ndarray) -> None:
        for task, lo, hi, _, _ in self._posture_groups:
            task.set_joints(
                {
                    n: float(qpos[h, j])
                    for h, names in enumerate(self.joint_names)
                    for j, n in enumerate(names)
                    if lo <= j < hi
                }
            )

    def _set_targets(self, palm_pos: np.ndarray, palm_rot: np.ndarray, palm_quat: np.ndarray, tips: np.ndarray) -> None:
        for h, task in enumerate(self.palm_tasks):
            pose = np.eye(4)
            pose[:3, :3], pose[:3, 3] = palm_rot[h], palm_pos[h]
            task.T_world_frame = pose
        for task, target in zip(self.tip_tasks, tips.reshape(-1, 3)):
            task.target_world = target
        self._palm_pos[:] = palm_pos
        self._palm_rot[:] = palm_rot

    def _begin_frame(self, reference: np.ndarray | None) -> None:
        if reference is None:
            lower, upper = self._lower, self._upper
            if self.hand_only:
                q = self._get_q()
                lower, upper = lower.copy(), upper.copy()
                lower[:, :N_ARM] = upper[:, :N_ARM] = q[:, :N_ARM]
        else:
            lower = np.maximum(self._lower, reference - self.max_change)
            upper = np.minimum(self._upper, reference + self.max_change)
        for h, names in enumerate(self.joint_names):
            for j, n in enumerate(names):
                self.robot.set_joint_limits(n, float(lower[h, j]), float(upper[h, j]))

    def _step(self, with_posture: bool) -> float:
        for task, _, _, name, weight in self._posture_groups:
            task.configure(f"posture_{name}", "soft", weight if with_posture else 0.0)
        before = self._get_q()
        self.solver.solve(True)
        self.robot.update_kinematics()
        return float(np.abs(self._get_q() - before).max())

    def _hand_errors(self) -> np.ndarray:
        H = self.layout.n_hands
        out = np.zeros((H, 3))
        for h in range(H):
            tips = np.array([self.robot.get_T_world_frame(f)[:3, 3] for f in self.tip_frames[h]])
            out[h, 0] = np.linalg.norm(tips - self._target_tips(h), axis=1).max()
            if not self.hand_only:
                pose = self.robot.get_T_world_frame(self.palm_frames[h])
                out[h, 1] = np.linalg.norm(pose[:3, 3] - self._palm_pos[h])
                out[h, 2] = np.linalg.norm(pose[:3, :3] - self._palm_rot[h]) / np.sqrt(2.0)
        return out

    def _set_trust_region(self, radius: float) -> None:
        for names in self.joint_names:
            for n in names:
                self.robot.set_velocity_limit(n, float(radius))

    def _objective(self) -> float:
        cfg, total = self.config, 0.0
        for h in range(self.layout.n_hands):
            tips = np.array([self.robot.get_T_world_frame(f)[:3, 3] for f in self.tip_frames[h]])
            total += cfg.tip_cost**2 * float(np.sum((tips - self._target_tips(h)) ** 2))
            if not self.hand_only:
                pose = self.robot.get_T_world_frame(self.palm_frames[h])
                total += cfg.palm_position_cost**2 * float(np.sum((pose[:3, 3] - self._palm_pos[h]) ** 2))
                total += cfg.palm_orientation_cost**2 * float(np.sum((pose[:3, :3] - self._palm_rot[h]) ** 2)) / 2.0
        return total

    def _target_tips(self, h: int) -> np.ndarray:
        return np.array([task.target_world for task in self.tip_tasks[5 * h : 5 * h + 5]])
