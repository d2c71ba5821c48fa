"""The one episode runner: a policy or open-loop joint targets, run from a start frame in a batched env.

:func:`run_episodes` drives any :class:`contrack.sim.api.TrackingEnvAPI` env from the reference state
at ``start_frame`` (or a given physics state) until every recorded env's episode has ended, with either

* a **policy** ``obs (N, obs_dim) -> residual actions (N, action_dim)``, clipped to [-1, 1] and applied
  through :meth:`~contrack.sim.env.TrackingEnv.step`, or
* **open-loop joint targets** ``q_target`` (one row of absolute targets per step, the same for every env)
  applied through :meth:`~contrack.sim.env.TrackingEnv.step_targets`.

Episodes run in evaluation mode (thresholds 0.10 m / 1.00 rad, no curriculum; the env's mode is restored
afterwards) and unguided (the virtual object gain is set to 0). Every step of every recorded env up to
its episode's end becomes a row of its :class:`~contrack.evaluation.metrics.EpisodeRecord` (what the
metrics read: :meth:`EpisodeRun.metrics`); with ``trace`` the first recorded env's physics states and the
joint targets it received are kept too (:meth:`EpisodeRun.recording`: rendering, the real-robot export,
trajectory files; :func:`contrack.evaluation.trajectory_eval.resimulate`).

Every episode in the toolkit goes through here: the evaluation of a policy (:func:`evaluate_policy`),
the reference replay (:func:`contrack.evaluation.replay.reference_replay`), the re-simulation of a
trajectory file and the recordings of ``contrack render`` / ``export-real`` / ``stream``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from contrack.evaluation.metrics import EpisodeRecord, aggregate, episode_metrics, first_break
from contrack.robot.spec import N_ARM_HAND
from contrack.sim.api import GuidedEnvAPI, TrackingEnvAPI

PolicyFn = Callable[[np.ndarray], np.ndarray]
"""obs (N, obs_dim) -> residual actions (N, action_dim)."""

_ROWS = ("frame", "pos", "rot", "arm", "fin", "cs", "cr", "ys", "yr", "alive")


@dataclass
class Trace:
    """The first recorded env's physics over its episode (S steps).

    Attributes:
        states: (S + 1, state_dim) the physics state before the first step and after every step.
        frames: (S + 1,) the reference frame each state is compared with (the start frame, then
            ``min(f + 1, T - 1)`` after the step scored at frame ``f``).
        q_target: (S, action_dim) the absolute joint targets of every step (a policy's residual added to
            the reference: ``q_ref[f] + clip(a, -1, 1) * scale``).
    """

    states: np.ndarray
    frames: np.ndarray
    q_target: np.ndarray


@dataclass
class Recording:
    """One traced episode, in the form rendering and the real-robot export read.

    Attributes:
        states: (K, nstate) the physics state before the first step and after every step.
        frames: (K,) the reference frame each state is compared with.
        q_target: (K, H, 19) the joint targets applied after each state (the last row repeated).
        broke_at: the first reference frame at which an object broke 0.10 m / 1.00 rad, or None.
    """

    states: np.ndarray
    frames: np.ndarray
    q_target: np.ndarray
    broke_at: int | None


@dataclass
class EpisodeRun:
    """What :func:`run_episodes` recorded.

    Attributes:
        records: one :class:`EpisodeRecord` per recorded env (``env_ids`` order); empty when no step ran.
        trace: the first recorded env's states and targets (``trace=True``), else None.
        unstable: physics instabilities during the run (the env's ``unstable_count`` difference).
    """

    records: list[EpisodeRecord]
    trace: Trace | None
    unstable: int

    def metrics(self, clip: str = "", method: str = "") -> dict:
        """The metrics JSON object over the recorded episodes (:func:`~contrack.evaluation.metrics.aggregate`)."""
        return aggregate([episode_metrics(r) for r in self.records], clip=clip, method=method)

    def broke_at(self) -> int | None:
        """The first reference frame at which the first recorded env's object broke 0.10 m / 1.00 rad, or None."""
        rec = self.records[0]
        row = first_break(rec.obj_pos_err, rec.obj_rot_err)
        return None if row is None else int(rec.frames[row])

    def recording(self) -> Recording:
        """The traced episode as a :class:`Recording` (needs ``trace=True``)."""
        if self.trace is None:
            raise ValueError("run_episodes(..., trace=True) records the states a Recording needs")
        tr = self.trace
        targets = tr.q_target.reshape(len(tr.q_target), -1, N_ARM_HAND)
        return Recording(tr.states, tr.frames, np.concatenate([targets, targets[-1:]]), self.broke_at())


def run_episodes(
    env: TrackingEnvAPI,
    policy_fn: PolicyFn | None = None,
    q_target: np.ndarray | None = None,
    *,
    env_ids: np.ndarray | None = None,
    start_frame: int = 0,
    start_state: np.ndarray | None = None,
    max_steps: int | None = None,
    trace: bool = False,
    action_delay: int = 0,
) -> EpisodeRun:
    """Run one episode in each env of ``env_ids`` (default all) with a policy or open-loop targets.

    Args:
        env: a :class:`~contrack.sim.api.TrackingEnvAPI` env (a :class:`~contrack.sim.api.GuidedEnvAPI` one
            runs with its virtual object gain set to 0).
        policy_fn: obs (N, obs_dim) -> residual actions (N, action_dim); give this or ``q_target``.
        q_target: (S, H, 19) or (S, 19 H) absolute joint targets, row k applied at step k to every env.
        env_ids: the envs reset (to ``start_frame``) and recorded; the others are stepped as they are.
        start_frame: the reference frame every recorded env starts at.
        start_state: one physics state (state_dim,) every recorded env starts from, or one per recorded env
            (len(env_ids), state_dim) (default: the reference state at ``start_frame``, finite-difference
            velocities).
        max_steps: at most this many steps (default ``T - start_frame``, and the rows of ``q_target``).
        trace: also keep the first recorded env's states and joint targets (:class:`Trace`).
        action_delay: each command reaches the robot this many steps late (the perturbed evaluation's action
            delay): step ``k`` applies the whole joint target of step ``k - d``, for a policy its base there
            plus its residual (``q_ref[f - d] + a[k - d] * scale``; ``q_ref`` is a plan's targets on a plan),
            for a trajectory its row ``k - d``; the first ``d`` steps, before any command arrives, apply
            their own feed-forward part (a policy's base with a zero residual, a trajectory's row ``k``).
            Policies and trajectories are thus delayed alike: a zero residual on a plan is the plan's
            trajectory, step for step. Every env is recorded then (no ``env_ids``).

    The rows come from each step's ``info`` (the keys :data:`contrack.sim.api.EPISODE_INFO`).
    """
    if (policy_fn is None) == (q_target is None):
        raise ValueError("run_episodes: give exactly one of policy_fn and q_target")
    n = env.num_envs
    ids = np.arange(n) if env_ids is None else np.asarray(env_ids, dtype=np.int64)
    limit = env.num_frames - start_frame if max_steps is None else int(max_steps)
    q = None
    if q_target is not None:
        q = np.asarray(q_target, dtype=np.float64).reshape(len(q_target), -1)
        if q.shape[1] != env.action_dim:
            raise ValueError(f"q_target has {q.shape[1]} joints per row, the env {env.action_dim}")
        limit = min(limit, len(q))
    had_eval = env.eval_mode
    env.set_eval_mode(True)
    if isinstance(env, GuidedEnvAPI):
        env.set_virtual_gain(0.0)
        env.set_contact_gain(0.0)
    unstable0 = env.unstable_count
    i0 = ids[:1]  # the traced env
    try:
        states = None if start_state is None else _start_states(start_state, len(ids))
        obs = np.zeros((n, env.obs_dim), dtype=np.float32)
        obs[ids] = env.reset_envs(ids, np.full(len(ids), start_frame, dtype=np.int64), states)
        alive = np.zeros(n, dtype=bool)
        alive[ids] = True
        rows: dict[str, list] = {k: [] for k in _ROWS}
        tr_states = [env.capture_states(i0)[0]] if trace else []
        tr_frames, tr_targets = [start_frame], []
        delay = int(action_delay)
        if delay < 0:
            raise ValueError(f"run_episodes: action_delay {action_delay} (expected >= 0)")
        if delay and len(ids) != n:
            raise ValueError("run_episodes: action_delay needs every env recorded (env_ids None)")
        pending: list[np.ndarray] = []  # whole joint targets on their way to the robot
        for k in range(max(limit, 0)):
            if not alive.any():
                break
            f_now = min(start_frame + k, env.num_frames - 1)
            if q is None:
                assert policy_fn is not None  # exactly one of the two, checked above
                actions = np.clip(np.asarray(policy_fn(obs), dtype=np.float32), -1.0, 1.0)
                if delay:
                    a = np.nan_to_num(actions.astype(np.float64), nan=0.0)
                    pending.append(env.q_ref[f_now] + a * env.action_scale)
                    held = pending.pop(0) if k >= delay else np.tile(env.q_ref[f_now], (n, 1))
                    res = env.step_targets(held)
                else:
                    res = env.step(actions)
            else:
                row = q[k - delay] if k >= delay else q[k]
                res = env.step_targets(np.tile(row, (n, 1)))
            info = res.info
            rows["frame"].append(res.frame.copy())
            rows["pos"].append(np.asarray(info["obj_pos_err_o"]).copy())
            rows["rot"].append(np.asarray(info["obj_rot_err_o"]).copy())
            rows["arm"].append(np.asarray(info["arm_err"]).copy())
            rows["fin"].append(np.asarray(info["finger_err"]).copy())
            rows["cs"].append(np.asarray(info["contact_sim"]).copy())
            rows["cr"].append(np.asarray(info["contact_ref"]).copy())
            rows["ys"].append(np.asarray(info["contact_points_sim"]).copy())
            rows["yr"].append(np.asarray(info["contact_points_ref"]).copy())
            rows["alive"].append(alive.copy())
            if trace and alive[i0[0]]:
                f = int(res.frame[i0[0]])
                if q is None and delay:  # the delayed target, as the env applied it
                    tr_targets.append(held[i0[0]].copy())
                elif q is None:  # the residual on top of the reference, as the env applied it
                    tr_targets.append(env.q_ref[f] + actions[i0[0]] * env.action_scale)
                else:
                    tr_targets.append(row)
                tr_states.append(env.capture_states(i0)[0])
                tr_frames.append(min(f + 1, env.num_frames - 1))
            alive &= ~(np.asarray(res.terminated) | np.asarray(res.truncated))
            obs = np.asarray(res.obs)
    finally:
        env.set_eval_mode(had_eval)
    records = _records(env.num_frames, rows, ids) if rows["frame"] else []
    run_trace = (
        Trace(np.stack(tr_states), np.asarray(tr_frames), np.stack(tr_targets)) if trace and tr_targets else None
    )
    return EpisodeRun(records, run_trace, int(env.unstable_count - unstable0))


def _start_states(start_state: np.ndarray, n: int) -> np.ndarray:
    """(n, state_dim) start states: one state tiled, or one per recorded env."""
    s = np.asarray(start_state, np.float64)
    if s.ndim == 1:
        return np.tile(s, (n, 1))
    if s.ndim != 2 or len(s) != n:
        raise ValueError(f"run_episodes: start_state has shape {s.shape}, expected (state_dim,) or ({n}, state_dim)")
    return s.copy()


def _records(num_frames: int, rows: dict[str, list], ids: np.ndarray) -> list[EpisodeRecord]:
    """Per recorded env, its rows while its episode ran."""
    arrays = {k: np.stack(v, axis=0) for k, v in rows.items()}  # (S, N, ...)
    records = []
    for i in ids:
        keep = arrays["alive"][:, i]
        records.append(
            EpisodeRecord(
                num_frames=num_frames,
                frames=arrays["frame"][keep, i],
                obj_pos_err=arrays["pos"][keep, i],
                obj_rot_err=arrays["rot"][keep, i],
                arm_err=arrays["arm"][keep, i],
                finger_err=arrays["fin"][keep, i],
                sim_contact=arrays["cs"][keep, i],
                ref_contact=arrays["cr"][keep, i],
                sim_points=arrays["ys"][keep, i],
                ref_points=arrays["yr"][keep, i],
            )
        )
    return records


def evaluate_policy(env: TrackingEnvAPI, policy_fn: PolicyFn, clip: str = "", method: str = "") -> dict:
    """One episode per env of ``env`` from frame 0 with ``policy_fn``: the metrics JSON object."""
    return run_episodes(env, policy_fn).metrics(clip=clip, method=method)
