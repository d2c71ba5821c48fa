"""Evaluate a trajectory file (open-loop joint targets, e.g. the SPIDER-like baseline's) with the evaluation metrics.

``contrack eval TRAJ`` dispatches here when its argument is a trajectory file
(:func:`contrack.datasets.trajectory.is_trajectory_file`); the result has the keys of
:func:`contrack.evaluation.metrics.aggregate` (``method`` from the file, ``clip`` = the clip's stem, one
episode), so spider trajectories, trainer presets and ConTrack runs print in one table format.

Protocol (deterministic, no learning, no guidance):

1. one environment of the clip the trajectory names (:func:`contrack.sim.factory.make_replay_env`),
   virtual object gain 0,
   started from the reference frame-0 state (finite-difference velocities);
2. step ``f = 0 .. T-1`` with the **absolute** joint targets ``q_target[f]``
   (:meth:`contrack.sim.env.TrackingEnv.step_targets`; float32 as stored, widened to float64), so a
   trajectory replays exactly whatever its distance from the reference (no residual-range clipping);
3. termination is switched off for the replay so the whole clip is simulated (the stored poses cover every
   frame); the metrics then take ``tau`` = the first frame breaking 0.10 m / 1.00 rad, exactly as an
   evaluation episode that stops there (the physics before ``tau`` is the same). A physics instability
   ends the record at its frame.

The reference replay (:func:`contrack.evaluation.replay.reference_replay`, ``contrack replay``) is the
special case ``q_target = q_ref`` (float64): ``resimulate(env, env.reference.qpos)`` reproduces its
metrics exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from contrack.core.errors import field_error
from contrack.datasets.clip import Clip
from contrack.datasets.trajectory import Trajectory, read_trajectory, resolve_clip_path
from contrack.evaluation.episodes import run_episodes
from contrack.evaluation.metrics import METRIC_KEYS, EpisodeRecord, aggregate, episode_metrics, format_metric
from contrack.sim.config import EnvConfig
from contrack.sim.env import TrackingEnv
from contrack.sim.factory import make_replay_env

RATE_HZ = 60.0


@dataclass
class Resimulation:
    """One open-loop replay of joint targets (``S <= T`` recorded steps, S < T only after an instability).

    Attributes:
        record: what the metrics need (:class:`~contrack.evaluation.metrics.EpisodeRecord`).
        qpos: (T, H, 19) joint positions after each step (NaN after an instability).
        object_pos: (T, O, 3) object positions after each step.
        object_quat_xyzw: (T, O, 4) object orientations after each step.
        final_state: (state_dim,) the physics state after the last recorded step.
        unstable: physics instabilities (0 or 1).
    """

    record: EpisodeRecord
    qpos: np.ndarray
    object_pos: np.ndarray
    object_quat_xyzw: np.ndarray
    final_state: np.ndarray
    unstable: int


def resimulate(env: TrackingEnv, q_target: np.ndarray, start_state: np.ndarray | None = None) -> Resimulation:
    """Replay ``q_target`` ((T, H, 19) or (T, 19 H)) open loop in env row 0 from frame 0 (see the module docstring).

    ``env`` must have termination off (:func:`contrack.sim.factory.make_replay_env`); its virtual object
    gain is set to 0. ``start_state`` defaults to the reference frame-0 state. The episode runs through
    :func:`contrack.evaluation.episodes.run_episodes`.
    """
    t_len = env.num_frames
    q = np.asarray(q_target, dtype=np.float64).reshape(len(q_target), -1)
    if q.shape != (t_len, env.action_dim):
        raise ValueError(f"q_target has shape {q.shape}, expected ({t_len}, {env.action_dim})")
    run = run_episodes(env, q_target=q, start_state=start_state, trace=True)
    trace = run.trace
    assert trace is not None  # trace=True records one
    after = trace.states[1:]  # the state after each recorded step
    h, o = env.num_hands, env.num_objects
    qpos = np.full((t_len, h, q.shape[1] // h), np.nan)
    obj_pos = np.full((t_len, o, 3), np.nan)
    obj_quat = np.full((t_len, o, 4), np.nan)
    steps = len(after)
    qpos[:steps], _ = env.layout.joints(after)
    obj_pos[:steps], obj_quat[:steps] = env.layout.object_poses(after)
    return Resimulation(
        record=run.records[0],
        qpos=qpos,
        object_pos=obj_pos,
        object_quat_xyzw=obj_quat,
        final_state=trace.states[-1],
        unstable=run.unstable,
    )


def resimulation_metrics(resim: Resimulation, clip: str, method: str) -> dict:
    """The metrics JSON object of one replay (keys of :func:`~contrack.evaluation.metrics.aggregate`)."""
    return aggregate([episode_metrics(resim.record)], clip=clip, method=method)


def load_trajectory(
    path_or_traj: str | Path | Trajectory, clip: Clip | str | Path | None = None
) -> tuple[Trajectory, Clip | str | Path]:
    """``(trajectory, clip)``: the clip argument, else the clip the trajectory names (resolved next to the file)."""
    if isinstance(path_or_traj, Trajectory):
        traj = path_or_traj
        if clip is None:
            clip = Path(traj.clip)
            if not clip.is_file():
                raise field_error(traj.clip, "clip", "does not exist", "the clip file the trajectory was made for")
        return traj, clip
    traj = read_trajectory(path_or_traj)
    return traj, (clip if clip is not None else resolve_clip_path(traj, path_or_traj))


def check_trajectory(traj: Trajectory, env: TrackingEnv, where: str = "<trajectory>") -> None:
    """Refuse a trajectory whose rate, hands or length do not fit ``env`` (the clip it names)."""
    if abs(float(traj.rate_hz) - RATE_HZ) > 1e-6:
        raise field_error(where, "rate_hz", f"{traj.rate_hz}", f"{RATE_HZ:g} (the action rate)")
    want = (env.num_frames, env.num_hands)
    if tuple(traj.q_target.shape[:2]) != want:
        expected = f"({want[0]}, {want[1]}, 19) for this clip"
        raise field_error(where, "q_target", f"shape {traj.q_target.shape}", expected)


def evaluate_trajectory(
    path_or_traj: str | Path | Trajectory,
    clip=None,
    nthread: int = 1,
    env: TrackingEnv | None = None,
    method: str | None = None,
    env_config: EnvConfig | None = None,
) -> dict:
    """Evaluation metrics of a trajectory replayed open loop (see the module docstring).

    Args:
        path_or_traj: a trajectory file or a :class:`~contrack.datasets.trajectory.Trajectory`.
        clip: the clip (path or Clip); default the one the trajectory names.
        nthread: rollout threads (one env: 1 is enough).
        env: a replay env of that clip (:func:`contrack.sim.factory.make_replay_env`) to reuse.
        method: overrides the file's method name.
        env_config: scene / physics settings of the replay env (e.g. ``sim.physics``); default
            :class:`~contrack.sim.config.EnvConfig`.

    Returns:
        The JSON object of :func:`contrack.evaluation.metrics.aggregate` (``clip`` = the clip's stem).
    """
    traj, clip_src = load_trajectory(path_or_traj, clip)
    own = env is None
    if env is None:
        env = make_replay_env(clip_src, nthread=nthread, config=env_config)
    try:
        check_trajectory(traj, env, str(path_or_traj) if not isinstance(path_or_traj, Trajectory) else "<trajectory>")
        resim = resimulate(env, traj.q_target)
    finally:
        if own:
            env.close()
    return resimulation_metrics(resim, clip=traj.clip_name, method=method or traj.method)


def format_trajectory_metrics(m: dict) -> str:
    """A short aligned text table of one trajectory evaluation (the ``contrack eval`` text form); several
    (perturbed) episodes show mean ± std."""
    perturbed = " perturbed" if "perturbation" in m else ""
    lines = [
        f"clip      {m['clip']}",
        f"method    {m['method']}  (open-loop trajectory)",
        f"episodes  {m['episodes']}{perturbed}",
    ]
    for key in METRIC_KEYS:
        many = m["episodes"] > 1
        text = format_metric(m.get(key), m.get(f"{key}_std") if many else None, m.get(f"{key}_n"), m["episodes"])
        lines.append(f"{key:<18}{text}")
    return "\n".join(lines)


def stored_pose_mismatch(traj: Trajectory, resim: Resimulation) -> float:
    """Max abs difference between the stored simulated poses (float32) and a replay's (cast to float32).

    0.0 when the file's ``qpos`` / object poses are exactly what the replay produced; inf when it stores none.
    """
    pairs = [
        (traj.qpos, resim.qpos),
        (traj.object_pos, resim.object_pos),
        (traj.object_quat_xyzw, resim.object_quat_xyzw),
    ]
    if any(stored is None for stored, _ in pairs):
        return float("inf")
    worst = 0.0
    for stored, sim in pairs:
        a = np.asarray(stored, dtype=np.float32)
        b = np.asarray(sim, dtype=np.float32)
        if a.shape != b.shape:
            return float("inf")
        both_nan = np.isnan(a) & np.isnan(b)
        d = np.where(both_nan, 0.0, np.abs(a.astype(np.float64) - b.astype(np.float64)))
        worst = max(worst, float(np.nanmax(d)) if d.size else 0.0)
        if np.isnan(d).any():
            return float("inf")
    return worst


__all__ = [
    "Resimulation",
    "check_trajectory",
    "evaluate_trajectory",
    "format_trajectory_metrics",
    "load_trajectory",
    "resimulate",
    "resimulation_metrics",
    "stored_pose_mismatch",
]
