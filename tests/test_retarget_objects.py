"""Object-aware IK and ``refine`` on crafted scenes with known answers (issue 16).

A right hand (arm base at the origin, :data:`ARM_NEUTRAL`, straight fingers) and a slab given in the palm
frame: the palm box's face is at palm-frame ``y = 0.025``, the straight index finger's distal capsule
surface at ``y = 0.0167`` (``z`` from -0.197 to -0.164).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from contrack.contacts.link_groups import link_names
from contrack.datasets.clip import Clip, ContactSet, ContactTrack, ObjectTrack
from contrack.retarget.config import RetargetConfig
from contrack.retarget.diagnostics import SceneKinematics
from contrack.retarget.ik import ARM_NEUTRAL, FrameScene, MinkRetargeter
from contrack.retarget.object_model import ObjectPoses, build_object_model
from contrack.retarget.object_terms import ContactTargets
from contrack.retarget.penetration import PenetrationMeter, primitives_of
from contrack.retarget.refine import refine_clip
from contrack.retarget.smooth import SmoothConfig
from contrack.retarget.targets import targets_from_fk
from contrack.robot.kinematics import RobotKinematics
from contrack.robot.spec import joint_limits, model_joint_names

Q0 = np.r_[ARM_NEUTRAL, np.zeros(12)]
JOINTS = model_joint_names("right")
THUMB_BEND = JOINTS.index("right_hand_thumb_bend_joint")
MID_JOINT1 = JOINTS.index("right_hand_mid_joint1")
INDEX_LINK2 = link_names().index("index_link2")
INDEX_TIP_POINT = (0.0264, None, -0.1807)  # palm frame, on the distal index capsule's axis


def _palm_pose() -> tuple[np.ndarray, np.ndarray]:
    fk = RobotKinematics([1], np.zeros((1, 3))).fk(Q0[None, None])
    return fk.palm_pos[0, 0], fk.palm_rot[0, 0]


def _slab(face_y: float, z_range: tuple[float, float], frames: int) -> ObjectTrack:
    """A 4 cm thick slab in the palm frame: x in [-0.055, 0.035] (clear of the thumb), y >= face_y."""
    lo, hi = np.array([-0.055, face_y, z_range[0]]), np.array([0.035, face_y + 0.04, z_range[1]])
    box = trimesh.creation.box(extents=hi - lo)
    box.apply_translation((lo + hi) / 2)
    pos, rot = _palm_pose()
    quat = Rotation.from_matrix(rot).as_quat()
    return ObjectTrack(np.repeat(pos[None], frames, 0), np.repeat(quat[None], frames, 0), box.vertices, box.faces)


def _index_contact(frames: int, face_y: float) -> tuple[np.ndarray, np.ndarray]:
    flags = np.zeros((frames, 1, 10), np.uint8)
    points = np.full((frames, 1, 10, 3), np.nan, np.float32)
    flags[:, 0, INDEX_LINK2] = 1
    points[:, 0, INDEX_LINK2] = [INDEX_TIP_POINT[0], face_y, INDEX_TIP_POINT[2]]
    return flags, points


def _signed_distances(qpos: np.ndarray, track: ObjectTrack) -> np.ndarray:
    """(T, 12) signed distance (m) of each hand primitive to the slab mesh."""
    kin = SceneKinematics([1], np.zeros((1, 3)))
    poses = kin.poses(qpos)
    meter = PenetrationMeter(
        primitives_of(kin.model, kin.ids.collision_geom.reshape(-1)), [(track.vertices, track.faces)]
    )
    obj = ObjectPoses.from_tracks([track])
    T = len(qpos)
    return meter.signed_distance(
        poses.geom_pos.reshape(T, -1, 3), poses.geom_rot.reshape(T, -1, 3, 3), obj.pos, obj.rot, max_distance=0.05
    )[:, :, 0]


def _assert_within_limits(qpos: np.ndarray, fps: float, side: str = "right") -> None:
    lim = joint_limits(side)
    q = np.asarray(qpos, np.float64)[:, 0]
    assert (q >= lim.lower - 1e-9).all() and (q <= lim.upper + 1e-9).all()
    assert (np.abs(np.diff(q, axis=0)) <= lim.velocity / fps + 1e-6).all()


def test_hand_inside_a_box_is_pushed_out_and_the_fingertip_contact_is_kept():
    T, face_y = 3, 0.020  # the palm face 5 mm inside the slab; the index capsule 3.3 mm below its face
    track = _slab(face_y, (-0.22, 0.02), T)
    q = np.repeat(Q0[None, None], T, 0)
    before = _signed_distances(q, track)
    assert before[:, 0].min() == pytest.approx(-0.005, abs=1e-4)  # the palm box, 5 mm deep
    flags, points = _index_contact(T, face_y)
    contacts = ContactTargets(flags[:, :, None].astype(bool), points[:, :, None].astype(np.float64))
    om = build_object_model([1], np.zeros((1, 3)), [track], detection_distance=0.02)
    ik = MinkRetargeter([1], np.zeros((1, 3)), 30.0, RetargetConfig(), object_model=om)
    fk = RobotKinematics([1], np.zeros((1, 3))).fk(q)
    sol = ik.solve(targets_from_fk(fk), q_start=Q0[None], scene=FrameScene(ObjectPoses.from_tracks([track]), contacts))
    after = _signed_distances(sol.qpos, track)
    assert after.min() > -2e-4  # out of the slab (0.2 mm: the hull tolerance of the linearised steps)
    assert after[:, 0].max() < 1e-3  # the palm rests on the surface, not pushed far off
    index = 5  # index_rota_link2 in COLLISION_LINK_SUFFIXES
    assert (after[:, index] <= RetargetConfig().contact_tolerance + 2e-4).all()  # still touching the face
    assert sol.converged.all()
    _assert_within_limits(sol.qpos, 30.0)


def _clip(track: ObjectTrack, qpos: np.ndarray, flags: np.ndarray, points: np.ndarray, fps: float = 30.0) -> Clip:
    links = ContactSet(link_names(), [ContactTrack(flags, points)])
    return Clip(
        qpos=qpos.astype(np.float32),
        base_translation=np.zeros((1, 3)),
        is_rhand=np.array([1]),
        fps=np.array([fps]),
        objects=[track],
        link_contacts=links,
    )


def _moving_thumb(T: int) -> np.ndarray:
    q = np.repeat(Q0[None, None], T, 0)
    q[:, 0, THUMB_BEND] = np.linspace(0.2, 0.4, T)  # far from the slab
    return q


def test_refine_leaves_a_clip_without_penetration_unchanged():
    T, face_y = 5, 0.018  # below the fingers only: 1.3 mm under the index capsule (inside the dead band)
    track = _slab(face_y, (-0.23, -0.13), T)
    q = _moving_thumb(T)
    assert _signed_distances(q, track).min() > 1e-3
    clip = _clip(track, q, *_index_contact(T, face_y))
    result = refine_clip(clip)
    np.testing.assert_allclose(result.clip.qpos, clip.qpos, atol=1e-6, rtol=0)
    assert result.after.contact_recall[0] == 1.0 and result.solution.converged.all()
    assert result.clip.meta.stages[-1].name == "refine"


def test_refine_and_smooth_keep_joint_and_velocity_limits():
    """A given motion that penetrates and moves a finger faster than its limit: every output within limits."""
    T, fps, face_y = 6, 30.0, 0.020
    track = _slab(face_y, (-0.22, 0.02), T)
    q = _moving_thumb(T)
    q[3:, 0, MID_JOINT1] = 1.2  # jumps by 1.2 rad (limit: 8.63 rad/s / 30 fps = 0.29 rad per frame)
    clip = _clip(track, q, *_index_contact(T, face_y), fps=fps)
    for smooth in (None, SmoothConfig(max_iterations=60)):
        result = refine_clip(clip, smooth=smooth)
        _assert_within_limits(result.clip.qpos, fps)
        assert result.after.penetration_depth.max() < 1e-3 < result.before.penetration_depth.max()


def test_convergence_flag_on_reachable_unreachable_and_capped_targets():
    kin = RobotKinematics([1], np.zeros((1, 3)))
    T = 4
    q = np.repeat(Q0[None, None], T, 0)
    q[:, 0, 7:] = np.linspace(0.1, 0.3, T)[:, None]
    lim = joint_limits("right")
    q = np.clip(q, lim.lower, lim.upper)
    reachable = targets_from_fk(kin.fk(q))
    ik = MinkRetargeter([1], np.zeros((1, 3)), 30.0)
    sol = ik.solve(reachable, q_start=Q0[None])
    assert sol.converged.all() and sol.targets_met.all()
    far = targets_from_fk(kin.fk(q))
    far = type(far)(far.palm_pos + np.array([3.0, 0.0, 0.0]), far.palm_rot, far.tips + np.array([3.0, 0.0, 0.0]))
    sol = MinkRetargeter([1], np.zeros((1, 3)), 30.0).solve(far, q_start=Q0[None])
    assert sol.converged.all() and not sol.targets_met.any()  # stalled on an unreachable target: a stationary point
    assert (sol.iterations[1:] < RetargetConfig().max_iterations).all()
    capped = MinkRetargeter([1], np.zeros((1, 3)), 30.0, RetargetConfig(max_iterations=1, first_frame_iterations=1))
    sol = capped.solve(reachable.frames(0, T), q_start=np.r_[ARM_NEUTRAL + 0.3, np.zeros(12)][None])
    assert not sol.converged[0]  # one step from far away: still moving, not converged


def test_refine_command_writes_a_valid_clip_and_never_its_input(tmp_path, capsys):
    from contrack.cli.main import main
    from contrack.datasets.clip import read_clip, write_clip
    from contrack.datasets.validate import validate_clip_file

    T, face_y = 3, 0.020
    src = write_clip(
        _clip(_slab(face_y, (-0.22, 0.02), T), np.repeat(Q0[None, None], T, 0), *_index_contact(T, face_y)),
        tmp_path / "in.h5",
    )
    assert main(["refine", str(src), "--out", str(src)]) == 1
    assert "--out" in capsys.readouterr().err and read_clip(src).meta is None  # untouched
    out = tmp_path / "out.h5"
    assert main(["refine", str(src), "--out", str(out), "--json"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    import json

    record = json.loads(line)
    assert record["before"]["penetration_mm_max"] > 4.9 and record["after"]["penetration_mm_max"] < 0.3
    assert validate_clip_file(out) == []
    clip = read_clip(out)
    assert clip.meta.stages[-1].name == "refine" and clip.robot["diagnostics/penetration_depth"].shape == (T, 1)
    assert main(["bench", "retarget-quality", str(src), "--no-replay", "--json"]) == 0
    bench = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    row = bench["clips"][0]
    assert row["mode"] == "refine" and row["after"]["penetration_mm_max"] < 0.3 < row["before"]["penetration_mm_max"]
