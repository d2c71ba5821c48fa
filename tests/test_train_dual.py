"""The dual controller: J over the last 100 episodes, J* over the last 20 updates, the lambda step."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contrack.train.config import DualConfig
from contrack.train.dual import DualController, sigmoid


def test_initial_weight_is_half():
    dual = DualController(DualConfig())
    assert dual.lam == 0.0 and dual.w_task == 0.5


def test_ratio_below_alpha_raises_w():
    dual = DualController(DualConfig())
    dual.add_episodes(np.full(100, 10.0))
    s1 = dual.step()  # J = J* = 10, ratio 1 -> lambda = 0.05 (0.9 - 1) = -0.005
    assert s1["J"] == 10.0 and s1["J_star"] == 10.0 and s1["ratio"] == pytest.approx(1.0)
    assert dual.lam == pytest.approx(-0.005)
    dual.add_episodes(np.full(100, 5.0))  # the window now holds 100 episodes of 5
    w_before = dual.w_task
    s2 = dual.step()  # J = 5, J* = 10, ratio 0.5 -> lambda += 0.05 * 0.4
    assert s2["J"] == 5.0 and s2["J_star"] == 10.0 and s2["ratio"] == pytest.approx(0.5)
    assert dual.lam == pytest.approx(-0.005 + 0.02)
    assert dual.w_task > w_before
    assert s2["w_task"] == pytest.approx(w_before)  # the update used the weight from before its lambda step
    assert dual.w_task == pytest.approx(sigmoid(0.015))


def test_ratio_above_alpha_lowers_w():
    dual = DualController(DualConfig())
    for j in (1.0, 2.0, 3.0):  # rising task return: ratio 1 > alpha each time
        dual.add_episodes(np.full(100, j))
        dual.step()
    assert dual.lam == pytest.approx(3 * 0.05 * (0.9 - 1.0))
    assert dual.w_task < 0.5


def test_episode_window_is_100():
    dual = DualController(DualConfig())
    dual.add_episodes(np.arange(150, dtype=float))  # only 50..149 remain
    s = dual.step()
    assert len(dual.episode_returns) == 100
    assert s["J"] == pytest.approx(np.arange(50, 150).mean())


def test_update_window_is_20_and_includes_current():
    dual = DualController(DualConfig())
    dual.add_episodes(np.full(100, 100.0))
    dual.step()  # J history [100]
    for _ in range(19):
        dual.add_episodes(np.full(100, 1.0))
        s = dual.step()
        assert s["J_star"] == 100.0  # still within the last 20 updates
    dual.add_episodes(np.full(100, 1.0))
    s = dual.step()  # the 100 has left the 20-update window
    assert len(dual.j_history) == 20
    assert s["J_star"] == 1.0 and s["ratio"] == pytest.approx(1.0)


def test_empty_buffer_leaves_lambda():
    dual = DualController(DualConfig())
    s = dual.step()
    assert dual.lam == 0.0 and math.isnan(s["J"]) and math.isnan(s["ratio"])
    assert len(dual.j_history) == 0


@pytest.mark.parametrize("w", [1.0, 0.5, 0.3])
def test_fixed_weight_ablation(w):
    dual = DualController(DualConfig(mode="fixed", fixed_w=w))
    dual.add_episodes(np.full(10, 3.0))
    s = dual.step()
    assert dual.w_task == w and s["w_task"] == w and dual.lam == 0.0
    assert s["J"] == 3.0  # still tracked and logged


def test_state_roundtrip():
    a = DualController(DualConfig())
    a.add_episodes(np.arange(120, dtype=float))
    a.step()
    b = DualController(DualConfig())
    b.load_state_dict(a.state_dict())
    assert (
        b.lam == a.lam and list(b.episode_returns) == list(a.episode_returns) and list(b.j_history) == list(a.j_history)
    )
    assert b.episode_returns.maxlen == 100 and b.j_history.maxlen == 20


def _j_stars(cfg: DualConfig, js: list[float]) -> tuple[list[float], list[float]]:
    """(J*, lambda) after each update of a controller fed 100 episodes of return ``j`` per update."""
    dual, stars, lams = DualController(cfg), [], []
    for j in js:
        dual.add_episodes(np.full(100, j))
        stars.append(dual.step()["J_star"])
        lams.append(dual.lam)
    return stars, lams


# a task return that peaks at 10 and erodes: 10 for 1 update, then 6 for 30 updates
ERODING = [4.0, 10.0] + [6.0] * 30


def test_running_max_j_star_keeps_the_best_of_all_updates():
    stars, lams = _j_stars(DualConfig(j_star="running_max", j_star_decay=1.0), ERODING)
    assert stars == [4.0, 10.0] + [10.0] * 30  # J* = max over all updates (Algorithm 1's running maximum)
    # ratio 1, 1, then 0.6 for 30 updates: lambda = 0.05 (2 (0.9 - 1) + 30 (0.9 - 0.6)) = 0.44
    assert lams[-1] == pytest.approx(0.05 * (2 * -0.1 + 30 * (0.9 - 0.6)), abs=1e-6)


def test_decayed_running_max_forgets_slowly():
    stars, _ = _j_stars(DualConfig(j_star="running_max", j_star_decay=0.9), ERODING)
    # J* <- max(J, 0.9 J*): 4, 10, 9, 8.1, 7.29, 6.561, then 6 = J from there on
    np.testing.assert_allclose(stars[:7], [4.0, 10.0, 9.0, 8.1, 7.29, 6.561, 6.0], rtol=0, atol=1e-12)
    assert stars[7:] == [6.0] * 25


def test_window_j_star_forgets_after_20_updates():
    stars, lams = _j_stars(DualConfig(), ERODING)  # the release rule: max of the last 20 updates
    assert stars[:21] == [4.0] + [10.0] * 20  # the 10 of update 2 is in the window of updates 2..21
    assert stars[21:] == [6.0] * 11  # then the eroded return is its own best: ratio 1, weight moves to style
    # lambda: 0.05 (2 (-0.1) + 19 (0.9 - 0.6) + 11 (-0.1)): less task weight than the running maximum's 0.44
    assert lams[-1] == pytest.approx(0.05 * (-0.2 + 19 * 0.3 - 1.1), abs=1e-6)


def test_running_max_state_roundtrip():
    cfg = DualConfig(j_star="running_max", j_star_decay=0.99)
    a = DualController(cfg)
    for j in (3.0, 8.0, 5.0):
        a.add_episodes(np.full(100, j))
        a.step()
    b = DualController(cfg)
    b.load_state_dict(a.state_dict())
    a.add_episodes(np.full(100, 2.0))
    b.add_episodes(np.full(100, 2.0))
    assert a.step() == b.step() and b.j_star == pytest.approx(8.0 * 0.99**2)
