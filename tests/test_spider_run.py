"""The SPIDER-like baseline end to end on the toy clip: improvement over replay, exact replay of the file, CLI."""

from __future__ import annotations

import argparse
import dataclasses
import json

import mujoco
import numpy as np
import pytest

from contrack.baselines.sampling import SamplingConfig
from contrack.baselines.spider import SpiderConfig, WindowGuidanceSchedule, interpolation_matrix, run_spider
from contrack.datasets.clip import write_clip
from contrack.datasets.toy import make_toy_clip
from contrack.datasets.trajectory import is_trajectory_file, read_trajectory
from contrack.evaluation.metrics import METRIC_KEYS, aggregate
from contrack.evaluation.trajectory_eval import (
    evaluate_trajectory,
    resimulate,
    resimulation_metrics,
    stored_pose_mismatch,
)
from contrack.sim.factory import make_replay_env

SMALL = SpiderConfig(sampling=SamplingConfig(num_samples=16, max_iterations=4), threads=2, seed=0)


@pytest.fixture(scope="module")
def toy_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("spider") / "toy_box.h5"
    write_clip(make_toy_clip(seconds=1.0, box_half=0.05), path)  # a big box the fingers touch: it slips in replay
    return path


@pytest.fixture(scope="module")
def spider_run(toy_path):
    out = toy_path.parent / "toy_spider.h5"
    return run_spider(toy_path, SMALL, out=out, progress=False), out


def test_interpolation_matrix():
    m = interpolation_matrix(96, 4, 24)
    assert m.shape == (96, 5)
    np.testing.assert_allclose(m.sum(axis=1), 1.0)
    np.testing.assert_array_equal(m[0], [1, 0, 0, 0, 0])  # the anchor at the window start
    np.testing.assert_array_equal(m[24], [0, 1, 0, 0, 0])  # knot 1 at 0.4 s
    np.testing.assert_array_equal(m[72], [0, 0, 0, 1, 0])
    np.testing.assert_allclose(m[12], [0.5, 0.5, 0, 0, 0])  # linear in between
    np.testing.assert_allclose(m[95], [0, 0, 0, 1 / 24, 23 / 24])
    np.testing.assert_array_equal(interpolation_matrix(30, 4, 24), m[:30])  # cut horizon at the clip end


def test_spider_improves_on_replay(spider_run):
    result, _ = spider_run
    assert result.resim_exact  # committed rollout == gain-0 re-simulation from frame 0, bit for bit
    assert result.replay["progress"] < 0.3 and result.replay_cost > 0.7  # replay drops the box early
    assert result.metrics["progress"] == 1.0  # fixed seed: spider carries it to the end
    assert result.cost < 0.3 * result.replay_cost
    assert result.metrics["method"] == "spider" and result.replay["method"] == "replay"
    # the schedule: guided iterations first (annealed), unguided last; the plan is committed unguided
    k_g = SMALL.guidance.num_guided(4)
    for w in result.windows:
        assert w.gains[:k_g] == pytest.approx(WindowGuidanceSchedule().gains(4)[:k_g].tolist())
        assert all(g == 0.0 for g in w.gains[k_g:]) and w.iterations > k_g
        assert w.committed_cost <= w.warm_start_cost  # never worse than the warm start on its horizon
    assert sum(w.committed for w in result.windows) == result.trajectory.num_frames


def test_trajectory_file_replays_exactly(spider_run, toy_path):
    result, out = spider_run
    assert is_trajectory_file(out)
    traj = read_trajectory(out)
    assert traj.method == "spider" and traj.rate_hz == 60.0 and traj.clip == str(toy_path)
    assert traj.q_target.shape == (59, 1, 19) and traj.qpos.shape == (59, 1, 19)
    assert traj.object_pos.shape == (59, 1, 3) and traj.object_quat_xyzw.shape == (59, 1, 4)
    assert traj.params["config"]["sampling"]["num_samples"] == 16 and traj.params["resim_exact"] is True
    assert traj.params["guidance_gains"][-1] == 0.0
    assert traj.params["mujoco_version"] == mujoco.__version__
    # contrack eval TRAJ: same metrics as the run reported, same JSON keys as aggregate()
    metrics = evaluate_trajectory(out)
    assert metrics == result.metrics
    assert set(metrics) == set(aggregate([], clip="x", method="y")) and metrics["clip"] == "toy_box"
    # the stored simulated poses are exactly what a gain-0 replay of q_target produces
    env = make_replay_env(toy_path)
    try:
        resim = resimulate(env, traj.q_target)
        assert stored_pose_mismatch(traj, resim) == 0.0
        # the reference replay is the q_target = q_ref special case (matches `contrack replay`)
        from contrack.evaluation.replay import replay_clip

        replay = resimulation_metrics(resimulate(env, env.reference.qpos), "toy_box", "replay")
        expected = replay_clip(toy_path)
        for key in METRIC_KEYS:
            assert replay[key] == expected[key], key
        assert replay == result.replay
    finally:
        env.close()
    # the check is sharp: the stored poses do not match a replay of slightly different targets
    env = make_replay_env(toy_path)
    try:
        assert stored_pose_mismatch(traj, resimulate(env, traj.q_target + np.float32(0.01))) > 1e-4
    finally:
        env.close()


def test_trajectory_checks(spider_run, toy_path):
    from contrack.core.errors import UserError

    _, out = spider_run
    traj = read_trajectory(out)
    short = dataclasses.replace(traj, q_target=traj.q_target[:-1], qpos=None, object_pos=None, object_quat_xyzw=None)
    with pytest.raises(UserError):
        evaluate_trajectory(short, clip=toy_path)
    with pytest.raises(UserError):
        evaluate_trajectory(dataclasses.replace(traj, rate_hz=30.0), clip=toy_path)


def test_cli_spider_json(toy_path, tmp_path, capsys):
    from contrack.cli import spider_cmd

    parser = argparse.ArgumentParser()
    spider_cmd.register(parser.add_subparsers())
    out = tmp_path / "cli.h5"
    args = parser.parse_args(
        [
            "spider",
            str(toy_path),
            "--out",
            str(out),
            "--samples",
            "8",
            "--iterations",
            "2",
            "--threads",
            "1",
            "--no-guidance",
            "--seed",
            "3",
            "--json",
            "--no-progress",
        ]
    )
    assert args.func(args) == 0
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert payload["method"] == "spider-noguide" and payload["replay"]["method"] == "replay"
    assert payload["clip"] == "toy_box" and payload["resim_exact"] is True
    for key in METRIC_KEYS:
        assert key in payload and key in payload["replay"]
    traj = read_trajectory(out)
    assert traj.method == "spider-noguide" and traj.params["guidance_gains"] == [0.0, 0.0]
    assert traj.params["config"]["seed"] == 3
    assert evaluate_trajectory(out)["progress"] == payload["progress"]
    # the table form
    args = parser.parse_args(
        [
            "spider",
            str(toy_path),
            "--out",
            str(out),
            "--samples",
            "4",
            "--iterations",
            "1",
            "--threads",
            "1",
            "--no-progress",
        ]
    )
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "progress" in text and "replay" in text and "spider" in text
    with pytest.raises(SystemExit):
        parser.parse_args(["spider", str(toy_path)])  # --out is required


def test_export_real_accepts_spider_trajectories(spider_run, tmp_path):
    from contrack.export.real import ExportConfig, export_joint_commands
    from contrack.export.sources import load_joint_source

    _, out = spider_run
    src = load_joint_source(out)
    assert src.provenance["source"] == "trajectory" and src.provenance["method"] == "spider"
    assert src.q.shape == (59, 1, 19) and src.rate_hz == 60.0
    res = export_joint_commands(
        src.q, src.rate_hz, src.sides, tmp_path / "export", src.provenance, ExportConfig(force=True)
    )
    assert all(f.is_file() for f in res.files) and any(f.suffix == ".csv" for f in res.files) and len(res.times) > 5


def test_eval_text_table(spider_run):
    from contrack.evaluation.trajectory_eval import format_trajectory_metrics

    result, _ = spider_run
    text = format_trajectory_metrics(result.metrics)
    assert "method    spider" in text and "progress          1.0000" in text
