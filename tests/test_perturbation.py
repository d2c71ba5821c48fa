"""The perturbed evaluation (``contrack eval --perturb``): seeded and reproducible, different from the nominal
episode, and every perturbation reaches the physics (model copies, delayed commands, displaced starts, noise)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from contrack.datasets.clip import write_clip
from contrack.datasets.toy import make_toy_clip
from contrack.evaluation.episodes import run_episodes
from contrack.evaluation.perturbation import PerturbationConfig, draw_perturbations, evaluate_perturbed
from contrack.evaluation.trajectory_eval import evaluate_trajectory
from contrack.sim.config import EnvConfig, SimConfig
from contrack.sim.env import TrackingEnv
from contrack.sim.physics import ModelParams

EPISODES = 3
CONFIG = PerturbationConfig(episodes=EPISODES, seed=7)
ZERO = PerturbationConfig.nominal(EPISODES)


@pytest.fixture(scope="module")
def clip_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("perturb") / "toy.h5"
    write_clip(make_toy_clip(seconds=0.5, box_half=0.05), path)
    return path


def _env(clip_path, config: PerturbationConfig) -> TrackingEnv:
    return TrackingEnv(clip_path, config.env_config(EnvConfig(sim=SimConfig(nthread=1))))


@pytest.fixture(scope="module")
def env(clip_path):
    e = _env(clip_path, CONFIG)
    yield e
    e.close()


def _policy(obs: np.ndarray) -> np.ndarray:
    """A deterministic closed-loop policy that reads its observation (so observation noise matters)."""
    return np.tanh(obs[:, :38:2] * 3.0).astype(np.float32)


def test_draws_are_seeded_per_episode():
    a, b = draw_perturbations(CONFIG), draw_perturbations(CONFIG)
    np.testing.assert_array_equal(a.params.table(), b.params.table())
    np.testing.assert_array_equal(a.translation, b.translation)
    more = draw_perturbations(CONFIG, episodes=5)  # episode i's draw does not depend on the episode count
    np.testing.assert_array_equal(more.params.table()[:EPISODES], a.params.table())
    other = draw_perturbations(dataclasses.replace(CONFIG, seed=8))
    assert not np.allclose(other.params.table(), a.params.table())
    t = a.params.table()
    assert (np.abs(t[:, :2] - 1) <= 0.3).all() and (np.abs(t[:, 2:] - 1) <= 0.2).all()
    assert (np.linalg.norm(a.translation, axis=1) <= 0.005).all() and (a.translation[:, 2] == 0).all()
    assert (np.abs(a.yaw) <= np.deg2rad(5.0)).all()


def test_mass_friction_and_gains_reach_the_model_copies(env):
    nominal = env.model
    obj = np.array([o.body_id for o in env.scene.objects])
    params = ModelParams(np.array([1.3, 1.0, 1.0]), np.array([1.0, 0.7, 1.0]), np.array([1.0, 1.0, 1.2]), np.ones(3))
    env.set_physics_params(np.arange(3), params)
    try:
        models = env.backend._models
        assert models[0] is not nominal and models[1] is not models[0] and env.backend.num_model_copies == 3
        np.testing.assert_allclose(models[0].body_mass[obj], 1.3 * nominal.body_mass[obj])
        np.testing.assert_allclose(models[0].body_inertia[obj], 1.3 * nominal.body_inertia[obj])
        np.testing.assert_allclose(models[1].geom_friction[:, 0], 0.7 * nominal.geom_friction[:, 0])
        np.testing.assert_allclose(models[2].actuator_gainprm[:, 0], 1.2 * nominal.actuator_gainprm[:, 0])
        np.testing.assert_allclose(models[2].actuator_biasprm[:, 1], 1.2 * nominal.actuator_biasprm[:, 1])
        np.testing.assert_array_equal(models[2].body_mass, nominal.body_mass)  # the nominal model is untouched
        np.testing.assert_array_equal(env.physics_params.table(), params.table())
        # the physics feels it: the same targets from the same state give three different next states
        env.reset_envs(np.arange(3), np.zeros(3, dtype=np.int64))
        env.step_targets(np.tile(env.q_ref[1] + 0.05, (3, 1)))
        s = env.capture_states(np.arange(3))
        assert not np.array_equal(s[0], s[1]) and not np.array_equal(s[1], s[2])
    finally:
        env.set_physics_params(np.arange(3), ModelParams.nominal(3))
    assert all(m is nominal for m in env.backend._models) and env.backend.num_model_copies == 0


def test_action_delay_shifts_commands_by_one_step(env):
    seen: list[np.ndarray] = []

    def counter(obs: np.ndarray) -> np.ndarray:
        a = np.full((len(obs), env.action_dim), 0.1 * (len(seen) + 1), dtype=np.float32)
        seen.append(a[0].copy())
        return a

    run = run_episodes(env, counter, max_steps=4, trace=True, action_delay=1)
    t = run.trace
    assert t is not None
    f = t.frames
    np.testing.assert_allclose(t.q_target[0], env.q_ref[f[0]])  # step 0: nothing has arrived yet (the reference)
    for k in range(1, 4):  # step k applies the whole target of step k - 1: its base and its residual
        np.testing.assert_allclose(t.q_target[k], env.q_ref[f[k - 1]] + seen[k - 1] * env.action_scale, rtol=1e-6)
    assert not np.allclose(env.q_ref[f[1]], env.q_ref[f[0]])  # the base moves, so its delay is seen
    q = env.q_ref[:6] + 0.02
    run_ol = run_episodes(env, q_target=q, max_steps=4, trace=True, action_delay=1)
    assert run_ol.trace is not None
    np.testing.assert_array_equal(run_ol.trace.q_target[0], q[0])  # nothing has arrived: its own first row
    np.testing.assert_array_equal(np.stack(run_ol.trace.q_target[1:]), q[:3])


def test_displaced_start_moves_the_object_rigidly(env):
    s0 = env.reference_states()[0][None]
    s = env.displace_objects(s0, np.array([[0.003, -0.004, 0.0]]), np.array([np.deg2rad(5.0)]))
    lay = env.layout
    shift = s[0, lay.free_pos] - s0[0, lay.free_pos]
    assert np.linalg.norm(shift) > 0.0 and abs(shift[0, 2]) < 1e-12
    q0, q1 = s0[0, lay.free_quat][0], s[0, lay.free_quat][0]
    angle = 2 * np.arccos(min(1.0, abs(float(np.dot(q0, q1)))))
    assert angle == pytest.approx(np.deg2rad(5.0), rel=1e-9)
    np.testing.assert_array_equal(s[0, lay.joint_qpos], s0[0, lay.joint_qpos])  # the robot is not moved


def test_perturbed_evaluation_is_reproducible_and_differs_from_nominal(clip_path, env):
    a = evaluate_perturbed(env, CONFIG, policy_fn=_policy, clip="toy", method="p")
    env2 = _env(clip_path, CONFIG)  # a fresh env with the same seed gives the same numbers
    try:
        b = evaluate_perturbed(env2, CONFIG, policy_fn=_policy, clip="toy", method="p")
    finally:
        env2.close()
    assert a == b
    assert a["episodes"] == EPISODES and len(a["perturbations"]) == EPISODES
    assert a["perturbation"]["seed"] == 7 and a["perturbation"]["mass_scale"] == 0.3
    assert np.all(env.physics_params.table() == 1.0)  # restored afterwards
    zero_env = _env(clip_path, ZERO)
    try:
        z = evaluate_perturbed(zero_env, ZERO, policy_fn=_policy, clip="toy", method="p")
        nominal = run_episodes(zero_env, _policy).metrics(clip="toy", method="p")
    finally:
        zero_env.close()
    # an all-zero perturbation is the nominal evaluation exactly; the perturbed one differs from it
    for key in ("obj_pos_err_m", "progress", "contact_f1"):
        assert z[key] == nominal[key]
    assert z["obj_pos_err_m_std"] == 0.0  # three identical episodes
    assert a["obj_pos_err_m"] != nominal["obj_pos_err_m"] and a["obj_pos_err_m_std"] > 0.0


def test_open_loop_trajectory_perturbed(clip_path, tmp_path):
    from contrack.datasets.clip import read_clip
    from contrack.datasets.trajectory import Trajectory, write_trajectory
    from contrack.evaluation.perturbation import evaluate_trajectory_perturbed

    clip = read_clip(clip_path)
    env = _env(clip_path, ZERO)
    q = env.q_ref.reshape(env.num_frames, 1, -1).astype(np.float32)
    env.close()
    traj = Trajectory(
        q_target=q,
        rate_hz=60.0,
        clip=str(clip_path),
        method="replay-traj",
        is_rhand=clip.is_rhand,
        base_translation=clip.base_translation,
    )
    path = write_trajectory(traj, tmp_path / "t.h5")
    nominal = evaluate_trajectory(path)
    z = evaluate_trajectory_perturbed(path, ZERO, nthread=1)
    assert z["obj_pos_err_m"] == pytest.approx(nominal["obj_pos_err_m"], rel=0, abs=0)
    p1 = evaluate_trajectory_perturbed(path, CONFIG, nthread=1)
    p2 = evaluate_trajectory_perturbed(path, CONFIG, nthread=1)
    assert p1 == p2 and p1["obj_pos_err_m"] != nominal["obj_pos_err_m"] and p1["episodes"] == EPISODES


def test_cli_eval_trajectory_perturb(clip_path, tmp_path, capsys):
    import argparse
    import json

    from contrack.cli import train_cmd
    from contrack.core.errors import UserError
    from contrack.datasets.clip import read_clip
    from contrack.datasets.trajectory import Trajectory, write_trajectory

    clip = read_clip(clip_path)
    env = _env(clip_path, ZERO)
    q = env.q_ref.reshape(env.num_frames, 1, -1).astype(np.float32)
    env.close()
    traj = Trajectory(q, 60.0, str(clip_path), "replay-traj", clip.is_rhand, clip.base_translation)
    path = write_trajectory(traj, tmp_path / "t.h5")
    parser = argparse.ArgumentParser()
    train_cmd.register(parser.add_subparsers())
    argv = ["eval", str(path), "--perturb", "--episodes", "2", "--seed", "7", "--set", "perturb.mass_scale=0.1"]
    args = parser.parse_args([*argv, "--json"])
    assert args.func(args) == 0
    m = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert m["episodes"] == 2 and m["perturbation"]["seed"] == 7 and m["perturbation"]["mass_scale"] == 0.1
    assert all(abs(p["object_mass"] - 1.0) <= 0.1 for p in m["perturbations"])
    args = parser.parse_args(argv)
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "episodes  2 perturbed" in text and "progress" in text
    with pytest.raises(UserError, match="without --perturb"):
        args = parser.parse_args(["eval", str(path), "--seed", "3"])
        args.func(args)


def test_cli_eval_run_perturb(clip_path, tmp_path, capsys):
    """A closed-loop MuJoCo policy (one PPO update): seeded, its own result file, the nominal one untouched."""
    import argparse
    import json

    from contrack.cli import train_cmd

    parser = argparse.ArgumentParser()
    train_cmd.register(parser.add_subparsers())
    out = tmp_path / "run"
    small = ["--envs", "2", "--steps-per-env", "4", "--actor-hidden", "8", "--critic-hidden", "8", "--no-plots"]
    args = parser.parse_args(["train", str(clip_path), "--out", str(out), "--updates", "1", *small])
    assert args.func(args) == 0
    args = parser.parse_args(["eval", str(out), "--json"])
    assert args.func(args) == 0
    capsys.readouterr()
    nominal = json.loads((out / "eval.json").read_text())
    perturbed = []
    for _ in range(2):
        args = parser.parse_args(["eval", str(out), "--json", "--perturb", "--episodes", "2", "--seed", "3"])
        assert args.func(args) == 0
        perturbed.append(json.loads(capsys.readouterr().out.strip().splitlines()[-1]))
    assert perturbed[0] == perturbed[1] and perturbed[0]["episodes"] == 2
    assert perturbed[0]["perturbation"]["seed"] == 3 and len(perturbed[0]["perturbations"]) == 2
    assert json.loads((out / "eval_perturbed.json").read_text()) == perturbed[0]
    assert json.loads((out / "eval.json").read_text()) == nominal
    assert perturbed[0]["obj_pos_err_m"] != nominal["obj_pos_err_m"]
