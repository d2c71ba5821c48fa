"""The trainer's environments: its env settings (:class:`contrack.train.config.TrainEnvConfig`) as the
simulator's :class:`contrack.sim.config.EnvConfig`, built by :func:`contrack.sim.factory.make_env`.

* ``toy``: :class:`contrack.sim.point_mass_env.PointMassTrackingEnv`; the clip is only a label. It takes
  the weights of its reward terms from the run's reward table and refuses env settings it does not model
  (:func:`contrack.sim.point_mass_env.point_mass_weights`).
* ``mujoco``: the batched MuJoCo env of :mod:`contrack.sim.env` built from the clip with the run's env settings.

The threshold curriculum (``termination.curriculum``) is on for training only (evaluation envs keep the
fixed 0.10 m / 1.00 rad). With a plan (``--plan``) the env is wrapped so that the residual is added to the
plan's joint targets (:class:`contrack.train.plan.PlanEnv`). Both kinds satisfy
:class:`contrack.sim.api.TrackingEnvAPI`, all the trainer uses.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from contrack.core.errors import UserError
from contrack.sim.api import TrackingEnvAPI
from contrack.sim.config import EnvConfig
from contrack.sim.factory import make_env as make_sim_env
from contrack.train.config import TrainEnvConfig
from contrack.train.plan import Plan, plan_env


def check_clip(clip: str, cfg: TrainEnvConfig) -> None:
    """Raise :class:`UserError` when the clip file a MuJoCo run needs is missing."""
    if cfg.kind == "mujoco" and not Path(clip).is_file():
        raise UserError(f"{clip}: clip file not found (expected an .h5 clip)")


def sim_env_config(cfg: TrainEnvConfig, num_envs: int, seed: int, evaluation: bool = False) -> EnvConfig:
    """The simulator's configuration of the trainer's env settings (``evaluation``: no curriculum)."""
    ecfg = cfg.env_config(num_envs, seed)
    termination = dataclasses.replace(ecfg.termination, curriculum=ecfg.termination.curriculum and not evaluation)
    return dataclasses.replace(ecfg, termination=termination)


def make_env(
    clip: str, cfg: TrainEnvConfig, num_envs: int, seed: int, evaluation: bool = False, plan: Plan | None = None
) -> TrackingEnvAPI:
    """The environment of ``clip`` with ``num_envs`` copies, seeded; ``evaluation`` fixes the thresholds;
    ``plan`` makes the plan's joint targets the base of the residual."""
    check_clip(clip, cfg)
    env = make_sim_env(
        clip,
        sim_env_config(cfg, num_envs, seed, evaluation),
        kind=cfg.kind,
        toy_frames=cfg.toy_frames,
        evaluation=evaluation,
    )
    return plan_env(env, plan)
