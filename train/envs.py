"""The trainer's environments: its env settings (:class:`contrack.train.config.TrainEnvConfig`) as the
simulator's :class:`contrack.sim.config.EnvConfig`, built by :func:`contrack.sim.factory.make_env`.

* ``toy``: :class:`contrack.sim.point_mass_env.PointMassTrackingEnv`; the clip is only a label.
* ``mujoco``: the batched MuJoCo env of :mod:`contrack.sim.env` built from the clip.

The trainer's ablations become reward weights of 0 (contact terms), and the threshold curriculum is
switched on for training only (evaluation envs keep the fixed 0.10 m / 1.00 rad). The trainer also uses,
when present, ``update_curriculum(success)``, ``state_dict()`` / ``load_state_dict()`` (env-level state
such as the curriculum and RNGs) and ``thresholds`` (the current pose-break thresholds, for logging).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from contrack.core.errors import UserError
from contrack.sim.api import TrackingEnvAPI
from contrack.sim.config import EnvConfig
from contrack.sim.factory import make_env as make_sim_env
from contrack.train.config import TrainEnvConfig


def check_clip(clip: str, cfg: TrainEnvConfig) -> None:
    """Raise :class:`UserError` when the clip file a MuJoCo run needs is missing."""
    if cfg.kind == "mujoco" and not Path(clip).is_file():
        raise UserError(f"{clip}: clip file not found (expected an .h5 clip)")


def sim_env_config(cfg: TrainEnvConfig, num_envs: int, seed: int, evaluation: bool = False) -> EnvConfig:
    """The simulator's configuration of the trainer's env settings (``evaluation``: no curriculum)."""
    ecfg = EnvConfig()
    reward = ecfg.reward
    if not cfg.contact_reward:
        reward = dataclasses.replace(reward, w_contact=0.0)
    if not cfg.contact_distance_reward:
        reward = dataclasses.replace(reward, w_contact_distance=0.0)
    termination = dataclasses.replace(ecfg.termination, curriculum=cfg.curriculum and not evaluation)
    sim = ecfg.sim if cfg.env_threads <= 0 else dataclasses.replace(ecfg.sim, nthread=cfg.env_threads)
    return dataclasses.replace(ecfg, num_envs=num_envs, seed=seed, reward=reward, termination=termination, sim=sim)


def make_env(clip: str, cfg: TrainEnvConfig, num_envs: int, seed: int, evaluation: bool = False) -> TrackingEnvAPI:
    """The environment of ``clip`` with ``num_envs`` copies, seeded; ``evaluation`` fixes the thresholds."""
    check_clip(clip, cfg)
    return make_sim_env(clip, sim_env_config(cfg, num_envs, seed, evaluation), kind=cfg.kind,
                        toy_frames=cfg.toy_frames, evaluation=evaluation)  # fmt: skip
