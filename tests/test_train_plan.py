"""ConTrack on a plan (``train --plan TRAJ``): the residual's base is the plan's joint targets, so a
zero-residual policy replays the plan exactly as ``contrack eval TRAJ`` re-simulates it, in training's
env, in ``eval RUN`` and in the rollout ``export-real`` / ``render`` / ``stream`` use."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
import torch

from contrack.cli.main import main
from contrack.core.errors import UserError
from contrack.datasets.clip import write_clip
from contrack.datasets.toy import make_toy_clip
from contrack.datasets.trajectory import Trajectory, write_trajectory
from contrack.evaluation.episodes import run_episodes
from contrack.evaluation.perturbation import PerturbationConfig, evaluate_trajectory_perturbed
from contrack.evaluation.trajectory_eval import evaluate_trajectory, resimulate
from contrack.robot.spec import N_ARM
from contrack.sim.factory import make_replay_env
from contrack.train.config import TrainConfig, with_overrides
from contrack.train.envs import make_env
from contrack.train.evaluate_run import evaluate_run, load_policy
from contrack.train.plan import PlanEnv, load_plan, plan_states
from contrack.train.rollout import policy_rollout
from contrack.train.run_folder import file_sha256
from contrack.train.runner import Trainer

SMALL = {("env", "num_envs"): 4, ("run", "updates"): 1, ("run", "progress_bar"): False, ("run", "plots"): False}


@pytest.fixture(scope="module")
def clip_and_plan(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plan")
    clip = make_toy_clip(seconds=1.0, box_half=0.03)
    clip_path = write_clip(clip, folder / "toy_box.h5")
    env = make_replay_env(clip_path)
    q = env.reference.qpos.astype(np.float32).copy()  # (T, 1, 19): the reference, then a plan off it
    q[:, :, N_ARM:] += 0.1  # fingers 0.1 rad more closed: not the reference, not a residual's reach
    q[:, :, 1] -= 0.05  # the shoulder 0.05 rad off (five times the arm residual's range)
    traj = Trajectory(q, 60.0, str(clip_path), "test-plan", clip.is_rhand, clip.base_translation)
    plan_path = write_trajectory(traj, folder / "toy_box.plan.h5")
    env.close()
    return clip_path, plan_path, traj


def _zero_residual(obs: np.ndarray) -> np.ndarray:
    return np.zeros((len(obs), 19), dtype=np.float32)


def test_zero_residual_replays_the_plan_exactly(clip_and_plan):
    clip_path, plan_path, traj = clip_and_plan
    want = resimulate(make_replay_env(clip_path), traj.q_target)  # what `contrack eval TRAJ` simulates
    plan = load_plan(plan_path, clip_path)
    env = make_env(str(clip_path), TrainConfig().env, 2, seed=0, evaluation=True, plan=plan)
    assert isinstance(env, PlanEnv) and np.array_equal(env.q_ref, traj.q_target.reshape(len(traj.q_target), -1))
    run = run_episodes(env, _zero_residual, trace=True)
    assert run.trace is not None
    steps = len(run.trace.states)
    assert steps > 10
    # the policy's episode ends at the first break (0.10 m / 1 rad), the re-simulation runs on: same states
    replay = run_episodes(make_replay_env(clip_path), q_target=traj.q_target, trace=True).trace
    assert replay is not None and steps <= len(replay.states)
    np.testing.assert_array_equal(run.trace.states, replay.states[:steps])
    np.testing.assert_array_equal(run.trace.q_target, traj.q_target.reshape(len(traj.q_target), -1)[: steps - 1])
    qpos, _ = env.inner.layout.joints(run.trace.states[1:])
    np.testing.assert_array_equal(qpos, want.qpos[: steps - 1])
    # the wrapper's frame bookkeeping follows the env's own
    np.testing.assert_array_equal(env.frame, env.inner.frame)
    # and the metrics are the trajectory's: the same record, frame for frame
    m_policy = run.metrics()
    m_traj = evaluate_trajectory(plan_path)
    assert m_policy["progress"] == m_traj["progress"]
    assert m_policy["contact_f1"] == m_traj["contact_f1"]


def test_a_residual_moves_around_the_plan_not_the_reference(clip_and_plan):
    clip_path, plan_path, traj = clip_and_plan
    env = make_env(str(clip_path), TrainConfig().env, 1, seed=0, evaluation=True, plan=load_plan(plan_path, clip_path))
    ones = np.ones((1, 19), dtype=np.float32)
    run = run_episodes(env, lambda obs: ones, trace=True, max_steps=3)
    assert run.trace is not None
    q_plan = traj.q_target.reshape(len(traj.q_target), -1)
    np.testing.assert_allclose(run.trace.q_target, q_plan[:3] + env.action_scale, rtol=0, atol=1e-12)


def test_plan_states_follow_the_plan_until_it_breaks(clip_and_plan):
    clip_path, plan_path, traj = clip_and_plan
    env = make_replay_env(clip_path)
    q_plan = traj.q_target.reshape(len(traj.q_target), -1).astype(np.float64)
    states = plan_states(env, q_plan)
    replay = run_episodes(make_replay_env(clip_path), q_target=q_plan, trace=True)
    assert replay.trace is not None
    np.testing.assert_array_equal(states[0], env.reference_states()[0])
    np.testing.assert_array_equal(states[1:5], replay.trace.states[1:5])  # the plan's, not the reference's
    assert not np.array_equal(states[1:5], env.reference_states()[1:5])


def test_trained_run_records_and_uses_the_plan(clip_and_plan, tmp_path):
    clip_path, plan_path, traj = clip_and_plan
    cfg = with_overrides(TrainConfig(), SMALL)
    run = tmp_path / "run"
    trainer = Trainer(str(clip_path), cfg, run, plan=plan_path)
    trainer.train()
    meta = json.loads((run / "config.json").read_text())
    assert meta["plan"] == str(plan_path.resolve()) and meta["plan_sha256"] == file_sha256(plan_path)
    # a zero residual: the run's rollout (export-real, stream, render) is the plan's re-simulation
    with torch.no_grad():
        trainer.policy.actor[-1].weight.zero_()
        trainer.policy.actor[-1].bias.zero_()
    trainer.save()
    rollout = policy_rollout(run)
    want = run_episodes(make_replay_env(clip_path), q_target=traj.q_target, trace=True).trace
    assert want is not None
    np.testing.assert_array_equal(rollout.recording.states, want.states)
    assert evaluate_run(run)["progress"] == evaluate_trajectory(plan_path)["progress"]
    # perturbed: the zero residual on its plan, delayed with it, is the plan's own perturbed evaluation
    perturb = PerturbationConfig(episodes=3, seed=7)
    got, traj_p = evaluate_run(run, perturb=perturb), evaluate_trajectory_perturbed(plan_path, perturb)
    for key in ("progress", "progress_std", "obj_pos_err_m", "contact_f1"):
        assert got[key] == traj_p[key], key
    assert got["perturbations"] == traj_p["perturbations"] and (run / "eval_perturbed.json").is_file()
    assert Trainer.resume(run).plan is not None
    # the plan is an input of the run: changing it afterwards is refused
    _, _, info = load_policy(run)
    assert info["plan"].sha256 == file_sha256(plan_path)
    changed = Trajectory(traj.q_target + 0.01, 60.0, traj.clip, "x", traj.is_rhand, traj.base_translation)
    other = write_trajectory(changed, tmp_path / "other.h5")
    plan_path_bytes = plan_path.read_bytes()
    try:
        plan_path.write_bytes(other.read_bytes())
        with pytest.raises(UserError, match="changed since training"):
            load_policy(run)
    finally:
        plan_path.write_bytes(plan_path_bytes)


def test_plan_of_another_length_is_refused(clip_and_plan, tmp_path):
    clip_path, _, traj = clip_and_plan
    short = Trajectory(traj.q_target[:-3], 60.0, traj.clip, "x", traj.is_rhand, traj.base_translation)
    path = write_trajectory(short, tmp_path / "short.h5")
    with pytest.raises(UserError, match="q_target"):
        make_env(str(clip_path), TrainConfig().env, 1, seed=0, plan=load_plan(path, clip_path))


def _bad_plans(traj: Trajectory, clip_path, folder):
    """(name, file, expected words) of plans ``contrack train --plan`` must refuse in one line."""
    q = traj.q_target
    other_clip = write_clip(make_toy_clip(seconds=1.0, box_half=0.03), folder / "other_clip.h5")
    cases = {
        "clip": (Trajectory(q, 60.0, str(other_clip), "x", traj.is_rhand, traj.base_translation), "clip"),
        "frames": (Trajectory(q[:-3], 60.0, traj.clip, "x", traj.is_rhand, traj.base_translation), "q_target"),
        "hands": (
            Trajectory(np.concatenate([q, q], axis=1), 60.0, traj.clip, "x", np.array([1, 0]), traj.base_translation),
            "q_target",
        ),
    }
    out = [(name, write_trajectory(t, folder / f"bad_{name}.h5"), word) for name, (t, word) in cases.items()]
    joints = folder / "bad_joints.h5"  # 18 joints per hand instead of 19: refused when read
    joints.write_bytes(out[0][1].read_bytes())
    with h5py.File(joints, "r+") as f:
        data = f["q_target"][()]
        del f["q_target"]
        f["q_target"] = data[:, :, :18]
    return [*out, ("joints", joints, "q_target")]


def test_bad_plan_files_are_one_line_and_exit_1(clip_and_plan, tmp_path, capsys):
    clip_path, _, traj = clip_and_plan
    for name, path, word in _bad_plans(traj, clip_path, tmp_path):
        out = tmp_path / f"run_{name}"
        rc = main(["train", str(clip_path), "--plan", str(path), "--envs", "2", "--updates", "1", "--out", str(out)])
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert rc == 1 and len(lines) == 1 and "Traceback" not in err, (name, err)
        assert str(path) in lines[0] and word in lines[0], (name, lines[0])
        assert not (out / "checkpoints").exists()  # nothing half-written
