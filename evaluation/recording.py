"""Recording one deterministic episode: the physics states, reference frames and joint targets.

What rendering, trajectory files and the real-robot export need from a rollout (the metrics have their
own recorder, :func:`contrack.evaluation.metrics.rollout_episode`). With an environment whose termination
is off (:func:`contrack.evaluation.trajectory_eval.make_replay_env`) the recording covers the whole clip,
and :attr:`Recording.broke_at` says where the evaluation thresholds (0.10 m / 1.00 rad) were first broken.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from contrack.evaluation.metrics import POS_THRESHOLD, ROT_THRESHOLD
from contrack.robot.spec import N_JOINTS


@dataclass
class Recording:
    """One episode of env 0, from the reference frame-0 state.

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


def record_rollout(
    env,
    policy_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    q_target: np.ndarray | None = None,
    max_steps: int | None = None,
) -> Recording:
    """Run env 0 from the reference frame-0 state until its episode ends (or ``max_steps``).

    Either ``policy_fn`` (obs -> residual actions, :meth:`TrackingEnv.step`) or ``q_target`` ((T, H, 19)
    absolute joint targets, :meth:`TrackingEnv.step_targets`, replayed open loop) drives it.
    """
    if (policy_fn is None) == (q_target is None):
        raise ValueError("record_rollout: give exactly one of policy_fn and q_target")
    if hasattr(env, "set_eval_mode"):
        env.set_eval_mode(True)
    ids = np.arange(env.num_envs)
    obs = env.reset_envs(ids, np.zeros(len(ids), dtype=np.int64))
    states, frames, targets = [env.capture_states(np.array([0]))[0]], [0], []
    broke_at = None
    limit = env.num_frames if max_steps is None else int(max_steps)
    if q_target is not None:
        limit = min(limit, len(q_target))
    for k in range(limit):
        if policy_fn is not None:
            actions = np.clip(np.asarray(policy_fn(obs), dtype=np.float32), -1.0, 1.0)
            res = env.step(actions)
            f = int(res.frame[0])
            row = env.reference.qpos[f].reshape(-1) + actions[0] * env.action_scale
        else:
            row = np.asarray(q_target[k], dtype=np.float64).reshape(-1)
            res = env.step_targets(np.tile(row, (env.num_envs, 1)))
            f = int(res.frame[0])
        targets.append(row.reshape(-1, N_JOINTS))
        states.append(env.capture_states(np.array([0]))[0])
        frames.append(min(f + 1, env.num_frames - 1))
        info = res.info
        if broke_at is None and (np.max(info["obj_pos_err_o"][0]) > POS_THRESHOLD or np.max(info["obj_rot_err_o"][0]) > ROT_THRESHOLD):
            broke_at = f
        if res.terminated[0] or res.truncated[0]:
            break
        obs = res.obs
    targets.append(targets[-1])
    return Recording(np.stack(states), np.asarray(frames), np.stack(targets), broke_at)
