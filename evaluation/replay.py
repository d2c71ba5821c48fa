"""The reference replay: the clip's reference (zero residual) simulated from frame 0, the baseline row of
every results table.

:func:`reference_replay` is the one computation of it, on whatever env the caller evaluates in (the
``contrack replay`` command and the benchmark report through :func:`replay_clip`, the trainer's periodic
evaluation, ``contrack demo``'s closing table, the sampling baseline). On an env whose termination is off
(:func:`contrack.sim.factory.make_replay_env`) it gives the same metrics, since they stop at the first
frame breaking 0.10 m / 1.00 rad either way.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from contrack.evaluation.episodes import EpisodeRun, run_episodes
from contrack.sim.api import TrackingEnvAPI
from contrack.sim.config import EnvSettings
from contrack.sim.factory import make_env

METHOD = "replay"


def reference_replay(env: TrackingEnvAPI, trace: bool = False) -> EpisodeRun:
    """Every env of ``env`` from the reference frame-0 state with zero residual actions, to the end of its
    episode (``trace``: keep env 0's states for a recording, :meth:`EpisodeRun.recording`)."""
    zero = np.zeros((env.num_envs, env.action_dim), dtype=np.float32)
    return run_episodes(env, lambda obs: zero, trace=trace)


def replay_clip(clip_path: str | Path, nthread: int = 1, settings: EnvSettings | None = None) -> dict:
    """The reference replay of one clip in a one-env MuJoCo env with the env ``settings`` (default: the
    defaults): its metrics JSON object (``method`` ``replay``) and ``unstable``, the physics instabilities it met."""
    base = settings or EnvSettings()
    env = make_env(
        clip_path,
        dataclasses.replace(base.env_config(1, 0), sim=dataclasses.replace(base.sim, nthread=max(1, nthread))),
    )
    try:
        run = reference_replay(env)
    finally:
        env.close()
    return {**run.metrics(clip=Path(clip_path).stem, method=METHOD), "unstable": run.unstable}
