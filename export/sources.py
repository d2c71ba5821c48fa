"""Where exported and rendered motion comes from: a run folder (its policy), a trajectory file, or a clip.

* :func:`load_joint_source`: the joint targets ``contrack export-real`` / ``stream`` send;
* :func:`recorded_rollout`: the simulated episode ``contrack render`` draws.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contrack.core.errors import field_error
from contrack.datasets.clip import read_clip
from contrack.datasets.trajectory import is_trajectory_file, read_trajectory
from contrack.evaluation.episodes import Recording, run_episodes
from contrack.evaluation.replay import reference_replay
from contrack.evaluation.trajectory_eval import load_trajectory
from contrack.robot.spec import Side, side_of
from contrack.sim.env import TrackingEnv
from contrack.sim.factory import make_replay_env
from contrack.train.rollout import policy_rollout, run_trajectory


@dataclass
class JointSource:
    q: np.ndarray  # (T, H, 19) joint targets, clip order
    rate_hz: float
    sides: list[Side]
    provenance: dict[str, Any]


def load_joint_source(path: str | Path, checkpoint: str = "last", clip: str | Path | None = None) -> JointSource:
    """Joint targets from ``path``: a run folder (deterministic policy rollout), a trajectory, or a clip.

    ``clip`` (``--clip``) runs a run folder's policy on another clip than its own (only for run folders).
    """
    path = Path(path)
    if path.is_dir():
        traj = run_trajectory(path, checkpoint, clip)
        return JointSource(
            traj.q_target,
            traj.rate_hz,
            [side_of(v) for v in traj.is_rhand],
            {
                "source": "run (deterministic policy rollout in simulation, whole clip)",
                "run": str(path),
                "clip": traj.clip,
                "method": traj.method,
                "rollout": traj.params,
            },
        )
    if clip is not None:
        raise field_error(
            clip, "--clip", "given for a source that is not a run folder", "--clip only with a run folder"
        )
    if is_trajectory_file(path):
        traj = read_trajectory(path)
        return JointSource(
            traj.q_target,
            traj.rate_hz,
            [side_of(v) for v in traj.is_rhand],
            {
                "source": "trajectory",
                "trajectory": str(path),
                "clip": traj.clip,
                "method": traj.method,
                "trajectory_params": traj.params,
            },
        )
    if not path.exists():
        raise field_error(path, "<file>", "does not exist", "a run folder, a trajectory file or a clip file")
    reference = read_clip(path)
    return JointSource(
        reference.qpos,
        reference.frame_rate,
        reference.sides,
        {"source": "clip reference qpos", "clip": str(path), "method": "reference"},
    )


@dataclass
class RecordedRollout:
    env: TrackingEnv  # the single-env replay environment it ran in (model, reference, scene)
    recording: Recording  # states, frames, joint targets, where the object broke the thresholds
    label: str  # what it is, for messages


def recorded_rollout(source: str | Path, checkpoint: str = "last", clip: str | Path | None = None) -> RecordedRollout:
    """The episode over the whole clip of ``source``: a run's policy (on ``clip`` when given), a trajectory
    replayed open loop, or a clip's reference replay (zero residual), all on a replay env (no termination)."""
    source = Path(source)
    if source.is_dir():
        r = policy_rollout(source, checkpoint, clip)
        return RecordedRollout(
            r.env, r.recording, f"policy of {source} ({r.method}, {checkpoint} checkpoint, update {r.update})"
        )
    if clip is not None:
        raise field_error(
            clip, "--clip", "given for a source that is not a run folder", "--clip only with a run folder"
        )
    if is_trajectory_file(source):
        traj, traj_clip = load_trajectory(source)
        env = make_replay_env(traj_clip)
        recording = run_episodes(env, q_target=traj.q_target, trace=True).recording()
        return RecordedRollout(env, recording, f"trajectory {source.name} ({traj.method})")
    if not source.is_file():
        raise field_error(source, "<file>", "does not exist", "a run folder, a trajectory file or a clip file (.h5)")
    env = make_replay_env(source)
    return RecordedRollout(env, reference_replay(env, trace=True).recording(), "reference replay")
