"""Plausibility checks at the readers (one line, ``retarget --force`` accepts) and clips for robots we have no
model for: they fire on a millimetre-scaled GRAB sequence, bad frame rates, an ARCTIC object in metres, and
pass on the real-layout synthetic data and the release clips."""

from __future__ import annotations

import re
import shutil

import h5py
import numpy as np
import pytest
from _synth_data import arctic_dir, grab_dir, scratch

from contrack.cli.main import main
from contrack.core.safe_pickle import load_npy
from contrack.datasets.arctic import read_arctic
from contrack.datasets.clip import read_clip
from contrack.datasets.grab import load_grab_npz, read_grab
from contrack.datasets.keypoints import read_keypoints, write_keypoints
from contrack.datasets.plausibility import MAX_APART_M, MAX_FROM_ORIGIN_M, check_motion
from contrack.datasets.validate import validate_clip_file

SEQ = "s1/cubesmall_pass_1"


def _cli(capsys, *argv) -> tuple[int, str]:
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    return rc, err


@pytest.fixture()
def grab_variant():
    """Write modified copies of the synthetic hand-over sequence beside it (so its meshes resolve); removed after."""
    made = []

    def make(name: str, edit) -> str:
        data = load_grab_npz(grab_dir() / "grab" / f"{SEQ}.npz")
        edit(data)
        out = grab_dir() / "grab" / "s1" / f"{name}.npz"
        np.savez(out, **{k: np.array(v, dtype=object) if isinstance(v, dict) else v for k, v in data.items()})
        made.append(out)
        return str(out)

    yield make
    for path in made:
        path.unlink(missing_ok=True)


def _millimetres(data: dict) -> None:
    for key in ("lhand", "rhand", "object", "table"):
        data[key]["params"]["transl"] = data[key]["params"]["transl"] * 1000.0


def test_real_layout_synthetic_data_passes():
    """The generators' GRAB / ARCTIC folders and keypoint files pass every check with the defaults."""
    grab = read_grab(SEQ, root=grab_dir(), with_vertices=False)
    arctic = read_arctic("s01/box_use_01", root=arctic_dir(), with_vertices=False)
    for motion in (grab, arctic):
        check_motion(motion, "x")
        wrists = np.stack([h.wrist_position for h in motion.hands])
        assert np.linalg.norm(wrists, axis=-1).max() < MAX_FROM_ORIGIN_M / 2
    path = write_keypoints(scratch() / "kp.npz", grab)
    assert read_keypoints(path).fps == 120.0


def test_release_clip_human_data_passes(release_clips):
    """Hand wrists and objects stored in the release clips (the paper's GRAB / ARCTIC / DexterHand data)."""
    for path in release_clips:
        with h5py.File(path, "r") as f:
            tracks = [f["object_tracks"][k]["translations"][()] for k in f["object_tracks"]]
        gap = max(np.linalg.norm(a - b, axis=-1).max() for a in tracks for b in tracks)
        assert max(np.linalg.norm(t, axis=-1).max() for t in tracks) < MAX_FROM_ORIGIN_M and gap < MAX_APART_M
        assert validate_clip_file(path) == []


def test_millimetre_grab_sequence_is_refused(capsys, tmp_path, grab_variant):
    path = grab_variant("mm_pass_1", _millimetres)
    out = tmp_path / "clip.h5"
    rc, err = _cli(capsys, "retarget", "grab", path, "--frames", "0:3", "--out", out)
    assert rc == 1 and len(err.splitlines()) == 1
    assert err.startswith(f"error: {path}: left hand: 4") and "m from the origin at frame 0" in err
    assert "millimetres read as metres?" in err and "--force accepts it" in err and not out.exists()
    # --force reads it, but the clip would hold arm bases hundreds of metres away: not written either.
    rc, err = _cli(capsys, "retarget", "grab", path, "--frames", "0:3", "--out", out, "--force")
    assert rc == 1 and "not written: the retargeted clip would not be a valid clip" in err.splitlines()[-1]
    assert "base_translation" in err and not out.exists()


def test_hands_far_apart_are_refused_unless_forced(capsys, tmp_path, grab_variant):
    def apart(data):
        data["lhand"]["params"]["transl"] = data["lhand"]["params"]["transl"] + [0.0, 3.5, 0.0]

    path = grab_variant("apart_pass_1", apart)
    out = tmp_path / "clip.h5"
    rc, err = _cli(capsys, "retarget", "grab", path, "--frames", "0:3", "--out", out)
    assert rc == 1 and re.search(
        r"apart_pass_1.npz: left hand / right hand: \d\.\d+ m apart at frame 0 \(expected within 3 m", err
    )
    rc, err = _cli(capsys, "retarget", "grab", path, "--frames", "0:3", "--out", out, "--force")
    assert rc == 0 and validate_clip_file(out) == []


@pytest.mark.parametrize(
    ("framerate", "message", "forceable"),
    [
        (0, r"framerate: 0 Hz \(expected a positive frame rate in Hz\)", False),
        (-120.0, r"framerate: -120 Hz \(expected a positive frame rate in Hz\)", False),
        ("fast", r"framerate: 'fast', not a number \(expected a frame rate in Hz\)", False),
        (np.nan, r"framerate: nan Hz", False),
        (1e-4, r"framerate: 0.0001 Hz \(expected a frame rate in \[0.1, 10000\] Hz", False),
        (0.5, r"framerate: 0.5 Hz \(expected a capture frame rate in \(1, 1000\] Hz; --force accepts it\)", True),
        (5000, r"framerate: 5000 Hz \(expected a capture frame rate in \(1, 1000\] Hz; --force accepts it\)", True),
    ],
)
def test_grab_framerates(capsys, tmp_path, grab_variant, framerate, message, forceable):
    path = grab_variant(
        "rate_" + re.sub(r"\W", "_", str(framerate)) + "_1", lambda d: d.__setitem__("framerate", framerate)
    )
    out = tmp_path / "clip.h5"
    for force in ((), ("--force",)):
        rc, err = _cli(capsys, "retarget", "grab", path, "--frames", "0:3", "--out", out, *force)
        if force and forceable:
            assert (
                rc == 0
                and validate_clip_file(out) == []
                and read_clip(out).frame_rate == pytest.approx(float(framerate))
            )
        else:
            assert rc == 1 and len(err.splitlines()) == 1, err
            assert err.startswith(f"error: {path}: ") and re.search(message, err), err


def test_keypoint_file_checks(capsys, tmp_path):
    motion = read_grab(SEQ, root=grab_dir(), with_vertices=False, frames=(0, 5))
    good = dict(np.load(write_keypoints(tmp_path / "kp.npz", motion)))
    np.savez(tmp_path / "fast.npz", **{**good, "fps": np.array(2000.0)})
    np.savez(
        tmp_path / "mm.npz",
        **{
            **good,
            **{k: v * 1000 for k, v in good.items() if k.startswith(("keypoints_", "wrist_pos_", "object_0_tr"))},
        },
    )
    for name, expected in (("fast", "fps: 2000 Hz"), ("mm", "m from the origin at frame 0")):
        rc, err = _cli(capsys, "retarget", "keypoints", tmp_path / f"{name}.npz", "--out", tmp_path / "o.h5")
        assert rc == 1 and expected in err and "--force accepts it" in err and len(err.splitlines()) == 1
    rc, _ = _cli(capsys, "retarget", "keypoints", tmp_path / "fast.npz", "--out", tmp_path / "o.h5", "--force")
    assert rc == 0 and read_clip(tmp_path / "o.h5").frame_rate == 2000.0


def test_arctic_object_in_metres_is_refused(capsys, tmp_path):
    root = tmp_path / "arctic"
    shutil.copytree(arctic_dir(), root)
    raw = root / "data/arctic_data/data/raw_seqs/s01"
    obj = load_npy(raw / "box_use_01.object.npy")
    obj[:, 4:7] /= 1000.0  # a converted copy already in metres
    np.save(raw / "box_use_01.object.npy", obj)
    out = tmp_path / "clip.h5"
    rc, err = _cli(capsys, "retarget", "arctic", "s01/box_use_01", "--root", root, "--frames", "0:5", "--out", out)
    assert rc == 1 and len(err.splitlines()) == 1
    assert "box_use_01.object.npy: object translation: looks like metres" in err
    assert "(expected millimetres, as ARCTIC stores it; --force accepts it)" in err and not out.exists()
    rc, _ = _cli(
        capsys, "retarget", "arctic", "s01/box_use_01", "--root", root, "--frames", "0:5", "--out", out, "--force"
    )
    assert rc == 0


def _with_urdf_names(src, dst, names):
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        del f["urdf_name"]
        f.create_dataset("urdf_name", data=np.array([n.encode() for n in names]))
    return dst


def test_unknown_urdf_name_is_refused(capsys, tmp_path, release_clips):
    src = next(p for p in release_clips if p.name.startswith("grab-"))  # left, right
    bad = _with_urdf_names(src, tmp_path / "ur5.h5", ["ur5_shadow_left.urdf", "xarm7_xhand_right_hand.urdf"])
    rc, err = _cli(capsys, "inspect", bad)
    assert rc == 1 and f"{bad}: urdf_name[0]: 'ur5_shadow_left.urdf': no model for this robot" in err
    assert "(expected xarm7_xhand_left_hand.urdf or xarm7_xhand_right_hand.urdf (xArm7 + XHAND1))" in err
    for command in ("replay", "contacts"):
        rc, err = _cli(capsys, command, bad)
        assert rc == 1 and "urdf_name[0]" in err and "Traceback" not in err
    swapped = _with_urdf_names(
        src, tmp_path / "swapped.h5", ["xarm7_xhand_right_hand.urdf", "xarm7_xhand_left_hand.urdf"]
    )
    problems = [str(v) for v in validate_clip_file(swapped)]
    assert any("urdf_name[0]: 'xarm7_xhand_right_hand.urdf' is a right arm but is_rhand[0] = 0" in p for p in problems)
