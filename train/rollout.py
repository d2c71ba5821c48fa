"""A trained policy, run deterministically from frame 0: its states, joint targets, and a trajectory file.

``contrack export-real RUN``, ``contrack stream RUN`` and ``contrack render RUN`` start here: one episode of
the policy mean ``tanh(mu)`` on a single evaluation env (thresholds 0.10 m / 1.00 rad), recorded with
:func:`contrack.evaluation.recording.record_rollout`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contrack.datasets.trajectory import Trajectory
from contrack.evaluation.recording import record_rollout


@dataclass
class PolicyRollout:
    env: Any  # the single-env evaluation environment the policy ran in
    states: np.ndarray  # (K, nstate): before the first step, then after every step
    frames: np.ndarray  # (K,) reference frame of each state
    q_target: np.ndarray  # (K, H, 19) joint targets applied after each state (last row repeated)
    clip: str
    method: str
    update: int


def policy_rollout(run_dir: str | Path) -> PolicyRollout:
    """Run the policy of ``run_dir`` once from the reference frame-0 state until its episode ends."""
    from contrack.train.ablate import method_name
    from contrack.train.envs import make_env
    from contrack.train.evaluate_run import load_policy

    policy, cfg, info = load_policy(run_dir)
    env = make_env(info["clip"], cfg.env, num_envs=1, seed=cfg.run.seed, evaluation=True)
    states, frames, q_target = record_rollout(env, policy.policy_fn())
    return PolicyRollout(env, states, frames, q_target, str(info["clip"]), method_name(cfg), int(info["update"]))


def run_trajectory(run_dir: str | Path) -> Trajectory:
    """The policy rollout of a run as a :class:`Trajectory` (joint targets at the 60 Hz action rate)."""
    r = policy_rollout(run_dir)
    env = r.env
    qpos, _ = env.layout.joints(r.states[1:])
    obj_pos, obj_quat = env.layout.object_poses(r.states[1:])
    return Trajectory(
        q_target=r.q_target[:-1],
        rate_hz=1.0 / env.config.sim.control_dt,
        clip=r.clip,
        method=r.method,
        is_rhand=env.clip.is_rhand,
        base_translation=env.clip.base_translation,
        qpos=qpos,
        object_pos=obj_pos,
        object_quat_xyzw=obj_quat,
        params={"run": str(run_dir), "update": r.update, "frames": int(r.frames[-1]), "num_frames": int(env.num_frames)},
    )
