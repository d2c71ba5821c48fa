"""The annealed top-k softmax sampling update (contrack.baselines.sampling) on toy costs with known minima."""

from __future__ import annotations

import numpy as np
import pytest

from contrack.baselines.sampling import (
    SamplingConfig,
    iteration_noise_factor,
    knot_noise_profile,
    optimize,
    sample_knots,
    softmax_topk_weights,
)

K, D = 4, 6
TARGET = np.random.default_rng(1).uniform(-1.0, 1.0, (K, D))


def quadratic(samples: np.ndarray, iteration: int) -> np.ndarray:
    return np.sum((samples - TARGET) ** 2, axis=(1, 2))


def test_noise_schedules_match_spider_defaults():
    np.testing.assert_allclose(knot_noise_profile(4, 0.5, 1.0), [0.5, 0.5 * 2 ** (1 / 3), 0.5 * 2 ** (2 / 3), 1.0])
    assert knot_noise_profile(1) == pytest.approx([0.5])
    # SPIDER: beta_traj = 0.1 ** (1 / 32), iteration i scaled by beta_traj ** i
    assert iteration_noise_factor(0, 32, 0.1) == 1.0
    assert iteration_noise_factor(1, 32, 0.1) == pytest.approx(0.1 ** (1 / 32))
    assert iteration_noise_factor(31, 32, 0.1) == pytest.approx(0.1 ** (31 / 32))  # ~0.107
    assert iteration_noise_factor(8, 8, 0.1) == pytest.approx(0.1)


def test_samples_nominal_exploit_and_noise_growth():
    cfg = SamplingConfig(num_samples=2000, max_iterations=8, exploit_fraction=0.01)
    mean = np.full((K, D), 0.3)
    sigma = np.linspace(0.1, 0.6, D)
    x = sample_knots(mean, sigma, 0, cfg, np.random.default_rng(0))
    assert x.shape == (2000, K, D)
    np.testing.assert_array_equal(x[0], mean)  # sample 0 = the un-noised mean
    exploit = x[-20:] - mean
    assert np.abs(exploit).max() < 0.01 * 4 * sigma.max()  # 1 % of samples at 0.01 x the noise
    std = (x[1:-20] - mean).std(axis=0)  # (K, D)
    expected = sigma[None, :] * knot_noise_profile(K)[:, None]
    np.testing.assert_allclose(std, expected, rtol=0.08)  # grows along the knots, per-dimension scale
    later = sample_knots(mean, sigma, 4, cfg, np.random.default_rng(0))
    np.testing.assert_allclose((later[1:-20] - mean).std(axis=0), expected * 0.1**0.5, rtol=0.08)
    lo, hi = np.full(D, -0.1), np.full(D, 0.35)
    clipped = sample_knots(mean, sigma, 0, cfg, np.random.default_rng(0), bounds=(lo, hi))
    assert clipped.min() >= -0.1 and clipped.max() <= 0.35


def test_softmax_topk_weights():
    costs = np.array(
        [5.0, 1.0, 3.0, 2.0, 9.0, 4.0, 8.0, 7.0, 6.0, 0.5, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0, 18.0, 19.0]
    )
    w = softmax_topk_weights(costs, top_fraction=0.1, temperature=0.1)
    assert w.sum() == pytest.approx(1.0)
    assert np.count_nonzero(w) == 2 and w[9] > w[1] > 0  # top 10 % of 20 = the 2 cheapest, best weighs most
    # z-scored: the two-sample case gives z = +-0.5 / (0.25 + 0.01) -> softmax at temperature 0.1
    z = 0.25 / (0.25 + 1e-2)
    assert w[9] == pytest.approx(1.0 / (1.0 + np.exp(-2 * z / 0.1)))
    flat = softmax_topk_weights(costs, top_fraction=0.1, temperature=100.0)
    assert flat[[1, 9]] == pytest.approx([0.5, 0.5], abs=0.01)
    assert softmax_topk_weights(np.array([3.0, 2.0]), 0.1)[1] == 1.0  # top_k >= 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_annealed_update_converges_to_the_minimum(seed):
    cfg = SamplingConfig(num_samples=256, max_iterations=24, improvement_threshold=-1.0)
    res = optimize(quadratic, np.zeros((K, D)), np.full(D, 0.5), cfg, np.random.default_rng(seed))
    start = float(quadratic(np.zeros((1, K, D)), 0)[0])
    assert start > 5.0
    assert np.sum((res.mean - TARGET) ** 2) < 0.06  # within ~0.05 per coordinate of the known minimum
    assert res.best_cost < 0.06 and res.iterations == 24 and not res.stopped_early
    assert np.all(np.diff([lg.best_cost for lg in res.logs][::6]) < 0)  # keeps improving


def test_noise_annealing_helps():
    """Same budget: shrinking the noise over iterations ends closer to the minimum than constant noise."""

    def final_error(final_noise_scale: float) -> float:
        errs = []
        for seed in range(5):
            cfg = SamplingConfig(
                num_samples=256, max_iterations=16, final_noise_scale=final_noise_scale, improvement_threshold=-1.0
            )
            res = optimize(quadratic, np.zeros((K, D)), np.full(D, 0.5), cfg, np.random.default_rng(seed))
            errs.append(np.sum((res.mean - TARGET) ** 2))
        return float(np.mean(errs))

    annealed, constant = final_error(0.1), final_error(1.0)
    assert annealed < 0.1
    assert annealed <= constant
    assert constant > 5 * annealed


def test_early_stop_and_best_tracking():
    flat = lambda x, i: np.zeros(len(x))  # noqa: E731 - no sample can improve on the mean
    cfg = SamplingConfig(num_samples=16, max_iterations=10, improvement_threshold=-1.01)
    res = optimize(flat, np.ones((K, D)), np.full(D, 0.5), cfg, np.random.default_rng(0))
    assert res.stopped_early and res.iterations == 1
    # stopping may be forbidden for the first iterations; the best is tracked only where asked
    res = optimize(
        flat,
        np.ones((K, D)),
        np.full(D, 0.5),
        cfg,
        np.random.default_rng(0),
        can_stop=lambda i: i >= 3,
        track_best=lambda i: i >= 3,
    )
    assert res.iterations == 4 and res.best_cost == 0.0
    # the best evaluated sample is returned exactly, and injected plans are evaluated
    seen = {}

    def cost(x, i):
        seen[i] = x.copy()
        return quadratic(x, i)

    res = optimize(
        cost,
        np.zeros((K, D)),
        np.full(D, 0.5),
        SamplingConfig(num_samples=32, max_iterations=3, improvement_threshold=-1.0),
        np.random.default_rng(0),
        inject={1: TARGET},
    )
    np.testing.assert_array_equal(seen[1][1], TARGET)
    np.testing.assert_array_equal(res.best, TARGET)
    assert res.best_cost == 0.0
