"""Evaluation metrics (docs/evaluation.md#metrics) on crafted records, the episode evaluator, the replay / bench CLI."""

from __future__ import annotations

import argparse
import json
import math

import mujoco
import numpy as np
import pytest

from contrack.cli import sim_cmd
from contrack.evaluation.episodes import run_episodes
from contrack.evaluation.metrics import (
    METRIC_KEYS,
    EpisodeRecord,
    aggregate,
    aggregate_results,
    episode_metrics,
)

T, O, H, L = 11, 1, 2, 10


def _record(pos_err: np.ndarray, n: int | None = None) -> EpisodeRecord:
    n = len(pos_err) if n is None else n
    return EpisodeRecord(
        num_frames=T,
        frames=np.arange(n),
        obj_pos_err=pos_err[:n, None],
        obj_rot_err=np.full((n, O), 0.1),
        arm_err=np.full(n, 0.02),
        finger_err=np.full(n, 0.05),
        sim_contact=np.zeros((n, O, H, L), bool),
        ref_contact=np.zeros((n, O, H, L), bool),
        sim_points=np.zeros((n, O, H, L, 3)),
        ref_points=np.zeros((n, O, H, L, 3)),
    )


def test_break_frame_errors_and_contact_confusion():
    pos = np.full(T, 0.01)
    pos[6] = 0.2  # breaks 0.10 m at frame 6
    rec = _record(pos, n=7)
    rec.arm_err[6] = 0.09
    # t <= tau: TP at (0, h0, l0), (3, h1, l2), (6, h0, l9); FP at (2, h0, l4); FN at (1, h1, l1), (5, h0, l3)
    for t, h, l in [(0, 0, 0), (3, 1, 2), (6, 0, 9)]:
        rec.sim_contact[t, 0, h, l] = rec.ref_contact[t, 0, h, l] = True
    rec.sim_contact[2, 0, 0, 4] = True
    rec.ref_contact[1, 0, 1, 1] = rec.ref_contact[5, 0, 0, 3] = True
    rec.sim_points[0, 0, 0, 0] = [0.01, 0, 0]
    rec.sim_points[3, 0, 1, 2] = [0, 0.02, 0]
    rec.ref_points[6, 0, 0, 9] = [0, 0, 0.03]
    rec.sim_points[1, 0, 1, 1] = [5.0, 5.0, 5.0]  # not a matched event: ignored
    m = episode_metrics(rec)
    assert m.tau == 6 and not m.success and m.progress == pytest.approx(0.6)
    assert m.obj_pos_err_m == pytest.approx((6 * 0.01 + 0.2) / 7)
    assert m.obj_rot_err_rad == pytest.approx(0.1)
    assert m.arm_err_rad == pytest.approx((6 * 0.02 + 0.09) / 7)
    assert m.finger_err_rad == pytest.approx(0.05)
    assert (m.tp, m.fp, m.fn) == (3, 1, 2)
    assert m.contact_precision == pytest.approx(0.75) and m.contact_recall == pytest.approx(0.6)
    assert m.contact_f1 == pytest.approx(2 * 0.75 * 0.6 / 1.35)
    assert m.contact_pt_err_m == pytest.approx(0.02)


def test_frames_after_tau_do_not_count_and_success():
    pos = np.full(T, 0.01)
    rec = _record(pos)
    rec.ref_contact[10, 0, 0, 0] = True  # at tau = T - 1: counts
    m = episode_metrics(rec)
    assert m.tau == T - 1 and m.success and m.progress == 1.0
    assert (m.tp, m.fp, m.fn) == (0, 0, 1) and m.contact_precision == 0.0 and m.contact_recall == 0.0
    assert math.isnan(m.contact_pt_err_m)
    pos[3] = 0.5
    rec2 = _record(pos)
    rec2.sim_contact[5:, 0, 0, 0] = True  # after the break: ignored
    m2 = episode_metrics(rec2)
    assert m2.tau == 3 and (m2.tp, m2.fp, m2.fn) == (0, 0, 0)
    # no reference and no simulated contact: precision, recall and F1 are undefined, not 1.0
    assert math.isnan(m2.contact_precision) and math.isnan(m2.contact_recall) and math.isnan(m2.contact_f1)
    # ... and left out of the mean over episodes, which says how many were defined
    out = aggregate([m, m2])
    assert out["contact_f1"] == m.contact_f1 == 0.0 and out["contact_f1_n"] == 1 and out["progress_n"] == 2
    assert aggregate([m2])["contact_f1"] is None and aggregate([m2])["contact_f1_n"] == 0
    json.dumps(aggregate([m2]))


def test_rotation_break_and_aggregate_keys():
    rec = _record(np.full(T, 0.0))
    rec.obj_rot_err[4] = 1.2
    m = episode_metrics(rec)
    assert m.tau == 4
    out = aggregate([m, episode_metrics(_record(np.full(T, 0.02)))], clip="c", method="replay")
    assert list(out)[:3] == ["clip", "method", "episodes"]
    assert set(METRIC_KEYS) <= set(out) and out["episodes"] == 2
    assert out["progress"] == pytest.approx(0.7) and out["success_rate"] == pytest.approx(0.5)
    assert out["progress_std"] == pytest.approx(0.3)
    assert out["contact_pt_err_m"] is None  # no matched event anywhere
    json.dumps(out)
    allc = aggregate_results([out, {**out, "progress": 0.1}])
    assert allc["clip"] == "all" and allc["episodes"] == 4 and allc["progress"] == pytest.approx(0.4)


@pytest.fixture(scope="module")
def dexter_path(release_clips):
    for p in release_clips:
        if "Cuboid_01" in p.name:
            return p
    pytest.skip("release clip Cuboid_01 not found")


def test_rollout_episode_replay_on_a_release_clip(dexter_path, tmp_path, monkeypatch):
    monkeypatch.setenv("CONTRACK_CACHE", str(tmp_path))
    from contrack.sim.config import EnvConfig
    from contrack.sim.env import TrackingEnv

    env = TrackingEnv(dexter_path, EnvConfig(num_envs=2))
    calls = []

    def policy(obs):
        calls.append(obs.shape)
        return np.zeros((len(obs), env.action_dim), np.float32)

    records = run_episodes(env, policy).records
    assert len(records) == 2 and calls[0] == (2, env.obs_dim)
    a, b = records
    np.testing.assert_array_equal(a.frames, b.frames)  # deterministic: both envs did the same
    np.testing.assert_array_equal(a.obj_pos_err, b.obj_pos_err)
    np.testing.assert_array_equal(a.frames, np.arange(len(a.frames)))
    m = episode_metrics(a)
    assert 0 <= m.progress <= 1 and m.tau == a.frames[-1]
    assert 0 <= m.obj_pos_err_m < 0.10 and 0 <= m.obj_rot_err_rad < 1.0
    assert 0 <= m.arm_err_rad < 0.05 and 0 <= m.finger_err_rad < 0.5  # zero residual: joints follow closely
    assert 0 <= m.contact_precision <= 1 and 0 <= m.contact_recall <= 1
    assert m.tp + m.fn > 0  # DexterHand clips hold the object from the start
    assert env.eval_mode is False  # restored
    env.close()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="contrack")
    sub = p.add_subparsers(dest="command")
    bench = sub.add_parser("bench")
    sim_cmd.register(sub)
    sim_cmd.register_bench(bench.add_subparsers(dest="bench"))
    return p


def test_cli_replay_and_bench(dexter_path, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("CONTRACK_CACHE", str(tmp_path))
    args = _parser().parse_args(["replay", str(dexter_path), "--json"])
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == "replay" and out["clip"] == dexter_path.stem and out["episodes"] == 1
    assert set(METRIC_KEYS) <= set(out)
    assert out["mujoco_version"] == mujoco.__version__

    argv = ["bench", "sim", str(dexter_path), "--envs", "2", "--steps", "3", "--reps", "1", "--json"]
    args = _parser().parse_args(argv)
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"env_steps_per_s", "raw_steps_per_s", "ratio", "split"} <= set(out)
    assert set(out["split"]) == {"physics", "rewards_obs", "other"}
    assert out["env_steps_per_s"] > 0 and out["ratio"] > 0
    assert out["mujoco_version"] == mujoco.__version__

    args = _parser().parse_args([*argv, "--threads", "2", "--scaling"])
    assert args.func(args) == 0
    rows = json.loads(capsys.readouterr().out)["scaling"]
    assert [r["nthread"] for r in rows] == [1, 2] and rows[0]["env_speedup"] == 1.0
    assert all(r["env_steps_per_s"] > 0 and r["raw_speedup"] > 0 for r in rows)


def test_cli_missing_clip_is_a_user_error():
    from contrack.core.errors import UserError

    args = _parser().parse_args(["replay", "/nonexistent/clip.h5"])
    with pytest.raises(UserError, match="clip file not found"):
        args.func(args)
