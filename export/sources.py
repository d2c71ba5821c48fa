"""Where joint targets for export come from: a clip (its reference), a trajectory file, or a run folder."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contrack.core.errors import field_error
from contrack.robot.spec import Side, side_of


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
    from contrack.datasets.trajectory import is_trajectory_file, read_trajectory

    path = Path(path)
    if path.is_dir():
        from contrack.train.rollout import run_trajectory  # policy rollout in simulation

        traj = run_trajectory(path, checkpoint, clip)
        return JointSource(traj.q_target, traj.rate_hz, [side_of(v) for v in traj.is_rhand],
                           {"source": "run (deterministic policy rollout in simulation, whole clip)", "run": str(path), "clip": traj.clip,
                            "method": traj.method, "rollout": traj.params})  # fmt: skip
    if clip is not None:
        raise field_error(clip, "--clip", "given for a source that is not a run folder", "--clip only with a run folder")
    if is_trajectory_file(path):
        traj = read_trajectory(path)
        return JointSource(traj.q_target, traj.rate_hz, [side_of(v) for v in traj.is_rhand],
                           {"source": "trajectory", "trajectory": str(path), "clip": traj.clip, "method": traj.method,
                            "trajectory_params": traj.params})  # fmt: skip
    if not path.exists():
        raise field_error(path, "<file>", "does not exist", "a run folder, a trajectory file or a clip file")
    from contrack.datasets.clip import read_clip

    clip = read_clip(path)
    return JointSource(clip.qpos, clip.frame_rate, clip.sides, {"source": "clip reference qpos", "clip": str(path), "method": "reference"})
