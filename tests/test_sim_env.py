"""The batched tracking environment: capture/restore, determinism, instability, contacts, friction, layout."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from contrack.sim.config import EnvConfig, SimConfig, TerminationConfig
from contrack.sim.env import TrackingEnv
from contrack.sim.physics import FULLPHYSICS
from contrack.sim.rewards import TERM_NAMES

DT = 1.0 / 60.0


def _find(clips: list[Path], part: str) -> Path:
    for p in clips:
        if part in p.name:
            return p
    pytest.skip(f"release clip matching {part!r} not found")


@pytest.fixture(scope="module")
def dexter_path(release_clips) -> Path:
    return _find(release_clips, "Cuboid_01")


@pytest.fixture(scope="module")
def grab_path(release_clips) -> Path:
    return _find(release_clips, "cubemedium")


@pytest.fixture()
def env_factory(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTRACK_CACHE", str(tmp_path / "cache"))
    made = []

    def make(path, n=4, **kw):
        env = TrackingEnv(path, EnvConfig(num_envs=n, **kw))
        made.append(env)
        return env

    yield make
    for env in made:
        env.close()


def _run(env, actions):
    out = []
    for a in actions:
        r = env.step(a)
        out.append((env.capture_states(), r.obs.copy(), {k: v.copy() for k, v in r.terms.items()}, r.terminated.copy()))
    return out


def test_api_shapes_and_reference_states(env_factory, dexter_path):
    env = env_factory(dexter_path, n=2)
    assert env.action_dim == 19 and env.num_frames == 118
    assert env.obs_dim == env.critic_obs_dim == 19 + 7 + 19 + 6 + 10 + 6 * (19 + 7) + 10 + 1
    ref_states = env.reference_states()
    assert ref_states.shape == (env.num_frames, env.state_dim)
    q, qd = env.layout.joints(ref_states)
    np.testing.assert_allclose(q, env.reference.qpos)
    np.testing.assert_allclose(qd, env.reference.qvel)
    pos, quat, lin, ang = env.layout.object_state(ref_states)
    np.testing.assert_allclose(pos, env.reference.obj_pos)
    np.testing.assert_allclose(np.abs(np.sum(quat * env.reference.obj_quat, -1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(lin, env.reference.obj_linvel, atol=1e-12)
    np.testing.assert_allclose(ang, env.reference.obj_angvel, atol=1e-12)
    obs, critic = env.observations()
    assert obs.shape == (2, env.obs_dim) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs, critic)


def test_observation_layout_bimanual(env_factory, grab_path):
    env = env_factory(grab_path, n=2)
    assert env.obs_dim == 400  # 45 + 44 + 20 + 270 + 20 + 1, the release's count
    frames = np.array([7, env.num_frames - 2])
    obs = env.reset_envs(np.arange(2), frames)
    s = env.obs_builder.slices
    ref = env.reference
    np.testing.assert_allclose(obs[:, s["phase"]][:, 0], frames / (env.num_frames - 1), rtol=1e-6)
    np.testing.assert_allclose(obs[:, s["all_qpos"]][:, :38], ref.qpos[frames].reshape(2, -1), atol=1e-6)
    pose = obs[:, s["all_qpos"]][:, 38:]
    np.testing.assert_allclose(pose[:, :3], ref.obj_pos[frames, 0], atol=1e-6)
    wxyz = ref.obj_quat[frames, 0][:, [3, 0, 1, 2]]
    np.testing.assert_allclose(np.abs(np.sum(pose[:, 3:] * wxyz, -1)), 1.0, atol=1e-6)
    future = obs[:, s["ref_all_qpos"]].reshape(2, 6, 45)
    for i, f in enumerate(frames):
        idx = np.minimum(f + np.arange(6), env.num_frames - 1)  # clamped at T - 1
        np.testing.assert_allclose(future[i, :, :38], ref.qpos[idx].reshape(6, -1), atol=1e-6)
    ref_c = ref.contact[frames].transpose(0, 2, 1, 3).reshape(2, -1)  # hand -> object -> link
    np.testing.assert_array_equal(obs[:, s["ref_xhand_contact"]], ref_c)


def test_capture_restore_reproduces_the_rollout_exactly(env_factory, dexter_path):
    env = env_factory(dexter_path, n=3)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, size=(10, 3, env.action_dim))
    env.reset_envs(np.arange(3), np.array([0, 5, 20]))
    _run(env, actions[:4])
    saved = env.capture_states()
    frames = env.frame.copy()
    after = _run(env, actions[4:])
    env.reset_envs(np.arange(3), frames, saved)
    again = _run(env, actions[4:])
    for (s1, o1, t1, d1), (s2, o2, t2, d2) in zip(after, again):
        np.testing.assert_array_equal(s1, s2)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(d1, d2)
        for k in TERM_NAMES:
            np.testing.assert_array_equal(t1[k], t2[k])


def test_two_runs_with_one_seed_are_identical(env_factory, dexter_path):
    runs = []
    for _ in range(2):
        env = env_factory(dexter_path, n=2, seed=7)
        rng = np.random.default_rng(env.config.seed)
        runs.append(_run(env, rng.uniform(-1, 1, size=(6, 2, env.action_dim))))
    for (s1, o1, t1, _), (s2, o2, t2, _) in zip(*runs):
        np.testing.assert_array_equal(s1, s2)
        np.testing.assert_array_equal(o1, o2)
        for k in TERM_NAMES:
            np.testing.assert_array_equal(t1[k], t2[k])


def test_acceleration_terms_use_the_previous_step_velocity(env_factory, dexter_path):
    env = env_factory(dexter_path, n=2)
    env.reset_envs(np.arange(2), np.array([3, 30]))
    rng = np.random.default_rng(2)
    prev = env.capture_states()
    for _ in range(3):
        r = env.step(rng.uniform(-1, 1, size=(2, env.action_dim)))
        cur = env.capture_states()
        _, qd0 = env.layout.joints(prev)
        _, qd1 = env.layout.joints(cur)
        _, _, lin0, _ = env.layout.object_state(prev)
        _, _, lin1, _ = env.layout.object_state(cur)
        a_arm = (qd1[..., :7] - qd0[..., :7]) / DT
        a_obj = (lin1 - lin0) / DT
        expect_arm = -10 * (1 - np.exp(-np.mean(a_arm.reshape(2, -1) ** 2, 1) / 50**2)) * DT
        expect_obj = -100 * (1 - np.exp(-np.mean(a_obj.reshape(2, -1) ** 2, 1) / 50**2)) * DT
        np.testing.assert_allclose(r.terms["qacc_penalty_arm"], expect_arm, rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(r.terms["qacc_penalty_obj_pos"], expect_obj, rtol=1e-5, atol=1e-9)
        prev = cur


def test_instability_is_detected_counted_and_replaced(env_factory, dexter_path):
    env = env_factory(dexter_path, n=3)
    env.reset_envs(np.arange(3), np.array([10, 10, 10]))
    clean = env.capture_states()
    bad = clean.copy()
    lay = env.layout
    bad[1, lay.joint_qvel[3]] = 1e11  # beyond mjMAXVAL: MuJoCo warns (bad qvel) and stops this env's rollout
    bad[2, lay.free_linvel[0, 0]] = 500.0  # finite but absurd object speed
    env.backend.set_states(np.arange(3), bad)
    r = env.step(np.zeros((3, env.action_dim)))
    np.testing.assert_array_equal(r.info["unstable"], [False, True, True])
    assert r.terminated[1] and r.terminated[2] and not r.truncated[1:].any()
    assert env.unstable_count == 2
    for name in TERM_NAMES:
        assert r.terms[name][1] == 0.0 and r.terms[name][2] == 0.0
    states = env.capture_states()
    assert np.isfinite(states).all() and np.isfinite(r.obs).all()
    np.testing.assert_array_equal(states[1, 1:], env.reference_states()[10, 1:])  # the safe state
    # env 0 was not disturbed by its neighbours
    ref_env = env_factory(dexter_path, n=1)
    ref_env.reset_envs(np.array([0]), np.array([10]))
    ref_env.step(np.zeros((1, env.action_dim)))
    np.testing.assert_array_equal(ref_env.capture_states()[0], states[0])
    # a reset with non-finite states falls back to the reference states; the batch keeps stepping
    nan_states = np.full((2, env.state_dim), np.nan)
    obs = env.reset_envs(np.array([1, 2]), np.array([0, 4]), nan_states)
    assert np.isfinite(obs).all()
    r = env.step(np.zeros((3, env.action_dim)))
    assert not r.info["unstable"].any()


def test_time_out_pose_break_and_frozen_envs(env_factory, dexter_path):
    env = env_factory(dexter_path, n=2)
    t = env.num_frames
    states = env.reference_states()[[t - 2, 40]]
    states[1, env.layout.free_pos[0, 2]] += 0.3  # object 30 cm above its reference
    env.reset_envs(np.arange(2), np.array([t - 2, 40]), states)
    r = env.step(np.zeros((2, env.action_dim)))
    np.testing.assert_array_equal(r.frame, [t - 2, 40])
    assert not r.truncated[0] and r.terminated[1] and not r.truncated[1]
    r = env.step(np.zeros((2, env.action_dim)))
    assert r.frame[0] == t - 1 and r.truncated[0] and not r.terminated[0]
    # both ended: frozen, the same flags again, zero rewards
    frozen_states = env.capture_states()
    r = env.step(np.zeros((2, env.action_dim)))
    assert r.info["frozen"].all() and r.truncated[0] and r.terminated[1]
    assert all(np.all(v == 0) for v in r.rewards.values())
    np.testing.assert_array_equal(env.capture_states(), frozen_states)


def test_threshold_curriculum(env_factory, dexter_path):
    env = env_factory(dexter_path, n=1, termination=TerminationConfig(curriculum=True))
    assert env.thresholds == (0.10, 1.00)
    env.update_curriculum(np.array([True, True]))
    assert env.success_ema == pytest.approx(0.05)
    assert env.thresholds == (0.10, 1.00)  # EMA still below 0.9
    for _ in range(400):
        env.update_curriculum(np.ones(4, bool))
    pos, rot = env.thresholds
    assert pos == pytest.approx(0.05) and rot == pytest.approx(0.5)
    env.success_ema = 0.9495  # halfway between 0.9 and 0.999
    env.update_curriculum(np.array([0.9495]))
    assert env.thresholds[0] == pytest.approx(0.075, abs=1e-6)
    env.set_eval_mode(True)
    assert env.thresholds == (0.10, 1.00)
    state = env.state_dict()
    env.load_state_dict({**state, "success_ema": 0.0, "pos_threshold": 0.1})
    assert env.success_ema == 0.0
    env.load_state_dict(state)
    assert env.success_ema == state["success_ema"]
    off = env_factory(dexter_path, n=1, termination=TerminationConfig(curriculum=False))
    off.update_curriculum(np.ones(3, bool))
    assert off.success_ema == 0.0 and off.thresholds == (0.10, 1.00)


def _touching_state(env):
    """A reference state with the object moved onto the first hand's index link2 collision geom."""
    m, d = env.model, mujoco.MjData(env.model)
    state = env.reference_states()[0].copy()
    mujoco.mj_setState(m, d, state, FULLPHYSICS)
    mujoco.mj_forward(m, d)
    geom = env.scene.ids.collision_geom[0, 5]  # hand_index_rota_link2
    state[env.layout.free_pos[0]] = d.geom_xpos[geom] + np.array([0.0, 0.0, 0.0])
    mujoco.mj_setState(m, d, state, FULLPHYSICS)
    mujoco.mj_forward(m, d)
    return state, d


def test_friction_pairs(env_factory, grab_path, dexter_path):
    env = env_factory(grab_path, n=1)
    m, d = env.model, mujoco.MjData(env.model)
    mujoco.mj_setState(m, d, env.reference_states()[0], FULLPHYSICS)
    mujoco.mj_forward(m, d)
    ground = env.scene.ground_geom
    obj_geoms = set(env.scene.objects[0].geom_ids.tolist())
    pairs = [(int(c.geom[0]), int(c.geom[1]), c.friction[0]) for c in d.contact[: d.ncon]]
    ground_obj = [f for a, b, f in pairs if {a, b} & {ground} and {a, b} & obj_geoms]
    assert ground_obj and np.allclose(ground_obj, 1.0)  # the GRAB object rests on the ground at frame 0

    env2 = env_factory(dexter_path, n=1)
    _, d2 = _touching_state(env2)
    robot = set(env2.scene.ids.robot_geoms.tolist())
    obj2 = set(env2.scene.objects[0].geom_ids.tolist())
    hand_obj = [
        c.friction[0]
        for c in d2.contact[: d2.ncon]
        if {int(c.geom[0]), int(c.geom[1])} & robot and {int(c.geom[0]), int(c.geom[1])} & obj2
    ]
    assert hand_obj and np.allclose(hand_obj, 4.0)
    # hand-ground also combines to the ground's 1.0 (priority), as the release's multiply does
    assert m.geom_priority[ground] > m.geom_priority[next(iter(robot))]
    assert m.geom_friction[ground][0] == 1.0


def test_contact_sensors_match_mujoco_contacts(env_factory, dexter_path):
    env = env_factory(dexter_path, n=1)
    state, d = _touching_state(env)
    m = env.model
    pos, quat = env.layout.object_poses(state[None])
    flags, points = env.contacts.read(d.sensordata[None].copy(), pos, quat)
    # the same from data.contact directly
    link_geom = {}
    for l, name in enumerate(env.scene.link_names):
        body = m.body(env.scene.layout.sides[0] + "_hand_" + _body_suffix(name)).id
        for g in range(m.body_geomadr[body], m.body_geomadr[body] + m.body_geomnum[body]):
            link_geom[g] = l
    obj = set(env.scene.objects[0].geom_ids.tolist())
    acc: dict[int, list] = {}
    for c in d.contact[: d.ncon]:
        g = {int(c.geom[0]), int(c.geom[1])}
        if g & obj:
            for x in g & set(link_geom):
                acc.setdefault(link_geom[x], []).append(c.pos.copy())
    assert acc, "the crafted state should touch at least one link group"
    expect = np.zeros(10, bool)
    for l, ps in acc.items():
        expect[l] = True
        world = np.mean(ps[: env.scene.contact_slots], axis=0)
        r = d.xmat[env.scene.objects[0].body_id].reshape(3, 3)
        np.testing.assert_allclose(points[0, 0, 0, l], r.T @ (world - d.xpos[env.scene.objects[0].body_id]), atol=1e-9)
    np.testing.assert_array_equal(flags[0, 0, 0], expect)
    assert np.all(points[0, 0, 0, ~expect] == 0.0)


def _body_suffix(link: str) -> str:
    finger, k = link.split("_link")
    return {"index": f"index_rota_link{k}", "thumb": f"thumb_rota_link{k}", "middle": f"mid_link{k}"}.get(
        finger, f"{finger}_link{k}"
    )


def test_subset_threads_one_thread_equal_two(env_factory, dexter_path):
    """The rollout thread count does not change the physics."""
    outs = []
    for nthread in (1, 2):
        env = env_factory(dexter_path, n=4, sim=SimConfig(nthread=nthread))
        env.reset_envs(np.arange(4), np.array([0, 10, 20, 30]))
        rng = np.random.default_rng(0)
        outs.append(_run(env, rng.uniform(-1, 1, size=(3, 4, env.action_dim)))[-1][0])
    np.testing.assert_array_equal(outs[0], outs[1])


def test_compact_actor_with_delay_and_seeded_noise(env_factory, dexter_path):
    from contrack.sim.config import ObsConfig

    env = env_factory(dexter_path, n=2, obs=ObsConfig(actor="compact", delay_steps=(2, 2)))
    assert env.obs_dim == 2 * 19 + 13 and env.critic_obs_dim == 19 + 7 + 19 + 6 + 10 + 6 * 26 + 10 + 1
    obs0 = env.reset_envs(np.arange(2), np.array([0, 30]))
    crit = [env.observations()[1][:, :51]]
    np.testing.assert_array_equal(obs0, crit[0])  # a reset fills the history with the current vector
    actor = [obs0]
    for _ in range(4):
        r = env.step(np.zeros((2, env.action_dim)))
        actor.append(r.obs)
        crit.append(r.critic_obs[:, :51])
    np.testing.assert_array_equal(actor[1], crit[0])
    np.testing.assert_array_equal(actor[2], crit[0])
    for k in (3, 4):
        np.testing.assert_array_equal(actor[k], crit[k - 2])  # two steps late

    noisy = [env_factory(dexter_path, n=1, seed=s, obs=ObsConfig(qpos_noise_std=0.01)) for s in (5, 5, 6)]
    outs = [e.step(np.zeros((1, 19))).obs for e in noisy]
    np.testing.assert_array_equal(outs[0], outs[1])
    assert not np.array_equal(outs[0], outs[2])
    clean = noisy[0].observations()[1]
    assert np.abs(noisy[0].observations()[0][:, :26] - clean[:, :26]).max() > 0
    np.testing.assert_array_equal(noisy[0].observations()[0][:, 26:], clean[:, 26:])  # only the pose part
