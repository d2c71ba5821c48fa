"""Virtual contact guidance: the simulator's virtual object controller and the spider gain schedule."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from contrack.baselines.spider import WindowGuidanceSchedule
from contrack.datasets.clip import ObjectTrack
from contrack.datasets.toy import make_toy_clip
from contrack.robot.spec import N_ARM
from contrack.sim.config import EnvConfig, SimConfig, TerminationConfig
from contrack.sim.env import TrackingEnv
from contrack.sim.virtual_object import quat_to_rotvec

NO_TERMINATION = TerminationConfig(pos_threshold=np.inf, rot_threshold=np.inf, curriculum=False)


@pytest.fixture(scope="module")
def toy_clip():
    return make_toy_clip(seconds=1.0)


@pytest.fixture(scope="module")
def floating_clip():
    """The toy robot, but the box's reference flies and tumbles in mid-air, away from the hand."""
    clip = make_toy_clip(seconds=1.0)
    t = np.arange(clip.num_frames) / clip.frame_rate
    pos = np.stack([0.6 + 0.1 * np.sin(2 * t), 0.3 + 0.05 * t, 0.4 + 0.1 * np.sin(3 * t)], axis=1)
    quat = Rotation.from_rotvec(np.stack([1.2 * np.sin(1.5 * t), 0.5 * t, 0.3 * np.cos(2 * t)], axis=1)).as_quat()
    o = clip.objects[0]
    return dataclasses.replace(clip, objects=[ObjectTrack(pos, quat, o.vertices, o.faces, o.log_path)])


def _env(clip, n, **kw):
    return TrackingEnv(clip, EnvConfig(num_envs=n, sim=SimConfig(nthread=1), termination=NO_TERMINATION, **kw))


# ---- schedule --------------------------------------------------------------------------------------


def test_guidance_schedule_values():
    s = WindowGuidanceSchedule()  # g0 100, final ratio 0.1, half of the iterations guided
    g = s.gains(8)
    np.testing.assert_allclose(g[:4], [100.0, 100.0 * 0.1 ** (1 / 3), 100.0 * 0.1 ** (2 / 3), 10.0])
    np.testing.assert_allclose(g[:4], [100.0, 46.42, 21.54, 10.0], rtol=1e-3)
    assert np.all(g[4:] == 0.0) and s.num_guided(8) == 4
    assert np.all(np.diff(g[:4]) < 0)  # annealed
    assert s.gain_at(3, 8) == pytest.approx(10.0) and s.gain_at(4, 8) == 0.0 and s.gain_at(7, 8) == 0.0
    g16 = s.gains(16)  # the default budget: 8 guided iterations 100 -> 10, then 8 at 0
    np.testing.assert_allclose(g16[:8], 100.0 * 0.1 ** (np.arange(8) / 7))
    assert g16[7] == pytest.approx(10.0) and np.all(g16[8:] == 0.0)
    # always at least one unguided iteration at the end, at least one guided when on
    assert s.num_guided(1) == 0 and s.gains(1).tolist() == [0.0]
    assert s.num_guided(2) == 1 and s.gains(2).tolist() == [100.0, 0.0]
    assert WindowGuidanceSchedule(guided_fraction=1.0).num_guided(16) == 15
    assert WindowGuidanceSchedule(gain=400.0, final_ratio=0.05, guided_fraction=0.25).gains(16)[3] == pytest.approx(
        20.0
    )
    assert np.all(WindowGuidanceSchedule(gain=0.0).gains(8) == 0.0)  # --no-guidance


def test_rotvec():
    rv = np.array([[0.3, -0.2, 0.5], [0.0, 0.0, 0.0], [1e-9, 0.0, 0.0], [0.0, 3.0, 0.0]])
    q = Rotation.from_rotvec(rv).as_quat()
    np.testing.assert_allclose(quat_to_rotvec(q), rv, atol=1e-12)
    np.testing.assert_allclose(quat_to_rotvec(-q), rv, atol=1e-12)  # sign-invariant


# ---- the controller in the environment -------------------------------------------------------------


def test_gain_zero_is_bit_identical(toy_clip):
    """Gain 0 (default, set explicitly, or on some rows of a mixed batch): exactly the env without the controller."""
    plain, guided = _env(toy_clip, 3), _env(toy_clip, 3)
    try:
        rng = np.random.default_rng(0)
        actions = rng.uniform(-1, 1, (30, 3, plain.action_dim))
        guided.set_virtual_gain(0.0)
        for a in actions[:10]:
            r0, r1 = plain.step(a), guided.step(a)
            np.testing.assert_array_equal(plain.capture_states(), guided.capture_states())
            for k in r0.terms:
                np.testing.assert_array_equal(r0.terms[k], r1.terms[k])
        assert guided.virtual_object is None  # never built: no cost
        guided.set_virtual_gain(np.array([0.0, 800.0, 0.0]))  # mixed batch: rows 0 and 2 unaffected
        for a in actions[10:20]:
            plain.step(a), guided.step(a)
        s0, s1 = plain.capture_states(), guided.capture_states()
        np.testing.assert_array_equal(s0[[0, 2]], s1[[0, 2]])
        assert not np.array_equal(s0[1], s1[1])
        assert np.all(guided.virtual_wrench[[0, 2]] == 0.0) and np.any(guided.virtual_wrench[1] != 0.0)
        guided.set_virtual_gain(0.0)  # off again: wrench cleared, steps identical once states agree
        guided.reset_envs(np.arange(3), plain.frame.copy(), plain.capture_states())
        for a in actions[20:]:
            plain.step(a), guided.step(a)
        np.testing.assert_array_equal(plain.capture_states(), guided.capture_states())
        assert np.all(guided.virtual_wrench == 0.0)
    finally:
        plain.close()
        guided.close()


def test_large_gain_holds_a_mid_air_object_on_its_track(floating_clip):
    env = _env(floating_clip, 3)
    try:
        env.set_virtual_gain(np.array([0.0, 400.0, 1600.0]))
        pos, rot = [], []
        for _ in range(env.num_frames):
            r = env.step(np.zeros((3, env.action_dim)))
            pos.append(r.info["obj_pos_err"])
            rot.append(r.info["obj_rot_err"])
        pos, rot = np.array(pos), np.array(rot)
        assert pos[-1, 0] > 0.3 and rot[:, 0].max() > 1.0  # no guidance: it falls
        assert pos[:, 2].max() < 0.015 and rot[:, 2].max() < 0.05  # 1600 1/s^2: tracks within 1.5 cm, 0.05 rad
        assert pos[:, 1].max() < 0.035  # 400 1/s^2: about 9.81 / 400 = 2.5 cm of sag
        assert pos[:, 2].mean() < pos[:, 1].mean()  # stiffer tracks better
        assert env.unstable_count == 0
    finally:
        env.close()


def test_open_hand_box_follows_reference_with_guidance(toy_clip):
    """The toy box without a grasp (fingers open) drops; a strong gain carries it along its track."""
    env = _env(toy_clip, 2)
    try:
        env.set_virtual_gain(np.array([0.0, 1600.0]))
        q = env.reference.qpos.reshape(env.num_frames, -1).copy()
        q[:, N_ARM:] = 0.0
        err = np.array([env.step_targets(np.tile(q[f], (2, 1))).info["obj_pos_err"] for f in range(env.num_frames)])
        assert err[:, 0].max() > 0.10 and err[:, 1].max() < 0.02
    finally:
        env.close()


def test_wrench_law_units(toy_clip):
    """A static offset of the object: F = m k_p dx (zero velocity, no reference motion), torque = I k_p dtheta."""
    env = _env(toy_clip, 1)
    try:
        env.set_virtual_gain(100.0, damping=0.0)
        ctl = env.virtual_object
        state = env.reference_states()[5:6].copy()
        lay = env.layout
        state[:, lay.free_pos[0]] += np.array([0.01, -0.02, 0.005])
        state[:, lay.free_linvel[0]] = 0.0
        state[:, lay.free_angvel[0]] = 0.0
        w = ctl.wrench(state, np.array([5]), np.array([100.0]), np.array([0.0]))
        m = env.model.body_mass[env.scene.objects[0].body_id]
        np.testing.assert_allclose(w[0, 0, :3], -m * 100.0 * np.array([0.01, -0.02, 0.005]), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(w[0, 0, 3:], 0.0, atol=1e-12)
        assert ctl.assistance(w)[0, 0] == pytest.approx(100.0 * np.linalg.norm([0.01, -0.02, 0.005]) / 9.81)
        # critical damping by default: k_d = 2 sqrt(k_p)
        np.testing.assert_allclose(ctl.default_damping(np.array([400.0])), [40.0])
        with pytest.raises(ValueError):
            env.set_virtual_gain(-1.0)
    finally:
        env.close()
