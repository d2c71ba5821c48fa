"""The reset library: EMA, decay and overwrite, frame 0, sampling distribution, failure-boundary starts."""

from __future__ import annotations

import numpy as np
import pytest

from contrack.train.config import ResetConfig
from contrack.train.reset_library import ResetLibrary

T, D = 10, 3


def make(num_envs: int = 4, t: int = T, **cfg) -> ResetLibrary:
    ref = np.arange(t * D, dtype=np.float64).reshape(t, D)  # recognisable reference states
    return ResetLibrary(ref, num_envs, ResetConfig(**cfg), np.random.default_rng(0))


def run_episode(lib: ResetLibrary, env: int, start: int, end: int, tag: float) -> None:
    """Record states ``tag * 1000 + frame`` for frames start..end in env's episode buffer."""
    lib.begin_episodes(np.array([env]), np.array([start]))
    for f in range(start, end + 1):
        frames = np.zeros(lib.episode_states.shape[0], dtype=np.int64)
        states = lib.episode_states[np.arange(len(frames)), frames].copy()
        frames[env] = f
        states[env] = tag * 1000 + f
        lib.record(frames, states)


def test_initialised_with_reference_states():
    lib = make()
    assert np.array_equal(lib.states, lib.reference)
    assert (lib.ema_len == 0).all() and (lib.best_len == 0).all()


def test_ema_uses_batch_mean_once_per_call():
    lib = make()
    run_episode(lib, 0, 2, 5, tag=1)
    run_episode(lib, 1, 4, 7, tag=2)
    lib.end_episodes(np.array([0, 1]), np.array([5, 7]))
    # frame 4: l = 5-4+1 = 2 (env 0) and 7-4+1 = 4 (env 1): batch mean 3 -> 0.05 * 3
    expected = np.zeros(T)
    expected[2:4] = 0.05 * np.array([4, 3])  # env 0 only
    expected[4:6] = 0.05 * np.array([3.0, 2.0])  # means of (2, 4) and (1, 3)
    expected[6:8] = 0.05 * np.array([2, 1])  # env 1 only
    np.testing.assert_allclose(lib.ema_len, expected)
    # a second call folds in with 0.95 / 0.05
    run_episode(lib, 2, 4, 4, tag=3)
    lib.end_episodes(np.array([2]), np.array([4]))
    expected[4] = 0.95 * expected[4] + 0.05 * 1
    np.testing.assert_allclose(lib.ema_len, expected)


def test_overwrite_rule_decay_and_frame0():
    lib = make()
    run_episode(lib, 0, 0, 3, tag=1)  # visits frame 0
    run_episode(lib, 1, 1, 5, tag=2)
    lib.end_episodes(np.array([0, 1]), np.array([3, 5]))
    # frame 0 never overwritten, though visited
    np.testing.assert_array_equal(lib.states[0], lib.reference[0])
    assert lib.best_len[0] == 0
    # frames 1..3: env 1 has the longer continuation (5-k+1 > 3-k+1) -> its states
    for k in (1, 2, 3):
        np.testing.assert_array_equal(lib.states[k], np.full(D, 2000.0 + k))
        assert lib.best_len[k] == 5 - k + 1
    np.testing.assert_array_equal(lib.states[6], lib.reference[6])  # unvisited
    # decay: 0.99999 per reset call, then an equal length beats the decayed best ...
    run_episode(lib, 2, 3, 5, tag=3)  # l_3 = 3 == best_len[3]
    lib.end_episodes(np.array([2]), np.array([5]))
    assert lib.best_len[1] == pytest.approx(5 * 0.99999)
    np.testing.assert_array_equal(lib.states[3], np.full(D, 3003.0))
    assert lib.best_len[3] == 3
    # ... and a shorter one does not
    run_episode(lib, 3, 2, 2, tag=4)  # l_2 = 1 < 4 * 0.99999
    lib.end_episodes(np.array([3]), np.array([2]))
    np.testing.assert_array_equal(lib.states[2], np.full(D, 2002.0))
    assert lib.best_len[2] == pytest.approx(4 * 0.99999**2)


def test_empty_call_still_decays_and_non_finite_not_stored():
    lib = make()
    run_episode(lib, 0, 1, 2, tag=1)
    lib.episode_states[0, 2] = np.nan
    lib.end_episodes(np.array([0]), np.array([2]))
    np.testing.assert_array_equal(lib.states[1], np.full(D, 1001.0))
    np.testing.assert_array_equal(lib.states[2], lib.reference[2])  # non-finite: kept the reference
    lib.end_episodes(np.array([], dtype=np.int64), np.array([], dtype=np.int64))
    assert lib.best_len[1] == pytest.approx(2 * 0.99999)  # set after the first call's decay


def test_soft_sampling_matches_softmax():
    lib = make(t=12, boundary_prob=0.0)
    lib.ema_len[:] = np.linspace(0, 8, 12)
    u = lib.ema_len[:11] / (12 - np.arange(11))
    p = np.exp(-u) / np.exp(-u).sum()
    np.testing.assert_allclose(lib.sampling_probs(), p)
    n = 200_000
    frames, states = lib.sample(n)
    assert frames.max() <= 10  # frame T-1 is never sampled
    freq = np.bincount(frames, minlength=11) / n
    sigma = np.sqrt(p * (1 - p) / n)
    assert np.all(np.abs(freq - p) < 5 * sigma)
    np.testing.assert_array_equal(states, lib.states[frames])


def test_temperature():
    lib = make(t=12, temperature=0.5)
    lib.ema_len[:] = np.linspace(0, 8, 12)
    u = lib.survival_ratio()
    np.testing.assert_allclose(lib.sampling_probs(), np.exp(-u / 0.5) / np.exp(-u / 0.5).sum())


def test_boundary_candidates_topk_and_frame0_forced():
    t = 150
    lib = make(t=t, boundary_topk=3)
    # u: 0 before 50, a jump at 50 -> 51, 120 -> 121 and 130 -> 131 (largest forward differences)
    u = np.zeros(t - 1)
    u[51:] += 0.1
    u[121:] += 0.3
    u[131:] += 0.2
    lib.ema_len[: t - 1] = u * (t - np.arange(t - 1))
    cands = lib.boundary_candidates()
    assert sorted(cands.tolist()) == [0, 120, 130]  # 50 was the 3rd largest; frame 0 replaced it
    lib2 = make(t=t, boundary_topk=64)
    lib2.ema_len[:] = lib.ema_len
    cands2 = lib2.boundary_candidates()
    assert len(cands2) == 64 and {0, 50, 120, 130} <= set(cands2.tolist())


def test_boundary_shift_clamped_at_zero():
    t = 150
    lib = make(t=t, boundary_prob=1.0, boundary_topk=3)
    u = np.zeros(t - 1)
    u[121:] += 0.3
    u[131:] += 0.2
    u[51:] += 0.1
    lib.ema_len[: t - 1] = u * (t - np.arange(t - 1))
    frames, _ = lib.sample(5000)
    # candidates 0, 120, 130 -> starts max(c - 100, 0) = 0, 20, 30, each about a third
    assert set(np.unique(frames).tolist()) == {0, 20, 30}
    freq = np.bincount(frames, minlength=31)[[0, 20, 30]] / 5000
    np.testing.assert_allclose(freq, 1 / 3, atol=0.03)


def test_fresh_library_boundary_lands_on_zero_for_short_clips():
    lib = make(t=90, boundary_prob=1.0)
    frames, _ = lib.sample(1000)
    assert (frames == 0).all()  # every candidate < 100 frames: the shift clamps to 0


def test_ablation_modes_use_reference_states():
    lib = make(t=12, reset_mode="start")
    lib.states[:] = -1.0  # a populated library must be ignored
    frames, states = lib.sample(50)
    assert (frames == 0).all() and np.array_equal(states, lib.reference[frames])
    lib = make(t=12, reset_mode="uniform")
    lib.states[:] = -1.0
    frames, states = lib.sample(20_000)
    assert frames.min() == 0 and frames.max() == 10
    np.testing.assert_allclose(np.bincount(frames) / 20_000, 1 / 11, atol=0.01)
    np.testing.assert_array_equal(states, lib.reference[frames])


def test_state_roundtrip_including_rng():
    a = make()
    run_episode(a, 0, 1, 4, tag=1)
    a.end_episodes(np.array([0]), np.array([4]))
    a.sample(3)
    b = make()
    b.load_state_dict(a.state_dict())
    fa, sa = a.sample(100)
    fb, sb = b.sample(100)
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(sa, sb)
    np.testing.assert_array_equal(a.ema_len, b.ema_len)
