"""Interrupted training resumes by default: SIGINT / SIGTERM / SIGKILL during `contrack train`, then `--resume`,
equal an uninterrupted run; run folders that already hold a run need --resume or --overwrite."""

from __future__ import annotations

import csv
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch
from _cli_checks import one_line_error

from contrack.cli.main import main
from contrack.train.runner import checkpoint_path, load_checkpoint

# The toy env with small networks and one minibatch step per update (about 20 ms), so a run of 80 updates
# is still going when the signals come; the checkpoint interval and timer and the signals are the defaults.
FLAGS = [
    "--env",
    "toy",
    "--envs",
    "4",
    "--steps-per-env",
    "4",
    "--num-epochs",
    "1",
    "--num-minibatches",
    "1",
    "--actor-hidden",
    "32",
    "32",
    "--critic-hidden",
    "32",
    "32",
    "--no-plots",
    "--seed",
    "3",
]
UPDATES = 80
TIMING = {"steps_per_s", "rollout_s", "update_s", "wall_s"}


def _logged_update(run: Path) -> int:
    """The last update in RUN/log.csv (0 when none yet)."""
    try:
        rows = (run / "log.csv").read_text().splitlines()[1:]
    except OSError:
        return 0
    done = [int(r.split(",", 1)[0]) for r in rows if r.split(",", 1)[0].isdigit()]
    return max(done, default=0)


def _wait_for_update(run: Path, update: int, proc: subprocess.Popen | None = None, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while _logged_update(run) < update:
        assert proc is None or proc.poll() is None, f"training ended (rc {proc.returncode}) before update {update}"
        assert time.monotonic() < end, f"no update {update} within {timeout} s"
        time.sleep(0.005)


def _start(argv: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "contrack.cli.main", *argv], stderr=subprocess.PIPE, text=True, env=env
    )


def _resume_argv(stderr: str, signame: str, run: Path) -> list[str]:
    """The one line an interrupted run ends with, checked; the resume command's arguments."""
    line = stderr.strip().splitlines()[-1]
    assert (
        line.startswith(f"interrupted by {signame} at update ")
        and f"of {UPDATES}; checkpoint {checkpoint_path(run)}" in line
    ), line
    command = line.split("; resume with: ", 1)[1]
    assert command == shlex.join(["contrack", "train", "toy", "--out", str(run), "--resume"])
    return shlex.split(command)[1:]


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "log.csv").open(newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(fh)]


@pytest.mark.slow
def test_sigint_sigkill_sigterm_then_resume_equals_uninterrupted(tmp_path, capfd):
    run, ref = tmp_path / "run", tmp_path / "ref"
    argv = ["train", "toy", "--out", str(run), "--updates", str(UPDATES), *FLAGS]

    # SIGINT (Ctrl-C): the update under way is finished and saved, exit 130 with the resume command
    proc = _start(argv)
    _wait_for_update(run, 3, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    resume = _resume_argv(err, "SIGINT", run)
    first = load_checkpoint(checkpoint_path(run))["update"]
    assert 3 <= first < UPDATES and _logged_update(run) == first

    # SIGKILL (no handler can run): the default periodic checkpoint (every 10 updates) is what remains
    proc = _start(resume)
    _wait_for_update(run, 12, proc)
    proc.kill()
    proc.wait(timeout=30)
    killed_at = load_checkpoint(checkpoint_path(run))["update"]
    assert killed_at >= 10 and killed_at % 10 == 0 and _logged_update(run) > killed_at

    # SIGTERM (in this process, from a timer thread): exit 143 with the same one line
    capfd.readouterr()
    stopper = threading.Thread(
        target=lambda: (_wait_for_update(run, killed_at + 3), os.kill(os.getpid(), signal.SIGTERM))
    )
    stopper.start()
    assert main(resume) == 143
    stopper.join()
    assert _resume_argv(capfd.readouterr().err, "SIGTERM", run) == resume
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the trainer put the handlers back

    assert main(resume) == 0
    assert main(["train", "toy", "--out", str(ref), "--updates", str(UPDATES), *FLAGS]) == 0  # uninterrupted
    a, b = load_checkpoint(checkpoint_path(ref)), load_checkpoint(checkpoint_path(run))
    assert a["update"] == b["update"] == UPDATES and a["finished"] and b["finished"]
    for key in a["policy"]:
        assert torch.equal(a["policy"][key], b["policy"][key]), key
    assert (a["library"]["states"] == b["library"]["states"]).all() and a["dual"] == b["dual"]
    assert _rows(run) == _rows(ref)  # the log, timings aside: every update once, the same numbers
    assert not list(run.rglob(".*.tmp*"))  # no leftovers of the write SIGKILL may have cut


def _train(run: Path, *extra: str, updates: int = 2) -> int:
    return main(["train", "toy", "--out", str(run), "--updates", str(updates), *FLAGS, *extra])


def test_a_folder_holding_a_run_needs_resume_or_overwrite(tmp_path, capfd):
    run = tmp_path / "run"
    assert _train(run) == 0
    (run / "notes.txt").write_text("mine")  # the user's own files in the run folder
    (run / "tb" / "my_notes.txt").write_text("mine too")
    old_events = sorted((run / "tb").glob("events.out.tfevents.*"))
    capfd.readouterr()

    assert _train(run) == 1
    one_line_error(capfd, str(run), "already holds a run", "--resume", "--overwrite")
    assert _train(run, "--resume", "--overwrite") == 1
    one_line_error(capfd, "exclude each other")

    assert _train(run, "--overwrite", updates=3) == 0
    assert (run / "notes.txt").read_text() == "mine" and (run / "tb" / "my_notes.txt").read_text() == "mine too"
    events = sorted((run / "tb").glob("events.out.tfevents.*"))
    assert len(events) == 1 and not set(events) & set(old_events)  # the old run's TensorBoard files are gone
    assert [r["update"] for r in _rows(run)] == ["1", "2", "3"]
    assert load_checkpoint(checkpoint_path(run))["update"] == 3


def test_resume_needs_a_checkpoint(tmp_path, capfd):
    run = tmp_path / "run"
    assert _train(run, "--resume") == 1
    one_line_error(capfd, "nothing to resume", "start without --resume")
    assert _train(run) == 0
    checkpoint_path(run).unlink()  # as if killed before its first checkpoint
    capfd.readouterr()
    assert _train(run, "--resume") == 1
    one_line_error(capfd, "nothing to resume", "before its first checkpoint", "--overwrite")
    assert _train(run, "--overwrite") == 0


def test_managed_run_folders_refuse_other_settings(tmp_path):
    """ablate / bench report train into folders they manage: a run there continues only with its own settings."""
    from contrack.core.errors import UserError
    from contrack.train.config import TrainConfig, with_overrides
    from contrack.train.evaluate_run import train_run

    base = {
        ("env", "kind"): "toy",
        ("env", "num_envs"): 4,
        ("ppo", "num_minibatches"): 1,
        ("ppo", "num_epochs"): 1,
        ("ppo", "actor_hidden"): (16,),
        ("ppo", "critic_hidden"): (16,),
        ("run", "plots"): False,
    }
    cfg = with_overrides(TrainConfig(), {**base, ("run", "updates"): 2})
    run = tmp_path / "runs" / "full" / "toy" / "seed0"
    assert train_run("toy", cfg, run).update == 2
    assert train_run("toy", with_overrides(cfg, {("run", "updates"): 3}), run).update == 3  # continued
    with pytest.raises(UserError, match=r"other settings \(--envs 4 in the run, 8 now\).*--overwrite"):
        train_run("toy", with_overrides(cfg, {("env", "num_envs"): 8, ("run", "updates"): 3}), run)
    with pytest.raises(UserError, match="the run has 3, more than 2"):
        train_run("toy", cfg, run)
    assert train_run("toy", with_overrides(cfg, {("env", "num_envs"): 8}), run, overwrite=True).update == 2
    assert [r["update"] for r in _rows(run)] == ["1", "2"]


def test_report_leaves_out_an_unfinished_run(tmp_path):
    from contrack.experiments.report import build_report
    from contrack.train.config import TrainConfig, with_overrides
    from contrack.train.runner import Trainer

    clip = tmp_path / "toy.h5"
    clip.write_bytes(b"")  # the report checks the clip exists; a toy run never reads it
    cfg = with_overrides(
        TrainConfig(),
        {
            ("env", "kind"): "toy",
            ("env", "num_envs"): 4,
            ("ppo", "num_minibatches"): 1,
            ("run", "updates"): 3,
            ("run", "plots"): False,
        },
    )
    run = tmp_path / "results" / "contrack" / "toy"
    trainer = Trainer("toy", cfg, run)
    trainer.train(updates=1)  # interrupted after update 1 of 3
    log: list[str] = []
    report = build_report([clip], ["contrack"], tmp_path / "results", log=log.append)
    assert report.missing == [("contrack", "toy")] and "unfinished (update 1 of 3)" in log[0]
    trainer.train()
    assert build_report([clip], ["contrack"], tmp_path / "results").missing == []


def test_checkpoint_after_minutes_of_wall_time(tmp_path):
    """The wall-clock checkpoint: with K far away, a checkpoint is still written once the minutes have passed."""
    from contrack.train.config import TrainConfig, with_overrides
    from contrack.train.runner import Trainer

    cfg = with_overrides(
        TrainConfig(),
        {
            ("env", "kind"): "toy",
            ("env", "num_envs"): 4,
            ("ppo", "num_minibatches"): 1,
            ("ppo", "num_epochs"): 1,
            ("run", "updates"): 3,
            ("run", "checkpoint_every"): 1000,
            ("run", "checkpoint_minutes"): 1e-9,
            ("run", "plots"): False,
        },
    )
    saved = []
    trainer = Trainer("toy", cfg, tmp_path / "run")
    trainer.train(progress=lambda row: saved.append(load_checkpoint(checkpoint_path(tmp_path / "run"))["update"]))
    assert saved == [1, 2, 3]
    trainer = Trainer("toy", with_overrides(cfg, {("run", "checkpoint_minutes"): 0.0}), tmp_path / "off")
    trainer.train(updates=2, progress=lambda row: saved.append(checkpoint_path(tmp_path / "off").is_file()))
    assert saved[3:] == [False, True]  # only the end of train()
