"""The ARCTIC hinge: fit from tracks, and the hinged child part's pose / velocity in the simulator."""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from contrack.datasets.clip import Clip, ObjectTrack
from contrack.datasets.toy import box_mesh
from contrack.sim.config import EnvConfig
from contrack.sim.env import TrackingEnv
from contrack.sim.hinge import fit_hinge
from contrack.sim.physics import FULLPHYSICS

AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
X_TRUE = np.array([0.05, 0.02, -0.01])
Y_TRUE = np.array([0.01, -0.03, 0.02])


def two_part_tracks(T: int = 90, fps: float = 30.0):
    t = np.arange(T) / fps
    r_i = Rotation.from_rotvec(np.stack([0.3 * np.sin(t), 0.2 * t, 0.1 * np.cos(2 * t)], axis=1))
    p_i = np.stack([0.4 + 0.05 * np.sin(t), 0.1 * t, 0.2 + 0.02 * np.cos(t)], axis=1)
    theta = 0.2 + 1.0 * np.sin(1.5 * t)
    r_h = Rotation.from_rotvec(theta[:, None] * AXIS[None])
    r_j = r_i * r_h
    p_j = p_i + r_i.apply(X_TRUE[None] - r_h.apply(Y_TRUE))
    return p_i, r_i.as_quat(), p_j, r_j.as_quat(), theta


def test_fit_recovers_a_known_axis_anchor_and_range():
    p_i, q_i, p_j, q_j, theta = two_part_tracks()
    fit = fit_hinge(0, 1, p_i, q_i, p_j, q_j)
    np.testing.assert_allclose(fit.axis, AXIS, atol=1e-9)
    np.testing.assert_allclose(fit.angles, theta, atol=1e-9)
    np.testing.assert_allclose([fit.lower, fit.upper], [theta.min(), theta.max()], atol=1e-12)
    assert fit.residual_rad < 1e-9 and fit.residual_m < 1e-9
    # the anchor is defined up to a shift along the axis (R a = a): the shift is the same on both sides
    dx, dy = fit.anchor_parent - X_TRUE, fit.anchor_child - Y_TRUE
    np.testing.assert_allclose(dx, dy, atol=1e-9)
    np.testing.assert_allclose(np.cross(dx, AXIS), 0.0, atol=1e-9)


def test_shared_translation_gives_origin_anchor():
    # ARCTIC: both parts share one translation track -> the minimum-norm anchor is the shared origin
    t = np.linspace(0, 2, 40)
    p = np.stack([t, 0 * t, 0 * t + 0.1], axis=1)
    q_i = Rotation.identity(40).as_quat()
    q_j = Rotation.from_rotvec(np.outer(np.linspace(0, 1.2, 40), [0, 0, -1.0])).as_quat()
    fit = fit_hinge(0, 1, p, q_i, p, q_j)
    np.testing.assert_allclose(fit.axis, [0, 0, -1.0], atol=1e-9)
    np.testing.assert_allclose(fit.anchor_parent, 0.0, atol=1e-9)
    np.testing.assert_allclose(fit.anchor_child, 0.0, atol=1e-9)
    np.testing.assert_allclose([fit.lower, fit.upper], [0.0, 1.2], atol=1e-9)


def articulated_clip() -> Clip:
    p_i, q_i, p_j, q_j, theta = two_part_tracks()
    T = len(p_i)
    v, f = box_mesh(0.02)
    objects = [ObjectTrack(p_i, q_i, v, f), ObjectTrack(p_j, q_j, v + 0.01, f)]
    qpos = np.zeros((T, 1, 19))
    qpos[:, 0, :7] = [0.0, 0.0, 0.0, 0.22, 3.14, 1.33, 0.0]
    return Clip(
        qpos=qpos,
        base_translation=np.zeros((1, 3)),
        is_rhand=np.array([1]),
        fps=np.array([30.0]),
        objects=objects,
        articulations={(0, 1): theta},
    )


def test_hinged_child_pose_and_velocity_match_mujoco(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTRACK_CACHE", str(tmp_path))
    env = TrackingEnv(articulated_clip(), EnvConfig(num_envs=1))
    m = env.model
    child = m.body("object_1").id
    assert m.body_parentid[child] == m.body("object_0").id
    jnt = m.body_jntadr[child]
    assert m.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_HINGE
    np.testing.assert_allclose(m.jnt_range[jnt], [env.scene.hinges[0].lower, env.scene.hinges[0].upper])

    states = env.reference_states()
    pos, quat, lin, ang = env.layout.object_state(states)
    d = mujoco.MjData(m)
    vel = np.zeros(6)
    for k in (0, 17, 44, 89):
        mujoco.mj_setState(m, d, states[k], FULLPHYSICS)
        mujoco.mj_forward(m, d)
        for o, body in enumerate((m.body("object_0").id, child)):
            np.testing.assert_allclose(pos[k, o], d.xpos[body], atol=1e-10)
            q_mj = d.xquat[body][[1, 2, 3, 0]]
            assert abs(abs(np.dot(quat[k, o], q_mj)) - 1.0) < 1e-10
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, body, vel, 0)  # at the body frame origin
            np.testing.assert_allclose(ang[k, o], vel[:3], atol=1e-9)
            np.testing.assert_allclose(lin[k, o], vel[3:], atol=1e-9)
    # the reference state puts the child exactly on its track (resampled 30 -> 60 Hz at even frames)
    np.testing.assert_allclose(pos[::2, 1], env.clip.objects[1].translations, atol=1e-6)
    env.close()
