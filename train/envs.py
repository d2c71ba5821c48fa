"""Building the environments the trainer drives (the only place that knows the concrete env classes).

* ``toy``: :class:`contrack.train.testing.ToyTrackingEnv` (tests, smoke runs); the clip is only a label. It
  takes the reward weights of its terms from the run's reward table (:func:`contrack.train.testing.toy_weights`)
  and refuses env settings it does not model.
* ``mujoco``: the batched MuJoCo env of :mod:`contrack.sim.env` built from the clip with the run's env
  settings, its threshold curriculum on for training only (evaluation envs keep the fixed 0.10 m / 1.00 rad).

Both satisfy :class:`contrack.sim.api.TrackingEnvAPI`; the trainer also uses, when present,
``update_curriculum(success)``, ``state_dict()`` / ``load_state_dict()`` (env-level state such as the
curriculum and RNGs) and ``thresholds`` (the current pose-break thresholds, for logging).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from contrack.core.errors import UserError
from contrack.sim.api import TrackingEnvAPI
from contrack.train.config import TrainEnvConfig


def check_clip(clip: str, cfg: TrainEnvConfig) -> None:
    """Raise :class:`UserError` when the clip file a MuJoCo run needs is missing."""
    if cfg.kind == "mujoco" and not Path(clip).is_file():
        raise UserError(f"{clip}: clip file not found (expected an .h5 clip)")


def make_env(clip: str, cfg: TrainEnvConfig, num_envs: int, seed: int, evaluation: bool = False) -> TrackingEnvAPI:
    """The environment of ``clip`` with ``num_envs`` copies, seeded; ``evaluation`` fixes the thresholds."""
    check_clip(clip, cfg)
    if cfg.kind == "toy":
        from contrack.train.testing import ToyTrackingEnv, toy_weights

        return ToyTrackingEnv(num_envs, cfg.toy_frames, seed=seed, reward_weights=toy_weights(cfg),
                              curriculum=cfg.termination.curriculum and not evaluation)  # fmt: skip
    return _make_mujoco_env(clip, cfg, num_envs, seed, evaluation)


def _make_mujoco_env(clip: str, cfg: TrainEnvConfig, num_envs: int, seed: int, evaluation: bool) -> Any:
    from contrack.sim import env as sim_env

    ecfg = cfg.env_config(num_envs, seed)
    termination = dataclasses.replace(ecfg.termination, curriculum=ecfg.termination.curriculum and not evaluation)
    env = sim_env.TrackingEnv(clip, dataclasses.replace(ecfg, termination=termination))
    if evaluation and hasattr(env, "set_eval_mode"):
        env.set_eval_mode(True)
    return env


def evaluate_clip(
    clip: str,
    cfg: TrainEnvConfig,
    policy_fn: Any,
    episodes: int,
    seed: int = 0,
    env: TrackingEnvAPI | None = None,
    method: str = "",
) -> tuple[dict, TrackingEnvAPI]:
    """SPEC-9 metrics of ``policy_fn`` on ``clip`` from frame 0 (fixed thresholds); returns ``(metrics, env)``.

    The evaluation env (``episodes`` copies, no curriculum, reward ablations as in training) is returned
    so a caller evaluating repeatedly can pass it back in.
    """
    from contrack.train.evaluate import evaluate_policy

    if env is None:
        env = make_env(clip, cfg, episodes, seed, evaluation=True)
    return evaluate_policy(env, policy_fn, clip=Path(clip).stem, method=method), env
