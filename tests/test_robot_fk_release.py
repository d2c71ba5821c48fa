"""Our MuJoCo model against the release URDFs (``xarm_xhand_{left,right}.urdf``).

Forward kinematics of the palm and the five fingertip frames must agree with Pinocchio on the release
URDFs for every frame of the 13 release clips, and joint names, order and limits must equal the URDFs'.
Skipped where ``shared/`` is absent.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest

from contrack.robot import spec as rs
from contrack.robot.kinematics import RobotKinematics
from contrack.robot.mjcf import robot_spec

FK_TOLERANCE_M = 1e-3
ROT_TOLERANCE_RAD = 1e-3
N_RELEASE_CLIPS = 13

pytestmark = pytest.mark.filterwarnings("ignore:Please update your 'hppfcl' imports:DeprecationWarning")


def release_urdf(urdf_dir: Path, side: str) -> Path:
    path = urdf_dir / f"xarm_xhand_{side}.urdf"
    if not path.is_file():
        pytest.skip(f"release URDF not found: {path}")
    return path


def urdf_revolute_joints(path: Path) -> list[ET.Element]:
    return [j for j in ET.parse(path).getroot().findall("joint") if j.get("type") == "revolute"]


class PinocchioFK:
    """Palm + tip frame positions and palm rotation of one release URDF (arm base at the origin)."""

    def __init__(self, urdf: Path, side: str):
        import pinocchio as pin

        self.pin = pin
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()
        self.q_index = np.array([self.model.joints[self.model.getJointId(n)].idx_q for n in rs.urdf_joint_names(side)])
        names = [rs.PALM_LINK.format(side=side)] + [rs.TIP_LINKS[f].format(side=side) for f in rs.FINGERS]
        self.frame_ids = [self.model.getFrameId(n) for n in names]
        assert all(i < self.model.nframes for i in self.frame_ids)

    def __call__(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """qpos (T, 19) clip order -> positions (T, 6, 3) [palm, tips...] and palm rotations (T, 3, 3)."""
        pin, model, data = self.pin, self.model, self.data
        q = np.zeros((len(qpos), model.nq))
        q[:, self.q_index] = qpos
        pos = np.empty((len(qpos), len(self.frame_ids), 3))
        rot = np.empty((len(qpos), 3, 3))
        for t in range(len(qpos)):
            pin.framesForwardKinematics(model, data, q[t])
            for k, fid in enumerate(self.frame_ids):
                pos[t, k] = data.oMf[fid].translation
            rot[t] = data.oMf[self.frame_ids[0]].rotation
        return pos, rot


def rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) of a^T b for stacks of rotation matrices, from ||a - b||_F = 2 sqrt(2) sin(angle / 2)."""
    chord = np.linalg.norm(a - b, axis=(-2, -1)) / (2.0 * np.sqrt(2.0))
    return 2.0 * np.arcsin(np.clip(chord, 0.0, 1.0))


def test_release_clip_count(release_clips):
    assert len(release_clips) == N_RELEASE_CLIPS


def test_fk_matches_release_urdf(release_urdf_dir, release_clips):
    pin_fk = {side: PinocchioFK(release_urdf(release_urdf_dir, side), side) for side in rs.SIDES}
    worst = 0.0
    print()
    for clip in release_clips:
        with h5py.File(clip, "r") as h5:
            qpos = h5["qpos"][()].astype(np.float64)
            is_rhand = h5["is_rhand"][()]
            base = h5["base_translation"][()].astype(np.float64)
        ours = RobotKinematics(is_rhand, base).fk(qpos)
        ours_pos = np.concatenate([ours.palm_pos[:, :, None], ours.tips], axis=2)  # (T, H, 6, 3)
        pos_err, rot_err = [], []
        for h, flag in enumerate(is_rhand):
            ref_pos, ref_rot = pin_fk[rs.side_of(flag)](qpos[:, h])
            pos_err.append(np.linalg.norm(ours_pos[:, h] - (ref_pos + base[h]), axis=-1))
            rot_err.append(rotation_angle(ours.palm_rot[:, h], ref_rot))
        pos_err, rot_err = np.stack(pos_err), np.stack(rot_err)
        palm, tips = pos_err[..., 0], pos_err[..., 1:]
        print(
            f"{clip.name[:48]:<48} T={qpos.shape[0]:4d} H={qpos.shape[1]}  "
            f"palm max {palm.max():.2e} med {np.median(palm):.2e}  "
            f"tips max {tips.max():.2e} med {np.median(tips):.2e}  palm rot max {rot_err.max():.2e} rad"
        )
        assert pos_err.max() <= FK_TOLERANCE_M, clip.name
        assert rot_err.max() <= ROT_TOLERANCE_RAD, clip.name
        worst = max(worst, float(pos_err.max()))
    print(f"worst position error over all clips: {worst:.2e} m")


@pytest.mark.parametrize("side", rs.SIDES)
def test_joint_names_order_limits_match_urdf(release_urdf_dir, side):
    joints = urdf_revolute_joints(release_urdf(release_urdf_dir, side))
    assert [j.get("name") for j in joints] == rs.urdf_joint_names(side)
    lower = np.array([float(j.find("limit").get("lower")) for j in joints])
    upper = np.array([float(j.find("limit").get("upper")) for j in joints])
    effort = np.array([float(j.find("limit").get("effort")) for j in joints])
    velocity = np.array([float(j.find("limit").get("velocity")) for j in joints])
    limits = rs.joint_limits(side)
    np.testing.assert_allclose(limits.lower, lower, atol=1e-9)
    np.testing.assert_allclose(limits.upper, upper, atol=1e-9)
    np.testing.assert_allclose(limits.effort, effort, atol=1e-9)
    np.testing.assert_allclose(limits.velocity, velocity, atol=1e-9)

    model = robot_spec(side).compile()
    names = [model.joint(i).name for i in range(model.njnt)]
    assert names == rs.model_joint_names(side)
    assert [n.removeprefix(f"{side}_") if i < rs.N_ARM else n for i, n in enumerate(names)] == rs.urdf_joint_names(side)
    np.testing.assert_allclose(model.jnt_range[:, 0], lower, atol=1e-9)
    np.testing.assert_allclose(model.jnt_range[:, 1], upper, atol=1e-9)
    assert model.jnt_limited.all()


@pytest.mark.parametrize("side", rs.SIDES)
def test_mount_matches_urdf(release_urdf_dir, side):
    root = ET.parse(release_urdf(release_urdf_dir, side)).getroot()
    (eef,) = [j for j in root.findall("joint") if j.get("name") == "joint_eef"]
    assert eef.find("parent").get("link") == "link7"
    assert eef.find("child").get("link") == rs.PALM_LINK.format(side=side)
    origin = eef.find("origin")
    assert tuple(float(v) for v in origin.get("xyz").split()) == rs.MOUNT_XYZ
    assert tuple(float(v) for v in origin.get("rpy").split()) == rs.MOUNT_RPY[side]
