"""GRAB / ARCTIC / keypoint readers: round trips on the synthetic folders and one clear error per bad input."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from _synth_data import arctic_dir, grab_dir
from scipy.spatial.transform import Rotation

from contrack.core.errors import UserError
from contrack.core.safe_pickle import load_npy, save_npy
from contrack.datasets.arctic import read_arctic
from contrack.datasets.grab import load_grab_npz, read_grab
from contrack.datasets.keypoints import read_keypoints, write_keypoints
from contrack.datasets.synth_scenes import GRAB_TABLE_Z, hand_state, scene_handover, scene_lid
from contrack.human.mano import OPENPOSE_FROM_MANO

HANDOVER = "s1/cubesmall_pass_1"


@pytest.fixture(scope="module")
def handover():
    return read_grab(HANDOVER, root=grab_dir())


@pytest.fixture(scope="module")
def handover_scene():
    scene = scene_handover(0)
    return scene, {side: hand_state(sh) for side, sh in scene.hands.items()}


def _quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()


def test_grab_round_trip(handover, handover_scene):
    scene, states = handover_scene
    m = handover
    assert (m.source, m.sequence_id, m.fps, m.frame_range, m.sides) == (
        "grab",
        HANDOVER,
        120.0,
        (0, 360),
        ["left", "right"],
    )
    np.testing.assert_allclose(m.world_offset, [0.0, 0.0, -GRAB_TABLE_Z], atol=1e-12)
    obj, part = m.objects[0], scene.parts[0]
    assert obj.name == "cubesmall"
    # Object pose read back equals what the generator placed (shifted so the table top is z = 0).
    np.testing.assert_allclose(obj.translations, part.p - [0, 0, GRAB_TABLE_Z], atol=1e-12)
    assert _quat_angle(obj.orientations_xyzw, part.R.as_quat()).max() < 1e-9
    np.testing.assert_allclose(obj.vertices, part.vertices, atol=1e-6)  # .ply stores float32
    assert abs(obj.world_vertices(slice(0, 1))[0, :, 2].min()) < 1e-6  # at rest on the table
    assert abs(obj.world_vertices(slice(359, 360))[0, :, 2].min()) < 1e-6
    for hand in m.hands:
        st = states[hand.side]
        np.testing.assert_allclose(hand.vertices, st.vertices - [0, 0, GRAB_TABLE_Z], atol=2e-6)
        np.testing.assert_allclose(hand.wrist_rotation, Rotation.from_rotvec(st.global_orient).as_matrix(), atol=1e-9)
        np.testing.assert_allclose(hand.keypoints[:, 0], hand.wrist_position)
        np.testing.assert_allclose(hand.mano_params["fullpose"], st.fullpose, atol=1e-9)
        assert hand.mano_params["hand_pose"].shape == (360, 24) and bool(hand.mano_params["flat_hand_mean"])
        # The stored parameters reproduce the hand in our frame.
        again = hand.mano_model.forward(
            global_orient=hand.mano_params["global_orient"],
            hand_pose=hand.mano_params["fullpose"],
            transl=hand.mano_params["transl"],
            v_template=hand.mano_params["v_template"],
            flat_hand_mean=True,
        )
        np.testing.assert_allclose(again.vertices, hand.vertices, atol=1e-12)
    labels = m.meta["contact_object_labels"]
    assert labels.shape == (360, len(obj.vertices)) and set(np.unique(labels)) <= {0, *range(21, 56)}
    assert (labels[100] >= 41).any() and not labels[0].any()


def test_grab_transposed_object_rotation(handover):
    raw = load_grab_npz(grab_dir() / "grab" / f"{HANDOVER}.npz")
    go, t = raw["object"]["params"]["global_orient"], raw["object"]["params"]["transl"]
    obj = handover.objects[0]
    for k in (0, 120, 250):
        R = Rotation.from_rotvec(go[k]).as_matrix()
        grab_world = obj.vertices @ R + t[k]  # GRAB: row vectors times R, i.e. R^T v + t
        np.testing.assert_allclose(
            obj.world_vertices(slice(k, k + 1))[0] - handover.world_offset, grab_world, atol=1e-12
        )
    assert np.abs(go[150]).max() > 0.5  # the roll makes the transpose matter


def test_grab_frame_range_and_ground(handover):
    part = read_grab(HANDOVER, root=grab_dir(), frames=(100, 220), with_vertices=False)
    assert part.n_frames == 120 and part.frame_range == (100, 220) and part.hands[0].vertices is None
    np.testing.assert_allclose(part.objects[0].translations, handover.objects[0].translations[100:220], atol=1e-12)
    np.testing.assert_allclose(part.hands[1].keypoints, handover.hands[1].keypoints[100:220], atol=1e-12)
    table = read_grab(grab_dir() / "grab" / f"{HANDOVER}.npz", ground="table", with_vertices=False)
    np.testing.assert_allclose(table.world_offset, handover.world_offset, atol=1e-9)
    raw = read_grab(HANDOVER, root=grab_dir() / "grab", ground="none", with_vertices=False)
    np.testing.assert_allclose(
        raw.objects[0].translations, handover.objects[0].translations + [0, 0, GRAB_TABLE_Z], atol=1e-12
    )


def test_arctic_round_trip():
    scene = scene_lid(0)
    states = {side: hand_state(sh) for side, sh in scene.hands.items()}
    m = read_arctic("s01/box_use_01", root=arctic_dir())
    assert (m.source, m.fps, m.n_frames, m.sides) == ("arctic", 30.0, 120, ["right", "left"])
    assert [o.name for o in m.objects] == ["box_bottom", "box_top"]
    raw = np.load(arctic_dir() / "data/arctic_data/data/raw_seqs/s01/box_use_01.object.npy")
    np.testing.assert_allclose(m.objects[0].translations, raw[:, 4:7] / 1000.0, atol=1e-12)  # mm -> m
    np.testing.assert_allclose(m.articulations[(0, 1)], scene.articulation, atol=1e-12)
    for obj, part in zip(m.objects, scene.parts):
        world = obj.world_vertices()
        ref = np.einsum("tab,vb->tva", part.R.as_matrix(), part.vertices) + part.p[:, None]
        np.testing.assert_allclose(world, ref, atol=1e-6)  # part meshes stored in mm (.obj text)
    # Top = bottom * Rz(-angle) in ARCTIC's canonical frame.
    rel = Rotation.from_quat(m.objects[0].orientations_xyzw).inv() * Rotation.from_quat(m.objects[1].orientations_xyzw)
    np.testing.assert_allclose(rel.as_rotvec(), -m.articulations[(0, 1)][:, None] * [0, 0, 1], atol=1e-9)
    assert abs(m.objects[0].world_vertices(slice(0, 1))[0, :, 2].min()) < 1e-6
    for hand in m.hands:
        np.testing.assert_allclose(hand.vertices, states[hand.side].vertices, atol=1e-9)
        assert hand.mano_params["betas"].shape == (10,) and not bool(hand.mano_params["flat_hand_mean"])
    sub = read_arctic(
        arctic_dir() / "data/arctic_data/data/raw_seqs/s01/box_use_01.mano.npy", frames=(30, 60), with_vertices=False
    )
    np.testing.assert_allclose(sub.hands[0].keypoints, m.hands[0].keypoints[30:60], atol=1e-12)


def test_keypoint_file_round_trip(handover, tmp_path):
    for order in ("mano", "openpose"):
        path = write_keypoints(tmp_path / f"kp_{order}.npz", handover, keypoint_order=order)
        with np.load(path) as raw:
            if order == "openpose":
                np.testing.assert_array_equal(
                    raw["keypoints_right"], handover.hand("right").keypoints[:, list(OPENPOSE_FROM_MANO)]
                )
        back = read_keypoints(path)
        assert back.sides == handover.sides and back.fps == 120.0 and back.sequence_id == HANDOVER
        for a, b in zip(back.hands, handover.hands):
            np.testing.assert_allclose(a.keypoints, b.keypoints)
            np.testing.assert_allclose(a.wrist_rotation, b.wrist_rotation, atol=1e-12)
            assert a.mano_params is None and a.vertices is None
        np.testing.assert_allclose(back.objects[0].translations, handover.objects[0].translations)
    part = read_keypoints(tmp_path / "kp_mano.npz", frames=(10, 20))
    assert part.n_frames == 10


# ---- bad inputs: one clear UserError each ------------------------------------------------------------


def _bad_grab(name: str, edit) -> str:
    """Write a modified copy of the hand-over sequence as grab/s1/<name>.npz; return its id."""
    data = load_grab_npz(grab_dir() / "grab" / f"{HANDOVER}.npz")
    edit(data)
    out = grab_dir() / "grab" / "s1" / f"{name}.npz"
    np.savez(out, **{k: np.array(v, dtype=object) if isinstance(v, dict) else v for k, v in data.items()})
    return f"s1/{name}"


def test_grab_bad_inputs(tmp_path):
    root = grab_dir()
    with pytest.raises(UserError, match=r"sequence: 's1/nope' not found \(expected one of s1/cubesmall"):
        read_grab("s1/nope", root=root)
    with pytest.raises(UserError, match="MANO_LEFT.pkl: MANO model file not found"):
        read_grab(HANDOVER, root=root, mano=tmp_path)
    with pytest.raises(
        UserError, match=r"frames: range \[300, 400\) out of bounds \(expected 0 <= start < end <= 360\)"
    ):
        read_grab(HANDOVER, root=root, frames=(300, 400))

    def wrong_shape(d):
        d["rhand"]["params"]["transl"] = d["rhand"]["params"]["transl"][:, :2]

    with pytest.raises(UserError, match=r"rhand\.params\.transl: shape \(360, 2\) \(expected \(360, 3\)\)"):
        read_grab(_bad_grab("bad_shape", wrong_shape), root=root)

    def nan_pose(d):
        d["lhand"]["params"]["hand_pose"][7, 3] = np.nan

    with pytest.raises(UserError, match=r"lhand\.params\.hand_pose: non-finite value at frame 7"):
        read_grab(_bad_grab("bad_nan", nan_pose), root=root)
    # NaN outside the selected range is fine
    read_grab("s1/bad_nan", root=root, frames=(8, 20), with_vertices=False)

    def no_vtemp(d):
        d["rhand"]["vtemp"] = "tools/subject_meshes/male/nobody_rhand.ply"

    with pytest.raises(UserError, match=r"rhand\.vtemp: file .*nobody_rhand\.ply not found"):
        read_grab(_bad_grab("bad_vtemp", no_vtemp), root=root)


def test_arctic_bad_inputs(tmp_path):
    root = tmp_path / "arctic"
    shutil.copytree(arctic_dir(), root)
    raw = root / "data/arctic_data/data/raw_seqs/s01"
    with pytest.raises(UserError, match=r"sequence: 's01/box_use_09' not found \(expected one of s01/box_use_01\)"):
        read_arctic("s01/box_use_09", root=root)
    with pytest.raises(UserError, match="MANO_RIGHT.pkl: MANO model file not found"):
        read_arctic("s01/box_use_01", root=root, mano=tmp_path / "none")
    with pytest.raises(UserError, match=r"frames: range \[50, 20\) out of bounds"):
        read_arctic("s01/box_use_01", root=root, frames=(50, 20))
    hands = load_npy(raw / "box_use_01.mano.npy").item()
    obj = np.load(raw / "box_use_01.object.npy")
    np.save(raw / "box_use_02.object.npy", obj[:, :6])
    save_npy(raw / "box_use_02.mano.npy", np.array(hands, dtype=object))
    with pytest.raises(UserError, match=r"box_use_02\.object\.npy: object: shape \(120, 6\) \(expected \(T, 7\)"):
        read_arctic("s01/box_use_02", root=root)
    hands["left"]["pose"] = hands["left"]["pose"].copy()
    hands["left"]["pose"][11, 0] = np.nan
    np.save(raw / "box_use_03.object.npy", obj)
    save_npy(raw / "box_use_03.mano.npy", np.array(hands, dtype=object))
    with pytest.raises(UserError, match=r"left\.pose: non-finite value at frame 11"):
        read_arctic("s01/box_use_03", root=root)
    hands["left"]["pose"] = hands["left"]["pose"][:, :44]
    np.save(raw / "box_use_04.object.npy", obj)
    save_npy(raw / "box_use_04.mano.npy", np.array(hands, dtype=object))
    with pytest.raises(UserError, match=r"left\.pose: shape \(120, 44\) \(expected \(120, 45\)\)"):
        read_arctic("s01/box_use_04", root=root)
    (root / "data/body_models/mano/MANO_LEFT.pkl").unlink()
    with pytest.raises(UserError, match="MANO_LEFT.pkl: MANO model file not found"):
        read_arctic("s01/box_use_01", root=root)


def test_keypoint_bad_inputs(handover, tmp_path):
    with pytest.raises(UserError, match="file: not found"):
        read_keypoints(tmp_path / "missing.npz")
    good = dict(np.load(write_keypoints(tmp_path / "kp.npz", handover)))

    def save(name, **changes):
        d = {**good, **changes}
        d = {k: v for k, v in d.items() if v is not None}
        np.savez(tmp_path / name, **d)
        return tmp_path / name

    with pytest.raises(UserError, match=r"keypoints_left: shape \(360, 20, 3\) \(expected \(360, 21, 3\)\)"):
        read_keypoints(save("a.npz", keypoints_left=good["keypoints_left"][:, :20]))
    kp = good["keypoints_right"].copy()
    kp[42, 5, 1] = np.nan
    with pytest.raises(UserError, match="keypoints_right: non-finite value at frame 42"):
        read_keypoints(save("b.npz", keypoints_right=kp))
    with pytest.raises(UserError, match="wrist_quat_xyzw_left: missing"):
        read_keypoints(save("c.npz", wrist_quat_xyzw_left=None))
    with pytest.raises(UserError, match=r"frames: range \[0, 361\) out of bounds"):
        read_keypoints(tmp_path / "kp.npz", frames=(0, 361))
    with pytest.raises(UserError, match="fps: missing"):
        read_keypoints(save("d.npz", fps=None))
