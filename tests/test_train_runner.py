"""The trainer on the toy env: exact resume, learning, logs and plots."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest
import torch

from contrack.evaluation.episodes import evaluate_policy
from contrack.sim.point_mass_env import PointMassTrackingEnv
from contrack.train.config import TrainConfig, with_overrides
from contrack.train.logger import read_csv
from contrack.train.runner import Trainer

SMALL = {
    ("env", "kind"): "toy",
    ("env", "num_envs"): 16,
    ("ppo", "actor_hidden"): (32, 32),
    ("ppo", "critic_hidden"): (32, 32),
    ("run", "updates"): 6,
    ("run", "checkpoint_every"): 3,
    ("run", "eval_every"): 2,
    ("run", "plots"): False,
}


def small_config(extra: dict | None = None) -> TrainConfig:
    return with_overrides(TrainConfig(), {**SMALL, **(extra or {})})


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


TIMING = ("steps_per_s", "rollout_s", "update_s", "wall_s")


@pytest.mark.slow
def test_resume_is_exact(tmp_path):
    cfg = small_config()
    a = Trainer("toy", cfg, tmp_path / "a")
    rows_a = a.train()
    b = Trainer("toy", cfg, tmp_path / "b")
    b.train(updates=3)
    del b
    b = Trainer.resume(tmp_path / "b")
    assert b.update == 3
    rows_b = b.train()
    assert b.update == a.update == 6

    sa, sb = a.state_dict(), b.state_dict()
    for key in ("policy", "ppo", "dual", "library", "episodes", "env_state", "reset_hist", "eval_curve", "env_steps"):
        assert _same(sa[key], sb[key]), key
    assert sa["dual"]["lambda"] != 0.0 and len(sa["dual"]["episode_returns"]) > 0
    assert (sa["library"]["best_len"] > 0).any()
    assert _same(sa["rng"]["generator"], sb["rng"]["generator"])
    for ra, rb in zip(rows_a[3:], rows_b):
        assert _same({k: v for k, v in ra.items() if k not in TIMING}, {k: v for k, v in rb.items() if k not in TIMING})
    # the log of the resumed run is the uninterrupted one (timings aside)
    log_a, log_b = read_csv(tmp_path / "a" / "log.csv"), read_csv(tmp_path / "b" / "log.csv")
    assert [r["update"] for r in log_b] == [str(u) for u in range(1, 7)]
    for ra, rb in zip(log_a, log_b):
        assert {k: v for k, v in ra.items() if k not in TIMING} == {k: v for k, v in rb.items() if k not in TIMING}


def test_run_folder_contents(tmp_path):
    cfg = small_config({("run", "updates"): 2, ("run", "checkpoint_every"): 2, ("run", "plots"): True})
    tr = Trainer("toy", cfg, tmp_path / "run")
    rows = tr.train()
    run = tmp_path / "run"
    for name in (
        "config.json",
        "log.csv",
        "checkpoints/last.pt",
        "reset_hist.npy",
        "reset_library.npz",
        "eval_curve.csv",
        "replay.json",
        "plots/dual.png",
        "plots/task_ratio.png",
        "plots/reset_hist.png",
        "plots/progress.png",
    ):
        assert (run / name).is_file(), name
    assert any((run / "tb").iterdir())
    assert json.loads((run / "config.json").read_text())["mujoco_version"] == mujoco.__version__
    hist = np.load(run / "reset_hist.npy")
    assert hist.shape == (2, 90)
    # every reset is counted once: the initial 16 plus one per completed episode
    assert hist.sum() == 16 + sum(r["episode_count"] for r in rows)
    row = rows[-1]
    for key in ("w_task", "lambda", "J", "J_star", "ratio", "learning_rate", "kl", "steps_per_s", "eval_progress"):
        assert key in row and math.isfinite(row[key]), key
    assert 0.0 < row["ratio"] <= 1.0 + 1e-9


@pytest.mark.slow
def test_learning_on_toy_env_beats_reference_replay():
    cfg = with_overrides(
        TrainConfig(),
        {
            ("env", "kind"): "toy",
            ("env", "num_envs"): 16,
            ("ppo", "actor_hidden"): (64, 64),
            ("ppo", "critic_hidden"): (64, 64),
        },
    )
    tr = Trainer("toy", cfg, None)
    env = PointMassTrackingEnv(4, curriculum=False, seed=99)
    replay = evaluate_policy(env, lambda o: np.zeros((len(o), 4)))["progress"]
    before = evaluate_policy(env, tr.policy.policy_fn())["progress"]
    for _ in range(10):
        tr.train_update()
    after = evaluate_policy(env, tr.policy.policy_fn())
    assert replay == pytest.approx(45 / 89)  # the toy's reference replay breaks at mid-clip
    assert before < 0.3
    assert after["progress"] >= 0.9 and after["progress"] > replay + 0.3
    assert after["obj_pos_err_m"] < 0.06


def test_time_out_bootstrap_uses_value(monkeypatch):
    """On a time-out step the stored channel rewards carry + gamma * V(s_t) (release / rsl_rl)."""
    cfg = small_config({("env", "num_envs"): 2, ("env", "toy_frames"): 4, ("reset", "reset_mode"): "start"})
    tr = Trainer("toy", cfg, None)
    tr.env.thr_pos = 10.0  # never terminates: every episode is a time-out after 4 steps
    for _ in range(4):
        tr._rollout_step()
    st = tr.storage
    assert st.dones[:4].tolist() == [[False, False]] * 3 + [[True, True]]
    assert not st.dones[:3].any()
    # the raw channel rewards are below 17 per step (rg <= 1000/60); the bootstrap adds 0.99 V
    raw = st.rewards[3] - 0.99 * st.values[3]
    assert (raw.abs() < 17.5).all()
    assert not torch.allclose(st.rewards[3], raw)
