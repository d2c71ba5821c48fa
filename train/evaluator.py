"""Periodic evaluation during training: the deterministic policy from frame 0, the evaluation curve and the
best evaluation so far (docs/evaluation.md#periodic-evaluation).

Evaluation runs on its own env of the training clip (``eval_episodes`` copies, built once, seeded apart
from training with :data:`EVAL_SEED_OFFSET`, evaluation thresholds, never guided), put back in the state
it had when built before every evaluation so that every point sees the same env randomness. The first
point also simulates the reference replay (zero residual) on that env: the curve's baseline. A point
beats the best so far on (progress, then contact F1).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from contrack.evaluation.episodes import PolicyFn, evaluate_policy
from contrack.evaluation.metrics import METRIC_KEYS
from contrack.evaluation.replay import METHOD as REPLAY_METHOD
from contrack.evaluation.replay import reference_replay
from contrack.sim.api import TrackingEnvAPI
from contrack.train.config import TrainConfig
from contrack.train.envs import make_env
from contrack.train.plan import Plan
from contrack.train.variants import method_name

EVAL_SEED_OFFSET = 7919
"""Evaluation envs are seeded with the run's seed plus this (their own randomness, apart from training's)."""

EvalFn = Callable[[PolicyFn], dict[str, Any]]
"""``policy_fn -> metrics dict``: an evaluation other than the default (tests)."""


class PeriodicEvaluator:
    """Evaluations of one run: :attr:`curve` (one row per point), :attr:`replay` (the reference replay's
    metrics), :attr:`best` (update, progress, contact F1 of the best point).

    Args:
        clip: the run's clip.
        cfg: the run's configuration (env settings, seed, ``eval_episodes``, method name).
        eval_fn: replaces the default evaluation (and skips the reference replay).
        plan: the run's plan (:mod:`contrack.train.plan`): the residual's base; the "reference replay" is
            then the plan's zero-residual replay.
    """

    def __init__(self, clip: str, cfg: TrainConfig, eval_fn: EvalFn | None = None, plan: Plan | None = None):
        self.clip, self.cfg, self.eval_fn, self.plan = clip, cfg, eval_fn, plan
        self.env: TrackingEnvAPI | None = None  # built at the first evaluation
        self._env_state: dict[str, Any] | None = None
        self.curve: list[dict[str, float]] = []
        self.replay: dict[str, Any] | None = None
        self.best: dict[str, float] | None = None

    def evaluate(self, policy_fn: PolicyFn, episodes: int | None = None) -> dict[str, Any]:
        """The evaluation metrics (docs/evaluation.md#metrics) of ``policy_fn`` from frame 0 on ``episodes``
        envs (default: the config's ``eval_episodes``)."""
        if self.eval_fn is not None:
            return self.eval_fn(policy_fn)
        env = self._evaluation_env(episodes or self.cfg.run.eval_episodes)
        return evaluate_policy(env, policy_fn, clip=Path(self.clip).stem, method=method_name(self.cfg))

    def point(self, update: int, policy_fn: PolicyFn) -> tuple[dict[str, Any], bool]:
        """One point of the curve at ``update``: ``(metrics, whether it is the best so far)``."""
        if self.replay is None and self.eval_fn is None:
            run = reference_replay(self._evaluation_env(self.cfg.run.eval_episodes))
            self.replay = run.metrics(clip=Path(self.clip).stem, method=REPLAY_METHOD)
        ev = self.evaluate(policy_fn)
        self.curve.append(
            {
                "update": update,
                **{
                    k: (float("nan") if v is None else v)
                    for k, v in ev.items()
                    if k in METRIC_KEYS or k.endswith("_std")
                },
            }
        )
        score = (float(ev.get("progress") or 0.0), float(ev.get("contact_f1") or 0.0))
        improved = self.best is None or score > (self.best["progress"], self.best["contact_f1"])
        if improved:
            self.best = {"update": update, "progress": score[0], "contact_f1": score[1]}
        return ev, improved

    def _evaluation_env(self, episodes: int) -> TrackingEnvAPI:
        """The evaluation env (``episodes`` copies, built once), in the state it had when built."""
        if self.env is None:
            self.env = make_env(
                self.clip,
                self.cfg.env,
                episodes,
                self.cfg.run.seed + EVAL_SEED_OFFSET,
                evaluation=True,
                plan=self.plan,
            )
            self._env_state = self.env.state_dict()
        assert self._env_state is not None
        self.env.load_state_dict(self._env_state)  # every evaluation sees the same env randomness
        return self.env

    def state_dict(self) -> dict[str, Any]:
        """The checkpoint's ``eval_curve``, ``replay`` and ``best``."""
        return {"eval_curve": list(self.curve), "replay": self.replay, "best": self.best}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.curve = list(state["eval_curve"])
        self.replay = state.get("replay")
        self.best = state.get("best")
