"""The retarget command end to end on the synthetic GRAB / ARCTIC data, and its bad-input errors."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from contrack.cli import retarget_cmd
from contrack.core.errors import UserError
from contrack.datasets.clip import read_clip
from contrack.datasets.validate import validate_clip_file
from contrack.retarget.targets import HandTargets, check_targets

pytestmark = pytest.mark.filterwarnings("ignore:Please update your .hppfcl. imports:DeprecationWarning")


def run(*argv: str) -> int:
    """Our own parser with :func:`register` / :func:`register_bench` (the lead adds the module to main)."""
    parser = argparse.ArgumentParser(prog="contrack")
    sub = parser.add_subparsers(dest="command")
    retarget_cmd.register(sub)
    bench = sub.add_parser("bench")
    retarget_cmd.register_bench(bench.add_subparsers(dest="bench"))
    args = parser.parse_args(list(argv))
    return int(args.func(args) or 0)


@pytest.fixture(scope="module")
def synth_grab(tmp_path_factory) -> Path:
    from contrack.datasets.synth_grab import write_grab

    out = tmp_path_factory.mktemp("grab") / "data"
    write_grab(out, scenes=("handover",))
    return out


@pytest.fixture(scope="module")
def grab_clip(synth_grab, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("clip") / "handover.h5"
    seq = synth_grab / "grab" / "s1" / "cubesmall_pass_1.npz"
    assert (
        run(
            "retarget",
            "grab",
            str(seq),
            "--mano-dir",
            str(synth_grab / "mano"),
            "--out",
            str(out),
            "--frames",
            "40:200",
        )
        == 0
    )
    return out


def test_grab_end_to_end_writes_a_valid_clip(grab_clip, capsys):
    assert validate_clip_file(grab_clip) == []
    from contrack.cli.inspect_cmd import register as register_inspect

    parser = argparse.ArgumentParser()
    register_inspect(parser.add_subparsers())
    args = parser.parse_args(["inspect", str(grab_clip)])
    assert args.func(args) == 0
    clip = read_clip(grab_clip)
    T = 160
    assert clip.qpos.shape == (T, 2, 19) and clip.qpos.dtype == np.float32
    assert clip.sides == ["left", "right"] and clip.fps.tolist() == [120.0, 120.0]
    assert clip.meta.source_dataset == "grab" and clip.meta.frame_range == (40, 200)
    assert clip.meta.stages[-1].name == "retarget"
    assert clip.num_objects == 1 and clip.objects[0].translations.shape == (T, 3)
    for h in range(2):
        assert clip.human[f"{h}/keypoints"].shape == (T, 21, 3)
        assert clip.human[f"{h}/vertices"].shape == (T, 778, 3)
        assert clip.human[f"{h}/wrist_quat_xyzw"].shape == (T, 4)
        assert f"{h}/mano/fullpose" in clip.human
    seg = clip.human["vertex_segment"]
    assert seg.shape == (778,) and seg.dtype == np.int8 and seg.min() == -1 and seg.max() == 14
    diag = {k: v for k, v in clip.robot.items() if k.startswith("diagnostics/")}
    assert diag["diagnostics/tip_error"].shape == (T, 2, 5)
    assert diag["diagnostics/penetration_depth"].shape == (T, 2)
    assert clip.robot["joint_names"].shape == (2, 19)
    # the palm follows the human wrist (the synthetic motion is within the robot's speed limits here)
    assert np.median(diag["diagnostics/wrist_position_error"]) < 0.005
    assert np.median(diag["diagnostics/wrist_orientation_error"]) < np.radians(2.0)
    assert np.median(diag["diagnostics/tip_error"]) < 0.015


def test_contacts_stage_reads_the_clip(grab_clip):
    from contrack.contacts.stage import annotate_clip

    out, report = annotate_clip(read_clip(grab_clip))
    assert out.contacts is not None and out.contacts.per_object[0].is_contact.shape == (160, 2, 15)


def test_arctic_and_keypoints_with_placo_and_smooth(tmp_path, capsys):
    from contrack.datasets.arctic import read_arctic
    from contrack.datasets.keypoints import write_keypoints
    from contrack.datasets.synth_arctic import write_arctic

    data = tmp_path / "arctic"
    write_arctic(data)
    seq = next(data.rglob("*.mano.npy"))
    out = tmp_path / "arctic.h5"
    assert run("retarget", "arctic", str(seq), "--out", str(out), "--frames", "0:40", "--solver", "placo") == 0
    clip = read_clip(out)
    assert clip.is_articulated and clip.num_objects == 2 and validate_clip_file(out) == []
    kp = tmp_path / "kp.npz"
    write_keypoints(kp, read_arctic(seq, frames=(0, 40)))
    out2 = tmp_path / "kp.h5"
    capsys.readouterr()
    assert run("retarget", "keypoints", str(kp), "--out", str(out2), "--smooth", "--json") == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["frames"] == 40 and validate_clip_file(out2) == []
    assert read_clip(out2).meta.stages[-1].params["smooth"] is not None


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--frames", "100:900"], "frames: range [100, 900) out of bounds"),
        (["--frames", "abc"], "--frames: 'abc'"),
        (["--set", "tip_cost=nan"], "--set tip_cost=nan: not a valid float ('nan' is not a finite number)"),
        (["--set", "no_such_field=1"], "--set no_such_field: unknown setting"),
        (["--set", "tip_cost=x"], "--set tip_cost=x: not a valid"),
    ],
)
def test_bad_arguments_give_one_clear_error(synth_grab, tmp_path, extra, message):
    seq = synth_grab / "grab" / "s1" / "cubesmall_pass_1.npz"
    with pytest.raises(UserError) as err:
        run(
            "retarget",
            "grab",
            str(seq),
            "--mano-dir",
            str(synth_grab / "mano"),
            "--out",
            str(tmp_path / "x.h5"),
            *extra,
        )
    assert message in str(err.value) and "\n" not in str(err.value)
    assert not (tmp_path / "x.h5").exists()


def test_missing_mano_and_unknown_sequence(synth_grab, tmp_path):
    seq = synth_grab / "grab" / "s1" / "cubesmall_pass_1.npz"
    with pytest.raises(UserError):
        run("retarget", "grab", str(seq), "--mano-dir", str(tmp_path / "nowhere"), "--out", str(tmp_path / "x.h5"))
    with pytest.raises(UserError):
        run("retarget", "grab", str(synth_grab / "grab" / "s1" / "nosuch_1.npz"), "--out", str(tmp_path / "x.h5"))


def test_nan_targets_give_one_clear_error():
    T = 4
    targets = HandTargets(np.zeros((T, 1, 3)), np.tile(np.eye(3), (T, 1, 1, 1)), np.zeros((T, 1, 5, 3)))
    check_targets(targets, 1)
    targets.tips[2, 0, 3, 1] = np.nan
    with pytest.raises(UserError, match=r"tips: NaN/Inf on 1 frames, first frame 2"):
        check_targets(targets, 1, "clip.h5")
    with pytest.raises(UserError, match=r"palm_pos: shape"):
        check_targets(HandTargets(np.zeros((T, 2, 3)), targets.palm_rot, targets.tips), 1)


def test_nan_in_human_keypoints_gives_one_clear_error(synth_grab):
    from contrack.datasets.grab import read_grab
    from contrack.retarget.pipeline import retarget_motion

    motion = read_grab(synth_grab / "grab" / "s1" / "cubesmall_pass_1.npz", mano=synth_grab / "mano", frames=(0, 20))
    motion.hands[1].keypoints[7, 3] = np.nan
    with pytest.raises(UserError, match=r"right hand.*keypoints: NaN/Inf on 1 frames, first frame 7"):
        retarget_motion(motion)


def test_parse_frames():
    assert retarget_cmd.parse_frames("10:20") == (10, 20)
    assert retarget_cmd.parse_frames("10:") == (10, None)
    assert retarget_cmd.parse_frames(":5") == (0, 5)
    assert retarget_cmd.parse_frames(None) is None
