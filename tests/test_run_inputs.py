"""A run folder is input too: checkpoints load weights-only (a malicious pickle never runs), truncated files and
broken config.json give one line, and a run's clip is checked by content hash (``--clip`` overrides, if it fits)."""

from __future__ import annotations

import dataclasses
import os
import pickle
import shutil

import numpy as np
import pytest
import torch
from _cli_checks import one_line_error

from contrack.cli.main import main
from contrack.datasets.clip import write_clip
from contrack.datasets.toy import make_toy_clip
from contrack.robot.spec import joint_limits
from contrack.train.config import TrainConfig, with_overrides
from contrack.train.runner import Trainer, checkpoint_path

SMALL = {
    ("env", "num_envs"): 2,
    ("ppo", "steps_per_env"): 4,
    ("ppo", "num_epochs"): 1,
    ("ppo", "num_minibatches"): 1,
    ("ppo", "actor_hidden"): (16,),
    ("ppo", "critic_hidden"): (16,),
    ("run", "updates"): 1,
    ("run", "plots"): False,
    ("run", "progress_bar"): False,
}


class _Payload:
    """Unpickling this object runs ``touch MARKER`` (what a hostile file would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.fixture()
def toy_run(tmp_path):
    """A finished one-update run of the toy env (no clip file)."""
    run = tmp_path / "run"
    Trainer("toy", with_overrides(TrainConfig(), {**SMALL, ("env", "kind"): "toy"}), run).train()
    return run


@pytest.mark.parametrize("form", ["torch.save", "raw pickle"])
def test_malicious_checkpoint_is_refused_unrun(toy_run, tmp_path, capfd, form):
    marker = tmp_path / "MARKER"
    evil = {"format": "contrack-train-checkpoint/2", "policy": _Payload(marker)}
    path = checkpoint_path(toy_run)
    if form == "torch.save":
        torch.save(evil, path)
    else:
        path.write_bytes(pickle.dumps(evil, protocol=2))
    capfd.readouterr()
    for argv in (["eval", str(toy_run)], ["train", "toy", "--out", str(toy_run), "--resume", "--env", "toy"]):
        assert main(argv) == 1
        one_line_error(capfd, str(path), "posix.system", "must not contain")
    assert not marker.exists()


def test_truncated_and_foreign_checkpoints_give_one_line(toy_run, capfd):
    path = checkpoint_path(toy_run)
    good = path.read_bytes()
    capfd.readouterr()
    for data, expected in [
        (good[: len(good) // 2], "unreadable checkpoint"),
        (b"", "unreadable checkpoint"),
        (b"not a checkpoint", "unreadable checkpoint"),
    ]:
        path.write_bytes(data)
        assert main(["eval", str(toy_run)]) == 1
        one_line_error(capfd, str(path), expected)
    torch.save({"weights": torch.zeros(3)}, path)  # a torch file, but not ours
    assert main(["eval", str(toy_run)]) == 1
    one_line_error(capfd, str(path), "not a contrack training checkpoint")
    # a checkpoint that pickles numpy arrays (contrack before format 2): refused, not unpickled
    torch.save({"format": "contrack-train-checkpoint/1", "x": np.zeros(3)}, path)
    assert main(["eval", str(toy_run)]) == 1
    one_line_error(capfd, str(path), "must not contain")


def test_run_folder_without_or_with_a_broken_config_json(toy_run, capfd):
    config = toy_run / "config.json"
    text = config.read_text()
    capfd.readouterr()
    for content, expected in [
        (None, "config.json: <file>: missing"),
        ("{broken", "config.json: <file>: unreadable"),
        ('{"clip": "toy", "config": {}}', "config.json: env: missing"),
        (text.replace('"obs_dim"', '"obs_dims"'), "env.obs_dim: missing"),
        (text.replace('"ppo"', '"ppo_settings"'), "config.json: config: "),
    ]:
        config.unlink(missing_ok=True)
        if content is not None:
            config.write_text(content)
        for argv in (["eval", str(toy_run)], ["export-real", str(toy_run), "--out", str(toy_run.parent / "csv")]):
            assert main(argv) == 1
            one_line_error(capfd, expected)
    config.write_text(text)
    assert main(["eval", str(toy_run)]) == 0


def _two_hand_clip(path):
    """The toy clip with a second (left) arm: another number of hands, other observation and action sizes."""
    clip = make_toy_clip(seconds=1.0)
    lim = joint_limits("left")
    two = dataclasses.replace(
        clip,
        qpos=np.concatenate([clip.qpos, np.clip(clip.qpos, lim.lower, lim.upper)], axis=1),
        base_translation=np.array([[0.0, 0.0, 0.0], [0.0, 1.2, 0.0]]),
        is_rhand=np.array([1, 0]),
        fps=np.array([30.0, 30.0]),
        urdf_name=[],
    )
    return write_clip(two, path)


@pytest.mark.slow
def test_changed_clip_is_refused_unless_given_with_clip(tmp_path, capfd, monkeypatch):
    clip = write_clip(make_toy_clip(seconds=1.0), tmp_path / "clip.h5")
    run = tmp_path / "run"
    monkeypatch.chdir(tmp_path)  # trained from here with a relative path: the run records the absolute one
    Trainer("clip.h5", with_overrides(TrainConfig(), SMALL), "run").train()
    meta = (run / "config.json").read_text()
    assert str(clip.resolve()) in meta and '"clip_sha256"' in meta and '"hands": [\n      "right"' in meta
    monkeypatch.chdir(tmp_path.parent)
    assert main(["eval", str(run), "--json"]) == 0

    original = clip.read_bytes()
    write_clip(make_toy_clip(seconds=1.5), clip)  # the same path, another motion
    capfd.readouterr()
    commands = [
        ["eval", str(run)],
        ["export-real", str(run), "--out", str(tmp_path / "csv")],
        ["render", str(run), "--out", str(tmp_path / "v.mp4")],
        ["stream", str(run), "--port", "9"],
        ["train", str(clip), "--out", str(run), "--resume"],
    ]
    for argv in commands:
        assert main(argv) == 1
        one_line_error(capfd, str(run), f"its clip {clip.resolve()} changed since training", "sha256")
    assert not (tmp_path / "csv").exists() and not (tmp_path / "v.mp4").exists()

    # --clip: the user names the clip explicitly (the changed file, or another one that fits the policy)
    assert main(["eval", str(run), "--clip", str(clip), "--json"]) == 0
    assert main(["export-real", str(run), "--clip", str(clip), "--out", str(tmp_path / "csv")]) == 0
    assert (tmp_path / "csv" / "right_arm.csv").is_file()

    # a clip with another number of hands, swapped under the run or given with --clip: one line, no traceback
    two = _two_hand_clip(tmp_path / "two.h5")
    shutil.copy(two, clip)
    capfd.readouterr()
    assert main(["eval", str(run)]) == 1
    one_line_error(capfd, "changed since training")
    for argv in (
        ["eval", str(run), "--clip", str(two)],
        ["export-real", str(run), "--clip", str(two), "--out", str(tmp_path / "c2")],
        ["render", str(run), "--clip", str(two), "--out", str(tmp_path / "v.mp4")],
    ):
        assert main(argv) == 1
        one_line_error(capfd, str(two), "hands right+left", "trained on right")
    assert main(["eval", str(run), "--clip", str(tmp_path / "none.h5")]) == 1
    one_line_error(capfd, "none.h5: --clip: file not found")

    clip.unlink()  # the run's clip is gone
    assert main(["eval", str(run)]) == 1
    one_line_error(capfd, f"its clip {clip.resolve()} is missing", "--clip")
    clip.write_bytes(original)  # back as it was: accepted again
    assert main(["eval", str(run)]) == 0
