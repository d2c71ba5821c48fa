"""Recording one deterministic episode: the physics states, reference frames and joint targets.

What rendering, trajectory files and the real-robot export need from a rollout (the metrics have their
own recorder, :func:`contrack.evaluation.metrics.rollout_episode`).
"""

from __future__ import annotations

import numpy as np

from contrack.robot.spec import N_JOINTS


def record_rollout(env, policy_fn, max_steps: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run env 0 from the reference frame-0 state with ``policy_fn`` (obs -> actions) until its episode ends.

    Returns ``(states (K, nstate), frames (K,), q_target (K, H, 19))``: the physics state before the first
    step and after every step, the reference frame each state is compared with, and the joint targets
    applied at each step (the last row repeated so every state has one).
    """
    if hasattr(env, "set_eval_mode"):
        env.set_eval_mode(True)
    ids = np.arange(env.num_envs)
    obs = env.reset_envs(ids, np.zeros(len(ids), dtype=np.int64))
    states, frames, targets = [env.capture_states(np.array([0]))[0]], [0], []
    scale = env.action_scale
    limit = env.num_frames if max_steps is None else int(max_steps)
    for _ in range(limit):
        actions = np.clip(np.asarray(policy_fn(obs), dtype=np.float32), -1.0, 1.0)
        res = env.step(actions)
        f = int(res.frame[0])
        targets.append((env.reference.qpos[f].reshape(-1) + actions[0] * scale).reshape(-1, N_JOINTS))
        states.append(env.capture_states(np.array([0]))[0])
        frames.append(min(f + 1, env.num_frames - 1))
        if res.terminated[0] or res.truncated[0]:
            break
        obs = res.obs
    targets.append(targets[-1])
    return np.stack(states), np.asarray(frames), np.stack(targets)
