"""ConTrack on a feasible plan: a trajectory's joint targets as the feed-forward base of the residual.

``contrack train CLIP --plan TRAJ`` (docs/training.md#training-on-a-plan) takes a trajectory file
(:mod:`contrack.datasets.trajectory`, e.g. a ``contrack spider`` output made for the same clip) and
replaces the base of the residual action: ``q_tar = q_plan[f] + clip(a, -1, 1) * scale`` instead of
``q_ref[f] + ...``. Everything else still compares with the retargeted human reference: observations,
rewards (style and contact priors included), terminations and the evaluation metrics. A zero residual
therefore replays the plan exactly as ``contrack eval TRAJ`` re-simulates it.

:class:`PlanEnv` wraps the run's MuJoCo env (:class:`contrack.sim.env.TrackingEnv`) and is used by every
command that rolls out a plan run's policy (training, its periodic evaluation, ``eval RUN``,
``export-real``, ``stream``, ``render``). Its :meth:`PlanEnv.reference_states`, the reset library's initial
states and the default states of mid-clip resets, are the plan's own states (its re-simulation from the
reference frame-0 state, :func:`plan_states`) up to the frame where that re-simulation first breaks the
evaluation thresholds, and the reference states after it: a mid-clip start on the plan then continues the
plan instead of jumping from the human pose to the plan's.

The run records the plan as an absolute path with the sha256 of its bytes (``config.json`` and the
checkpoint, beside the clip); :func:`run_plan` refuses a plan that is missing or changed since training.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contrack.core.errors import UserError, field_error
from contrack.datasets.trajectory import Trajectory, read_trajectory
from contrack.evaluation.episodes import run_episodes
from contrack.evaluation.metrics import first_break
from contrack.sim.api import StepResult, TrackingEnvAPI
from contrack.sim.env import TrackingEnv
from contrack.sim.factory import make_replay_env
from contrack.sim.physics import ModelParams
from contrack.train.run_folder import file_sha256


@dataclass(frozen=True)
class Plan:
    """A plan as a run uses it: the joint targets (float64, clip joint order) and where they came from."""

    path: str  # absolute path of the trajectory file
    sha256: str  # of its bytes
    q_target: np.ndarray  # (T, 19 H)
    method: str  # the method that made it (the file's ``method``)
    rate_hz: float
    hands: int


def load_plan(path: str | Path, clip: str | Path) -> Plan:
    """Read a plan trajectory for ``clip``; refuse one made for another clip (by name) or of another length."""
    path = Path(path)
    if not path.is_file():
        raise field_error(path, "--plan", "file not found", "a trajectory file (contrack spider --out)")
    traj = read_trajectory(path)
    if Path(clip).is_file() and traj.clip_name != Path(clip).stem:
        raise field_error(path, "clip", f"made for {traj.clip_name}", f"a trajectory of {Path(clip).stem}")
    return _plan(traj, path)


def _plan(traj: Trajectory, path: Path) -> Plan:
    q = np.asarray(traj.q_target, dtype=np.float64).reshape(traj.num_frames, -1)
    return Plan(
        str(path.resolve()), file_sha256(path), q, traj.method, float(traj.rate_hz), int(traj.q_target.shape[1])
    )


def run_plan(run_dir: str | Path, plan: str | None, sha256: str | None, clip: str) -> Plan | None:
    """The plan a run was trained on (None for a run without one), refused when missing or changed since training."""
    if plan is None:
        return None
    path = Path(plan)
    if not path.is_file():
        raise UserError(f"{run_dir}: its plan {plan} is missing (the policy's residual is added to it)")
    loaded = load_plan(path, clip)
    if sha256 is not None and loaded.sha256 != sha256:
        raise UserError(
            f"{run_dir}: its plan {plan} changed since training "
            f"(sha256 {sha256[:12]}... then, {loaded.sha256[:12]}... now)"
        )
    return loaded


def plan_states(env: TrackingEnv, q_plan: np.ndarray) -> np.ndarray:
    """(T, state_dim): the state a zero-residual episode on the plan has at each frame, up to the frame where
    the plan's re-simulation first breaks the evaluation thresholds; the reference state from there on."""
    replay = make_replay_env(env.clip, nthread=1, scene=env.scene, config=env.config)
    try:
        run = run_episodes(replay, q_target=q_plan, trace=True)
    finally:
        replay.close()
    states = env.reference_states()
    trace, rec = run.trace, run.records[0] if run.records else None
    if trace is None or rec is None:
        return states
    row = first_break(rec.obj_pos_err, rec.obj_rot_err)
    good = len(rec.frames) if row is None else int(row)  # states[k] precedes the step scored at frame k
    good = min(good + 1, len(trace.states), len(states))
    keep = np.isfinite(trace.states[:good]).all(axis=1)
    states[:good][keep] = trace.states[:good][keep]
    return states


class PlanEnv:
    """A :class:`~contrack.sim.api.TrackingEnvAPI` env whose residual actions are added to a plan's targets.

    Args:
        env: the MuJoCo env of the clip (training or evaluation).
        q_plan: (T, action_dim) the plan's joint targets.
        states: (T, state_dim) the plan's states (:func:`plan_states`); computed when first needed otherwise.
    """

    def __init__(self, env: TrackingEnv, q_plan: np.ndarray, states: np.ndarray | None = None):
        q = np.asarray(q_plan, dtype=np.float64)
        if q.shape != (env.num_frames, env.action_dim):
            raise ValueError(f"plan has shape {q.shape}, the env needs ({env.num_frames}, {env.action_dim})")
        self.inner = env
        self.q_plan = q
        self._states = states
        self.frame = env.frame.copy()
        self.done = env.done.copy()

    # ---- the plan ----------------------------------------------------------------------------------
    @property
    def q_ref(self) -> np.ndarray:
        """(T, action_dim) the targets of a zero residual action: the plan's."""
        return self.q_plan

    def reference_states(self) -> np.ndarray:
        """(T, state_dim) the plan's states where it tracks, the reference states after (:func:`plan_states`)."""
        if self._states is None:
            self._states = plan_states(self.inner, self.q_plan)
        return self._states.copy()

    def reset_envs(self, env_ids: np.ndarray, start_frames: np.ndarray, states: np.ndarray | None = None) -> np.ndarray:
        ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        frames = np.clip(np.broadcast_to(np.asarray(start_frames, dtype=np.int64), ids.shape), 0, self.num_frames - 1)
        if states is None and (frames > 0).any():
            states = self.reference_states()[frames]
        obs = self.inner.reset_envs(ids, frames, states)
        self.frame[ids] = frames
        self.done[ids] = False
        return obs

    def step(self, actions: np.ndarray) -> StepResult:
        a = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, self.action_dim)
        a = np.clip(np.nan_to_num(a, nan=0.0, posinf=1.0, neginf=-1.0), -1.0, 1.0)
        f = np.minimum(self.frame, self.num_frames - 1)
        return self.step_targets(self.q_plan[f] + a * self.inner.action_scale)

    def step_targets(self, q_target: np.ndarray) -> StepResult:
        running = ~self.done
        res = self.inner.step_targets(q_target)
        ended = np.asarray(res.terminated, dtype=bool) | np.asarray(res.truncated, dtype=bool)
        scored = np.asarray(res.frame, dtype=np.int64)  # as the env: the next frame, or this one where it ended
        new = np.where(ended, scored, np.minimum(scored + 1, self.num_frames - 1))
        self.frame[running] = new[running]
        self.done |= ended
        return res

    # ---- the rest is the wrapped env's --------------------------------------------------------------
    @property
    def num_envs(self) -> int:
        return self.inner.num_envs

    @property
    def num_frames(self) -> int:
        return self.inner.num_frames

    @property
    def obs_dim(self) -> int:
        return self.inner.obs_dim

    @property
    def critic_obs_dim(self) -> int:
        return self.inner.critic_obs_dim

    @property
    def action_dim(self) -> int:
        return self.inner.action_dim

    @property
    def state_dim(self) -> int:
        return self.inner.state_dim

    @property
    def action_scale(self) -> np.ndarray:
        return self.inner.action_scale

    @property
    def hands(self) -> tuple[str, ...]:
        return self.inner.hands

    @property
    def eval_mode(self) -> bool:
        return self.inner.eval_mode

    @property
    def unstable_count(self) -> int:
        return self.inner.unstable_count

    @property
    def thresholds(self) -> tuple[float, float]:
        return self.inner.thresholds

    def capture_states(self, env_ids: np.ndarray | None = None) -> np.ndarray:
        return self.inner.capture_states(env_ids)

    def observations(self) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.observations()

    def update_curriculum(self, success: np.ndarray | float) -> None:
        self.inner.update_curriculum(success)

    def set_eval_mode(self, on: bool = True) -> None:
        self.inner.set_eval_mode(on)

    def state_dict(self) -> dict[str, Any]:
        return self.inner.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.inner.load_state_dict(state)

    def close(self) -> None:
        self.inner.close()

    # per-env physics and displaced starts (PerturbableEnvAPI, the perturbed evaluation): the wrapped env's
    def set_physics_params(self, env_ids: np.ndarray, params: ModelParams) -> None:
        self.inner.set_physics_params(env_ids, params)

    @property
    def physics_params(self) -> ModelParams:
        return self.inner.physics_params

    def reseed(self, seed: int) -> None:
        self.inner.reseed(seed)

    def displace_objects(self, states: np.ndarray, translation: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        return self.inner.displace_objects(states, translation, yaw)

    # virtual object guidance (GuidedEnvAPI): the wrapped env's
    def set_virtual_gain(self, gains: np.ndarray | float, damping: np.ndarray | float | None = None) -> None:
        self.inner.set_virtual_gain(gains, damping)

    @property
    def virtual_gain(self) -> np.ndarray:
        return self.inner.virtual_gain

    @property
    def virtual_wrench(self) -> np.ndarray:
        return self.inner.virtual_wrench

    def virtual_assistance(self) -> np.ndarray:
        return self.inner.virtual_assistance()


def plan_env(env: TrackingEnvAPI, plan: Plan | None) -> TrackingEnvAPI:
    """``env`` on ``plan`` (:class:`PlanEnv`), or ``env`` itself without a plan; refuses a plan that does not fit."""
    if plan is None:
        return env
    if not isinstance(env, TrackingEnv):
        raise UserError("--plan needs the MuJoCo env (--env mujoco): a plan holds robot joint targets")
    rate = 1.0 / env.config.sim.control_dt
    if abs(plan.rate_hz - rate) > 1e-6:
        raise field_error(plan.path, "rate_hz", f"{plan.rate_hz:g}", f"{rate:g} (the action rate)")
    if plan.q_target.shape != (env.num_frames, env.action_dim):
        expected = f"({env.num_frames}, {env.num_hands}, 19) for this clip"
        shape = (plan.q_target.shape[0], plan.hands, plan.q_target.shape[1] // max(plan.hands, 1))
        raise field_error(plan.path, "q_target", f"shape {shape}", expected)
    return PlanEnv(env, plan.q_target)


__all__ = ["Plan", "PlanEnv", "load_plan", "plan_env", "plan_states", "run_plan"]
