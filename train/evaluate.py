"""Episode evaluation from frame 0 with the deterministic policy (SPEC section 9).

A thin layer over the evaluation stage's own metric code (:mod:`contrack.evaluation.metrics`): every env
of the evaluation env runs one episode from frame 0 (reference state, evaluation thresholds 0.10 m /
1.00 rad) with ``policy_fn`` (tanh of the policy mean), and the SPEC-9 metrics are averaged over the
episodes (``<key>_std`` their standard deviations; ``None`` where undefined).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from contrack.evaluation.metrics import METRIC_KEYS, evaluate
from contrack.sim.api import TrackingEnvAPI

__all__ = ["METRIC_KEYS", "evaluate_policy"]


def evaluate_policy(
    env: TrackingEnvAPI, policy_fn: Callable[[np.ndarray], np.ndarray], clip: str = "", method: str = ""
) -> dict:
    """One episode per env of ``env`` from frame 0; the aggregated SPEC-9 metrics (JSON keys)."""
    return evaluate(env, lambda obs: np.clip(policy_fn(obs), -1.0, 1.0), clip=clip, method=method)
