"""The casadi FK and the whole-clip smoothing program, the generated URDF, and the per-frame limits."""

from __future__ import annotations

import numpy as np
import pytest

from contrack.retarget.casadi_fk import evaluate_fk, hand_fk_function
from contrack.retarget.config import RetargetConfig
from contrack.retarget.ik import MinkRetargeter
from contrack.retarget.smooth import SmoothConfig, acceleration_norm, smooth_clip
from contrack.retarget.solvers import make_retargeter
from contrack.retarget.targets import targets_from_fk
from contrack.robot.kinematics import RobotKinematics
from contrack.robot.spec import FINGERS, joint_limits, model_joint_names

pytestmark = pytest.mark.filterwarnings("ignore:Please update your .hppfcl. imports:DeprecationWarning")


@pytest.mark.parametrize("side", ["right", "left"])
def test_casadi_fk_equals_mujoco_fk(side):
    rng = np.random.default_rng(3)
    base = np.array([0.05, -0.4 if side == "right" else 0.4, 0.02])
    lim = joint_limits(side)
    q = rng.uniform(lim.lower, lim.upper, size=(25, 19))
    mj = RobotKinematics([int(side == "right")], base[None]).fk(q[:, None])
    pos, rot, tips = evaluate_fk(hand_fk_function(side, base), q)
    assert np.abs(pos - mj.palm_pos[:, 0]).max() < 1e-9
    assert np.abs(rot - mj.palm_rot[:, 0]).max() < 1e-9
    assert np.abs(tips - mj.tips[:, 0]).max() < 1e-9


def test_generated_urdf_matches_mujoco_fk():
    import pinocchio as pin

    from contrack.retarget.urdf import cached_scene_urdf, tip_frame_name

    is_rhand, base = [1, 0], np.array([[0.0, -0.4, 0.0], [0.0, 0.4, 0.0]])
    model = pin.buildModelFromUrdf(str(cached_scene_urdf(is_rhand, base)))
    data = model.createData()
    rng = np.random.default_rng(4)
    sides = ("right", "left")
    q = np.stack([rng.uniform(joint_limits(s).lower, joint_limits(s).upper, size=(4, 19)) for s in sides], axis=1)
    mj = RobotKinematics(is_rhand, base).fk(q)
    for t in range(len(q)):
        qq = np.zeros(model.nq)
        for h, side in enumerate(sides):
            for j, name in enumerate(model_joint_names(side)):
                qq[model.joints[model.getJointId(name)].idx_q] = q[t, h, j]
        pin.framesForwardKinematics(model, data, qq)
        for h, side in enumerate(sides):
            palm = data.oMf[model.getFrameId(f"{side}_hand_link")]
            assert np.abs(palm.translation - mj.palm_pos[t, h]).max() < 1e-9
            assert np.abs(palm.rotation - mj.palm_rot[t, h]).max() < 1e-9
            for k, finger in enumerate(FINGERS):
                tip = data.oMf[model.getFrameId(tip_frame_name(side, finger))].translation
                assert np.abs(tip - mj.tips[t, h, k]).max() < 1e-9


def test_velocity_limits_hold_between_frames(release_clips):
    """A GRAB clip whose release qpos moves the wrist joints faster than the URDF allows: ours does not."""
    from contrack.datasets.clip import read_clip

    clip = read_clip(next(p for p in release_clips if "cubemedium" in p.name))
    kin = RobotKinematics(clip.is_rhand, clip.base_translation)
    targets = targets_from_fk(kin.fk(clip.qpos[:120].astype(np.float64)))
    sol = MinkRetargeter(clip.is_rhand, clip.base_translation, clip.frame_rate).solve(targets)
    for h, side in enumerate(clip.sides):
        speed = np.abs(np.diff(sol.qpos[:, h], axis=0)) * clip.frame_rate
        assert (speed <= joint_limits(side).velocity * (1 + 1e-6) + 1e-6).all()


def test_smooth_reduces_acceleration_and_keeps_tracking(release_clips):
    """60 frames of GRAB cubemedium where the per-frame IK lags behind a too-fast wrist (velocity limits)."""
    from contrack.datasets.clip import read_clip

    clip = read_clip(next(p for p in release_clips if "cubemedium" in p.name))
    kin = RobotKinematics(clip.is_rhand, clip.base_translation)
    truth = kin.fk(clip.qpos[100:160].astype(np.float64))
    targets = targets_from_fk(truth)
    config = RetargetConfig()
    per_frame = make_retargeter(clip.is_rhand, clip.base_translation, clip.frame_rate, config).solve(targets)
    result = smooth_clip(
        per_frame.qpos, targets, clip.sides, clip.base_translation, clip.frame_rate, config, SmoothConfig()
    )
    assert result.improved
    before, after = kin.fk(per_frame.qpos), kin.fk(result.qpos)
    acc_before, acc_after = (
        acceleration_norm(per_frame.qpos, clip.frame_rate),
        acceleration_norm(result.qpos, clip.frame_rate),
    )
    assert acc_after < 0.5 * acc_before
    tip_after = 1000 * np.linalg.norm(after.tips - truth.tips, axis=-1)
    palm_before = 1000 * np.linalg.norm(before.palm_pos - truth.palm_pos, axis=-1)
    palm_after = 1000 * np.linalg.norm(after.palm_pos - truth.palm_pos, axis=-1)
    assert np.median(tip_after) < 0.5 and tip_after.max() < 5.0
    assert palm_after.max() < palm_before.max()
    for h, side in enumerate(clip.sides):
        lim = joint_limits(side)
        q = result.qpos[:, h]
        assert (q >= lim.lower).all() and (q <= lim.upper).all()
        speed = np.abs(np.diff(q, axis=0)) * clip.frame_rate
        assert (speed <= lim.velocity * (1 + 1e-4)).all()
