"""Building tracking environments: the one place that knows the concrete env classes.

* :func:`make_env`: the batched env of a clip, of a kind: ``mujoco`` (:class:`contrack.sim.env.TrackingEnv`)
  or ``toy`` (:class:`contrack.sim.point_mass_env.PointMassTrackingEnv`, the analytic point-mass env of
  ``contrack train --env toy``; the clip is only a label there). The trainer, evaluation and the report
  build theirs here.
* :func:`make_replay_env`: one MuJoCo env for open-loop replays (trajectory files, the sampling baseline's
  committed steps, recordings for rendering and export): no termination, no curriculum.

Both kinds satisfy :class:`contrack.sim.api.TrackingEnvAPI`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from contrack.datasets.clip import Clip
from contrack.sim.api import TrackingEnvAPI
from contrack.sim.config import EnvConfig, TerminationConfig
from contrack.sim.env import TrackingEnv
from contrack.sim.point_mass_env import PointMassTrackingEnv, point_mass_weights
from contrack.sim.scene import TrackingScene

ENV_KINDS = ("mujoco", "toy")


def make_env(
    clip: Clip | str | Path,
    config: EnvConfig | None = None,
    kind: str = "mujoco",
    toy_frames: int = 90,
    evaluation: bool = False,
) -> TrackingEnvAPI:
    """``config.num_envs`` environments of ``clip`` (seeded with ``config.seed``).

    ``evaluation`` puts the env in evaluation mode (thresholds 0.10 m / 1.00 rad, the curriculum ignored).
    The toy env takes from ``config`` its size, seed, curriculum switch and the weights of its reward terms
    (:func:`~contrack.sim.point_mass_env.point_mass_weights`, which refuses settings the toy does not model);
    its ``toy_frames`` is the clip length T.
    """
    cfg = config or EnvConfig()
    if kind == "toy":
        env: TrackingEnvAPI = PointMassTrackingEnv(
            cfg.num_envs,
            toy_frames,
            seed=cfg.seed,
            reward_weights=point_mass_weights(cfg),
            curriculum=cfg.termination.curriculum,
        )
    elif kind == "mujoco":
        env = TrackingEnv(clip, cfg)
    else:
        raise ValueError(f"unknown env kind {kind!r} (expected one of {', '.join(ENV_KINDS)})")
    if evaluation:
        env.set_eval_mode(True)
    return env


def make_replay_env(
    clip: Clip | str | Path, nthread: int = 1, scene: TrackingScene | None = None, config: EnvConfig | None = None
) -> TrackingEnv:
    """One-env :class:`~contrack.sim.env.TrackingEnv` for open-loop replays: no termination, no curriculum.

    ``scene`` reuses a compiled scene of the clip. ``config`` supplies scene / physics settings; its
    ``num_envs``, threads and termination are replaced.
    """
    base = config or EnvConfig()
    cfg = dataclasses.replace(
        base,
        num_envs=1,
        sim=dataclasses.replace(base.sim, nthread=max(1, int(nthread))),
        termination=TerminationConfig(pos_threshold=np.inf, rot_threshold=np.inf, curriculum=False),
    )
    return TrackingEnv(clip, cfg, scene=scene)
