"""MuJoCo Warp physics (``env.sim.physics = warp``, :mod:`contrack.sim.warp_physics`) against C MuJoCo.

Runs on Warp's CPU device (``CONTRACK_WARP_DEVICE=cuda`` runs the same checks on a GPU). Skips when the
``gpu`` extra (mujoco-warp) or the release clips are absent. Two release clips, the bimanual GRAB cube and the
articulated ARCTIC box: from the same start states with the same actions for 20 env steps, states, every
reward term, observations and contact flags agree within the tolerances of docs/warp_physics.md#agreement.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys

import numpy as np
import pytest

from contrack.core.errors import UserError
from contrack.sim.config import EnvConfig, EnvSettings, SimConfig, WarpConfig
from contrack.sim.env import TrackingEnv
from tests.conftest import release_clip

DEVICE = os.environ.get("CONTRACK_WARP_DEVICE", "cpu")
CLIPS = {"grab": "cubemedium_offhand_1", "arctic": "box_use_01"}
# start frames: GRAB's reference holds only its first ~60 frames (replay progress 0.35), ARCTIC's spread over the
# clip; docs/warp_physics.md#agreement has a start (ARCTIC frame 24) where the two solvers part
STARTS = {"grab": [0, 12, 24, 36], "arctic": [0, 74, 148, 223]}
ENVS, STEPS = 4, 20
# docs/warp_physics.md#agreement: Warp is float32 with solver tolerance 1e-6 (C: float64, 1e-8)
TOL_QPOS = 5e-4  # m / rad
TOL_QVEL = 1e-2  # m/s / rad/s
TOL_TERM = 2e-3  # a weighted reward term (the largest weight x dt_scale is 500 / 60 = 8.3)
TOL_OBS = 1e-2


def _warp_config(**kw) -> EnvConfig:
    sim = SimConfig(physics="warp", warp=WarpConfig(device=DEVICE, **kw))
    return EnvConfig(num_envs=ENVS, sim=sim)


def _run(env: TrackingEnv, starts: np.ndarray, actions: np.ndarray, states: np.ndarray):
    env.reset_envs(np.arange(ENVS), starts, states)
    results, wrenches = [], []
    for a in actions:
        results.append(env.step(a))
        wrenches.append(env.virtual_wrench)
    return results, env.capture_states(), np.array(wrenches)


@pytest.fixture(scope="module", params=sorted(CLIPS))
def pair(request):
    """A C env and a Warp env of one clip (same scene), and 20 steps of both from the same states."""
    pytest.importorskip("mujoco_warp")
    path = release_clip(CLIPS[request.param])
    c_env = TrackingEnv(path, EnvConfig(num_envs=ENVS))
    w_env = TrackingEnv(path, _warp_config(), scene=c_env.scene)
    starts = np.array(STARTS[request.param])
    init = c_env.reference_states()[starts]
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (STEPS, ENVS, c_env.action_dim))
    if request.param == "grab":  # virtual object wrenches (xfrc_applied) on two of the envs
        for env in (c_env, w_env):
            env.set_virtual_gain(np.array([0.0, 40.0, 0.0, 40.0]))
    for env in (c_env, w_env):
        env.set_eval_mode(True)  # thresholds 0.10 m / 1.00 rad: the envs run all 20 steps
    c_res, c_final, c_wrench = _run(c_env, starts, actions, init)
    w_res, w_final, w_wrench = _run(w_env, starts, actions, init)
    yield {
        "name": request.param,
        "c": c_env,
        "w": w_env,
        "starts": starts,
        "init": init,
        "actions": actions,
        "c_res": c_res,
        "w_res": w_res,
        "c_final": c_final,
        "w_final": w_final,
        "c_wrench": c_wrench,
        "w_wrench": w_wrench,
    }
    c_env.close()
    w_env.close()


def test_states_agree(pair):
    model = pair["c"].model
    q = slice(1, 1 + model.nq)
    v = slice(q.stop, q.stop + model.nv)
    c, w = pair["c_final"], pair["w_final"]
    assert np.abs(c[:, q] - w[:, q]).max() < TOL_QPOS
    assert np.abs(c[:, v] - w[:, v]).max() < TOL_QVEL
    assert np.abs(c[:, q] - pair["init"][:, q]).max() > 100 * TOL_QPOS  # the states moved


def test_rewards_observations_contacts_agree(pair):
    for c, w in zip(pair["c_res"], pair["w_res"]):
        assert set(c.terms) == set(w.terms)
        for name in c.terms:
            assert np.abs(c.terms[name] - w.terms[name]).max() < TOL_TERM, name
        for g in c.rewards:
            assert np.abs(c.rewards[g] - w.rewards[g]).max() < 3 * TOL_TERM, g
        assert np.abs(c.obs - w.obs).max() < TOL_OBS
        assert np.abs(c.critic_obs - w.critic_obs).max() < TOL_OBS
        np.testing.assert_array_equal(c.info["contact_sim"], w.info["contact_sim"])
        np.testing.assert_array_equal(c.terminated, w.terminated)
        np.testing.assert_array_equal(c.truncated, w.truncated)
        assert not w.info["unstable"].any()
    assert any(r.info["contact_sim"].any() for r in pair["w_res"])  # contacts were compared, not only zeros
    assert not any(r.info["frozen"].any() for r in pair["w_res"])  # every env stepped every time
    assert np.abs(pair["c_wrench"] - pair["w_wrench"]).max() < 1e-2
    if pair["name"] == "grab":
        assert np.abs(pair["w_wrench"]).max() > 0.1


def test_sensors_at_agree(pair):
    c, w = pair["c"], pair["w"]
    states = c.reference_states()[:: max(1, c.num_frames // 20)]
    sc, sw = c.backend.sensors_at(states), w.backend.sensors_at(states)
    poses = c.layout.object_poses(states)
    (flags_c, points_c), (flags_w, points_w) = c.contacts.read(sc, *poses), w.contacts.read(sw, *poses)
    np.testing.assert_array_equal(flags_c, flags_w)
    assert flags_c.any()
    assert np.abs(points_c - points_w).max() < 1e-4


def test_capture_restore_is_exact(pair):
    """A captured Warp state restored later reproduces the same states and rewards exactly."""
    w, actions = pair["w"], pair["actions"]
    w.reset_envs(np.arange(ENVS), pair["starts"], pair["init"])
    for a in actions[:5]:
        w.step(a)
    frames, snap = w.frame.copy(), w.capture_states()
    first = [w.step(a) for a in actions[5:10]]
    end = w.capture_states()
    w.reset_envs(np.arange(ENVS), frames, snap)
    second = [w.step(a) for a in actions[5:10]]
    np.testing.assert_array_equal(w.capture_states(), end)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a.obs, b.obs)
        for name in a.terms:
            np.testing.assert_array_equal(a.terms[name], b.terms[name])


def test_per_env_parameters_agree_with_c(pair):
    """Per-env object mass, friction and kp / kd scales on Warp's per-world model fields simulate what the C
    backend's scaled model copies simulate; nominal scales put back the shared fields exactly."""
    from contrack.sim.physics import ModelParams

    c, w = pair["c"], pair["w"]
    scaled = ModelParams(
        np.array([1.0, 1.3, 0.7, 1.0]),  # object mass
        np.array([1.0, 0.7, 1.3, 1.0]),  # friction
        np.array([1.0, 1.2, 0.8, 1.0]),  # kp
        np.array([1.0, 0.8, 1.2, 1.0]),  # kd
    )
    results = {}
    for name, env in (("c", c), ("w", w)):
        env.set_physics_params(np.arange(ENVS), scaled)
        assert np.array_equal(env.physics_params.table(), scaled.table())
        results[name] = _run(env, pair["starts"], pair["actions"], pair["init"])[1]
    model = c.model
    q = slice(1, 1 + model.nq)
    assert np.abs(results["c"][:, q] - results["w"][:, q]).max() < TOL_QPOS
    # the scales matter: the scaled envs left the nominal trajectory, env 3 (nominal) did not
    moved = np.abs(results["w"][:, q] - pair["w_final"][:, q]).max(axis=1)
    assert moved[1] > 10 * TOL_QPOS and moved[2] > 10 * TOL_QPOS
    assert moved[3] < TOL_QPOS
    for env in (c, w):
        env.set_physics_params(np.arange(ENVS), ModelParams.nominal(ENVS))
    assert w.backend.num_model_copies == 0
    np.testing.assert_array_equal(_run(w, pair["starts"], pair["actions"], pair["init"])[1], pair["w_final"])


def test_subset_step_and_graph(pair):
    """Stepping a subset leaves the other worlds exactly where they were and gives the stepped worlds the
    all-worlds result; graph replay equals direct launches."""
    w = pair["w"]
    backend = w.backend
    ctrl = w.controls(w.q_ref[pair["starts"]])
    backend.set_states(np.arange(ENVS), pair["init"])
    full = backend.step(ctrl)
    backend.set_states(np.arange(ENVS), pair["init"])
    ids = np.array([1, 3])
    part = backend.step(ctrl[ids], ids)
    np.testing.assert_array_equal(part.states, full.states[ids])
    np.testing.assert_array_equal(part.sensordata, full.sensordata[ids])
    np.testing.assert_array_equal(backend.states[[0, 2]], np.float32(pair["init"][[0, 2]]).astype(np.float64))
    direct = TrackingEnv(w.clip, _warp_config(graph=False), scene=w.scene).backend
    direct.set_states(np.arange(ENVS), pair["init"])
    for _ in range(2):
        out = direct.step(ctrl)
    backend.set_states(np.arange(ENVS), pair["init"])
    for _ in range(2):
        ref = backend.step(ctrl)
    np.testing.assert_array_equal(out.states, ref.states)
    direct.close()


@pytest.mark.parametrize("name", sorted(CLIPS))
def test_replay_progress_agrees(name):
    pytest.importorskip("mujoco_warp")
    from contrack.evaluation.replay import replay_clip

    path = release_clip(CLIPS[name])
    c = replay_clip(path)
    settings = EnvSettings()
    settings = dataclasses.replace(settings, sim=_warp_config().sim)
    w = replay_clip(path, settings=settings)
    assert w["progress"] == c["progress"]
    assert w["success_rate"] == c["success_rate"]
    assert abs(w["obj_pos_err_m"] - c["obj_pos_err_m"]) < 1e-3
    assert abs(w["contact_f1"] - c["contact_f1"]) < 1e-3
    assert w["unstable"] == c["unstable"] == 0


def test_missing_mujoco_warp_is_one_line(monkeypatch):
    from contrack.sim.warp_physics import import_warp

    monkeypatch.setitem(sys.modules, "mujoco_warp", None)  # import fails as when the extra is not installed
    with pytest.raises(UserError, match=r"install the gpu extra") as exc:
        import_warp()
    assert "\n" not in str(exc.value)


def test_bad_warp_device_is_refused():
    pytest.importorskip("mujoco_warp")
    from contrack.sim.warp_physics import import_warp, resolve_device

    wp, _ = import_warp()
    with pytest.raises(UserError, match="env.sim.warp.device"):
        resolve_device(wp, f"cuda:{wp.get_cuda_device_count()}")
    with pytest.raises(UserError, match="env.sim.warp.device"):
        EnvSettings(sim=SimConfig(warp=WarpConfig(device="gpu"))).check()


def test_train_and_eval_on_warp(tmp_path, capsys):
    """``contrack train --physics warp --updates 2`` end to end, then ``eval`` on either backend."""
    pytest.importorskip("mujoco_warp")
    from contrack.cli.main import main

    clip = release_clip(CLIPS["grab"])
    out = tmp_path / "run"
    small = ["--envs", "4", "--actor-hidden", "16", "16", "--critic-hidden", "16", "16", "--no-plots"]
    device = ["--set", f"env.sim.warp.device={DEVICE}"]
    assert main(["train", str(clip), "--out", str(out), "--physics", "warp", "--updates", "2", *small, *device]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["env"]["sim"]["physics"] == "warp"
    assert config["mujoco_warp_version"]
    capsys.readouterr()
    assert main(["eval", str(out), "--json", "--physics", "mujoco"]) == 0
    c_eval = json.loads(capsys.readouterr().out)
    assert c_eval["physics"] == "mujoco" and not (out / "eval.json").exists()  # not the run's own backend
    # the perturbed evaluation on Warp: per-world masses, friction and gains; seeded, so it repeats exactly
    perturbed = []
    for _ in range(2):
        assert main(["eval", str(out), "--json", "--perturb", "--episodes", "2", "--seed", "3"]) == 0
        perturbed.append(json.loads(capsys.readouterr().out))
    assert perturbed[0]["progress"] == perturbed[1]["progress"] and perturbed[0]["episodes"] == 2
    assert main(["train", "toy", "--out", str(tmp_path / "toy"), "--env", "toy", "--physics", "warp", *small]) == 1
    assert "toy env has no MuJoCo physics" in capsys.readouterr().err
