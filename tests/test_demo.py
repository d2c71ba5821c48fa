"""`contrack demo` runs end to end on its built-in data and leaves its outputs in the chosen folder."""

from __future__ import annotations

from contrack.cli.main import main
from contrack.datasets.clip import read_clip
from contrack.datasets.toy import make_toy_clip
from contrack.robot.kinematics import RobotKinematics


def test_toy_clip_is_valid_and_box_follows_palm(tmp_path):
    from contrack.datasets.clip import write_clip

    clip = read_clip(write_clip(make_toy_clip(), tmp_path / "toy.h5"))  # read_clip validates
    fk = RobotKinematics(clip.is_rhand, clip.base_translation).fk(clip.qpos)
    gap = ((clip.objects[0].translations - fk.palm_pos[:, 0]) ** 2).sum(-1) ** 0.5
    assert gap.max() - gap.min() < 1e-5  # rigidly attached


def test_demo_runs(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "demo"), "--updates", "10"]) == 0  # the chain, not the learning
    out = capsys.readouterr().out
    assert "demo finished" in out
    assert (tmp_path / "demo" / "demo_clip.h5").is_file()
