"""Annealed sampling optimiser over knot parameters (the update rule of the SPIDER-like baseline).

Problem-agnostic: it sees a mean ``(K, D)`` (K knots of D control dimensions), per-dimension noise
scales ``(D,)`` and a batched cost function ``samples (N, K, D) -> costs (N,)``. Defaults follow SPIDER's
released optimiser and its default config (docs/baselines.md#sampling-update).

One iteration ``i`` of :func:`optimize` (0-based, at most ``max_iterations``):

1. **Sample** (:func:`sample_knots`): ``x_n = clip(mean + eps_n, bounds)`` with
   ``eps_n[k, d] ~ N(0, (sigma_d * profile_k * beta_i)^2)``:

   * ``profile_k = logspace(first_knot_noise -> last_knot_noise)`` over the K knots (noise grows along the
     horizon; 0.5 -> 1.0 as SPIDER: 0.5, 0.63, 0.79, 1.0 for 4 knots);
   * ``beta_i = final_noise_scale ** (i / max_iterations)`` (noise shrinks over iterations; SPIDER's
     ``beta_traj ** i`` with ``beta_traj = 0.1 ** (1 / iters)``);
   * sample 0 is the un-noised mean; the last ``int(N * exploit_fraction)`` samples use
     ``exploit_noise_scale`` (0.01) times the noise.
2. **Evaluate** ``c = cost_fn(x, i)`` (non-finite costs count as the worst finite cost).
3. **Update** (:func:`softmax_topk_weights`): keep the ``top_k = max(1, int(top_fraction N))`` lowest costs,
   z-score their rewards ``r = -c`` as ``(r - mean) / (std + z_eps)``, weights ``softmax(z / temperature)``
   (others 0); the new mean is ``sum_n w_n x_n``.
4. **Early stop**: ``improvement = c_0 - min(c)`` (how much the best sample beat the current mean). When
   ``can_stop(i)`` and ``improvement <= improvement_threshold * |c_0|`` for ``improvement_check_steps``
   iterations in a row, stop. (SPIDER's threshold, 0.01, is absolute in its reward units; ours is relative
   to the nominal cost because cost scales differ between clips.)

Besides the final mean the optimiser keeps the **best evaluated sample** of the iterations where
``track_best(i)`` holds (all by default): costs are deterministic simulations, so the best evaluated plan is
a certified result, which the mean of the last update is not.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class SamplingConfig:
    """Optimiser settings (SPIDER defaults where it has them; sample and iteration counts scale to the machine).

    SPIDER's released defaults: 1024 samples, 32 iterations, temperature 0.1. Ours are sized for 2 CPU
    cores (see :class:`contrack.baselines.spider.SpiderConfig`).
    """

    num_samples: int = 64
    max_iterations: int = 8
    temperature: float = 0.1
    top_fraction: float = 0.1
    first_knot_noise: float = 0.5
    last_knot_noise: float = 1.0
    final_noise_scale: float = 0.1
    exploit_fraction: float = 0.01
    exploit_noise_scale: float = 0.01
    improvement_threshold: float = 0.01  # relative to the nominal (sample 0) cost; < 0 never stops
    improvement_check_steps: int = 1
    z_eps: float = 1e-2

    def __post_init__(self) -> None:
        if self.num_samples < 2:
            raise ValueError(f"num_samples must be >= 2 (got {self.num_samples})")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1 (got {self.max_iterations})")
        if self.temperature <= 0 or not 0 < self.top_fraction <= 1:
            raise ValueError("temperature must be > 0 and top_fraction in (0, 1]")


def knot_noise_profile(num_knots: int, first: float = 0.5, last: float = 1.0) -> np.ndarray:
    """(K,) per-knot noise factors, log-spaced from ``first`` to ``last``."""
    if num_knots == 1:
        return np.array([float(first)])
    return np.logspace(np.log10(first), np.log10(last), num_knots)


def iteration_noise_factor(iteration: int, max_iterations: int, final_noise_scale: float = 0.1) -> float:
    """``final_noise_scale ** (iteration / max_iterations)``: 1 at iteration 0, shrinking geometrically."""
    return float(final_noise_scale) ** (float(iteration) / float(max_iterations))


def sample_knots(
    mean: np.ndarray,
    sigma: np.ndarray,
    iteration: int,
    config: SamplingConfig,
    rng: np.random.Generator,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """(N, K, D) samples around ``mean`` (K, D); see step 1 of the module docstring."""
    n = config.num_samples
    k, d = mean.shape
    scale = (
        np.asarray(sigma, dtype=np.float64).reshape(1, 1, d)
        * knot_noise_profile(k, config.first_knot_noise, config.last_knot_noise).reshape(1, k, 1)
        * iteration_noise_factor(iteration, config.max_iterations, config.final_noise_scale)
    )
    eps = rng.standard_normal((n, k, d)) * scale
    eps[0] = 0.0
    n_exploit = int(n * config.exploit_fraction)
    if n_exploit > 0:
        eps[n - n_exploit :] *= config.exploit_noise_scale
    samples = mean[None] + eps
    if bounds is not None:
        np.clip(samples, bounds[0], bounds[1], out=samples)
    return samples


def softmax_topk_weights(
    costs: np.ndarray, top_fraction: float = 0.1, temperature: float = 0.1, z_eps: float = 1e-2
) -> np.ndarray:
    """(N,) update weights: softmax of the z-scored rewards of the top ``top_fraction`` samples, 0 elsewhere."""
    c = np.asarray(costs, dtype=np.float64)
    n = len(c)
    top_k = max(1, int(top_fraction * n))
    idx = np.argsort(c, kind="stable")[:top_k]
    r = -c[idx]
    z = (r - r.mean()) / (r.std() + z_eps)
    logits = z / temperature
    e = np.exp(logits - logits.max())
    w = np.zeros(n)
    w[idx] = e / e.sum()
    return w


@dataclass
class IterationLog:
    """One optimiser iteration."""

    iteration: int
    noise_factor: float
    nominal_cost: float  # cost of sample 0 (the current mean)
    best_cost: float  # min over the samples
    topk_cost: float  # weighted cost of the update
    improvement: float  # nominal - best
    extra: dict = field(default_factory=dict)


@dataclass
class OptimizeResult:
    """What :func:`optimize` found."""

    mean: np.ndarray  # (K, D) the mean after the last update
    best: np.ndarray  # (K, D) the best evaluated sample among tracked iterations (the mean0 if none)
    best_cost: float  # its cost (inf if no iteration was tracked)
    iterations: int  # iterations run
    stopped_early: bool
    logs: list[IterationLog]


def optimize(
    cost_fn: Callable[[np.ndarray, int], np.ndarray],
    mean0: np.ndarray,
    sigma: np.ndarray,
    config: SamplingConfig,
    rng: np.random.Generator,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
    can_stop: Callable[[int], bool] | None = None,
    track_best: Callable[[int], bool] | None = None,
    inject: dict[int, np.ndarray] | None = None,
    log_extra: Callable[[int], dict] | None = None,
) -> OptimizeResult:
    """Run the annealed sampling loop of the module docstring.

    Args:
        cost_fn: ``(samples (N, K, D), iteration) -> costs (N,)``, lower is better.
        mean0: (K, D) initial mean (warm start).
        sigma: (D,) per-dimension noise scale.
        config: optimiser settings.
        rng: random generator (the only source of randomness).
        bounds: optional (lo, hi) each broadcastable to (K, D): samples are clipped into them.
        can_stop: whether early stopping may trigger after iteration ``i`` (default always).
        track_best: whether iteration ``i``'s samples compete for :attr:`OptimizeResult.best` (default always).
        inject: ``{iteration: plan (K, D)}``: replace sample 1 of that iteration with ``plan`` (e.g. the warm
            start re-checked under the final cost).
        log_extra: extra fields for each iteration's log.
    """
    mean = np.array(mean0, dtype=np.float64)
    best, best_cost = mean.copy(), np.inf
    logs: list[IterationLog] = []
    stalled = 0
    stopped = False
    i = 0
    for i in range(config.max_iterations):
        samples = sample_knots(mean, sigma, i, config, rng, bounds)
        if inject and i in inject:
            samples[1] = inject[i]
        costs = np.asarray(cost_fn(samples, i), dtype=np.float64).reshape(-1)
        if not np.isfinite(costs).all():
            finite = costs[np.isfinite(costs)]
            costs = np.where(np.isfinite(costs), costs, finite.max() if finite.size else 0.0)
        j = int(np.argmin(costs))
        if (track_best is None or track_best(i)) and costs[j] < best_cost:
            best, best_cost = samples[j].copy(), float(costs[j])
        w = softmax_topk_weights(costs, config.top_fraction, config.temperature, config.z_eps)
        mean = np.tensordot(w, samples, axes=1)
        improvement = float(costs[0] - costs[j])
        logs.append(
            IterationLog(
                iteration=i,
                noise_factor=iteration_noise_factor(i, config.max_iterations, config.final_noise_scale),
                nominal_cost=float(costs[0]),
                best_cost=float(costs[j]),
                topk_cost=float(w @ costs),
                improvement=improvement,
                extra=log_extra(i) if log_extra else {},
            )
        )
        if can_stop is None or can_stop(i):
            stalled = stalled + 1 if improvement <= config.improvement_threshold * abs(costs[0]) else 0
            if stalled >= config.improvement_check_steps and i + 1 < config.max_iterations:
                stopped = True
                break
    return OptimizeResult(mean=mean, best=best, best_cost=best_cost, iterations=i + 1, stopped_early=stopped, logs=logs)


__all__ = [
    "IterationLog",
    "OptimizeResult",
    "SamplingConfig",
    "iteration_noise_factor",
    "knot_noise_profile",
    "optimize",
    "sample_knots",
    "softmax_topk_weights",
]
