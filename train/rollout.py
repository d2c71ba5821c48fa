"""A trained policy, run deterministically from frame 0: its states, joint targets, and a trajectory file.

``contrack export-real RUN``, ``contrack stream RUN`` and ``contrack render RUN`` start here: one episode of
the policy mean ``tanh(mu)`` from the reference frame-0 state over the **whole clip** (on an env whose
termination is off, so the commands cover the clip's duration; where the simulated object first broke the
evaluation thresholds is recorded), with the episode runner :func:`contrack.evaluation.episodes.run_episodes`.
A run trained on a plan adds its residual to the plan's targets (:mod:`contrack.train.plan`), so the joint
targets recorded and exported are ``q_plan + residual``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from contrack.datasets.trajectory import Trajectory
from contrack.evaluation.episodes import Recording, run_episodes
from contrack.sim.env import TrackingEnv
from contrack.sim.factory import make_replay_env
from contrack.train.evaluate_run import check_fits, load_policy
from contrack.train.plan import plan_env
from contrack.train.variants import method_name


@dataclass
class PolicyRollout:
    env: TrackingEnv  # the single-env replay environment the policy ran in
    recording: Recording  # states, frames, joint targets, where the object broke the thresholds
    clip: str
    method: str
    update: int


def policy_rollout(run_dir: str | Path, checkpoint: str = "last", clip: str | Path | None = None) -> PolicyRollout:
    """Run the policy of ``run_dir`` (its ``last`` or ``best`` checkpoint) once from the reference frame-0 state over
    the whole clip (the run's, or ``clip`` when given: ``--clip``)."""
    policy, cfg, info = load_policy(run_dir, checkpoint, clip)
    env = make_replay_env(info["clip"])
    check_fits(run_dir, info, env)
    recording = run_episodes(plan_env(env, info["plan"]), policy.policy_fn(), trace=True).recording()
    return PolicyRollout(env, recording, str(info["clip"]), method_name(cfg), int(info["update"]))


def run_trajectory(run_dir: str | Path, checkpoint: str = "last", clip: str | Path | None = None) -> Trajectory:
    """The policy rollout of a run as a :class:`Trajectory` (joint targets at the 60 Hz action rate)."""
    r = policy_rollout(run_dir, checkpoint, clip)
    env, rec = r.env, r.recording
    qpos, _ = env.layout.joints(rec.states[1:])
    obj_pos, obj_quat = env.layout.object_poses(rec.states[1:])
    return Trajectory(
        q_target=rec.q_target[:-1],
        rate_hz=1.0 / env.config.sim.control_dt,
        clip=r.clip,
        method=r.method,
        is_rhand=env.clip.is_rhand,
        base_translation=env.clip.base_translation,
        qpos=qpos,
        object_pos=obj_pos,
        object_quat_xyzw=obj_quat,
        params={
            "run": str(run_dir),
            "checkpoint": checkpoint,
            "update": r.update,
            "num_frames": int(env.num_frames),
            "broke_at_frame": rec.broke_at,
        },
    )
