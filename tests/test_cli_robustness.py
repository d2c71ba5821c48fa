"""Command-line robustness: no input is overwritten, bad flags and outputs are one line with exit code 1,
every bad file is reported, output files get the usual mode, a dropped stream connection ends cleanly.

Every command is run through ``contrack.cli.main.main`` with stderr captured; none may print a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import threading
from pathlib import Path

import pytest

from contrack.cli.main import build_parser, main, parse_args
from contrack.core.argtypes import finite_float
from contrack.core.atomic import write_text_atomic
from contrack.datasets.clip import write_clip
from contrack.datasets.toy import make_toy_clip


@pytest.fixture()
def toy_clip(tmp_path) -> Path:
    return write_clip(make_toy_clip(seconds=2.0, fps=30.0), tmp_path / "toy.h5")


def _one_line_error(capsys, *needles: str) -> str:
    """The captured stderr: exactly one line, no traceback, containing every needle."""
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# ---- --out = an input ---------------------------------------------------------------------------------


def test_retarget_refuses_out_equal_to_the_sequence_directly_and_via_symlinks(tmp_path, capsys):
    from _synth_data import grab_dir

    seq = tmp_path / "cubesmall_pass_1.npz"
    shutil.copy(grab_dir() / "grab" / "s1" / "cubesmall_pass_1.npz", seq)
    before = seq.read_bytes()
    link = tmp_path / "link.npz"
    link.symlink_to(seq)
    mano = str(grab_dir() / "mano")
    for given, out in ((seq, seq), (seq, link), (link, seq)):
        assert main(["retarget", "grab", str(given), "--mano-dir", mano, "--out", str(out)]) == 1
        _one_line_error(capsys, "--out: is the input")
        assert seq.read_bytes() == before and link.is_symlink()
    # a MANO model file is an input too
    model = grab_dir() / "mano" / "MANO_RIGHT.pkl"
    model_bytes = model.read_bytes()
    assert main(["retarget", "grab", str(seq), "--mano-dir", mano, "--out", str(model)]) == 1
    _one_line_error(capsys, "is the input")
    assert model.read_bytes() == model_bytes


@pytest.mark.parametrize(
    "argv",
    [
        ["spider", "{clip}", "--out", "{out}"],
        ["render", "{clip}", "--out", "{out}"],
        ["export-real", "{clip}", "--out", "{out}"],
        ["train", "{clip}", "--out", "{out}", "--updates", "1"],
        ["ablate", "{clip}", "--out", "{out}", "--updates", "1"],
    ],
    ids=lambda a: a[0],
)
def test_commands_refuse_out_equal_to_their_input(toy_clip, tmp_path, capsys, argv):
    before = toy_clip.read_bytes()
    link = tmp_path / "same.h5"
    link.symlink_to(toy_clip)
    hard = tmp_path / "hard.h5"
    os.link(toy_clip, hard)
    for out in (toy_clip, link, hard):
        assert main([a.format(clip=toy_clip, out=out) for a in argv]) == 1
        _one_line_error(capsys, "--out: is the input")
        assert toy_clip.read_bytes() == before


def test_run_folders_must_not_hold_their_clip(toy_clip, capsys):
    assert main(["train", str(toy_clip), "--out", str(toy_clip.parent), "--updates", "1"]) == 1
    _one_line_error(capsys, "--out: holds the input")


def test_report_results_files_are_not_inputs(toy_clip, tmp_path, capsys):
    clip = tmp_path / "report.json"
    shutil.copy(toy_clip, clip)
    assert main(["bench", "report", str(clip), "--results", str(tmp_path), "--methods", "replay"]) == 1
    _one_line_error(capsys, "--results: is the input")


def test_contacts_in_place_is_allowed_but_not_a_folder(toy_clip, tmp_path, capsys):
    assert main(["contacts", str(toy_clip), "--out", str(tmp_path), "--json"]) == 1
    _one_line_error(capsys, "--out: is a folder")


# ---- unwritable, folder, existing targets -------------------------------------------------------------


def test_export_out_existing_file_or_under_a_file(toy_clip, tmp_path, capsys):
    existing = tmp_path / "notes.txt"
    existing.write_text("keep me\n")
    assert main(["export-real", str(toy_clip), "--out", str(existing)]) == 1
    _one_line_error(capsys, "--out: exists and is not a folder")
    assert existing.read_text() == "keep me\n"
    assert main(["export-real", str(toy_clip), "--out", str(existing / "csv")]) == 1
    _one_line_error(capsys, "is not a folder")


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root may write anywhere")
def test_export_and_spider_out_unwritable(toy_clip, tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert main(["export-real", str(toy_clip), "--out", str(locked / "csv")]) == 1
        _one_line_error(capsys, "is not writable")
        assert main(["spider", str(toy_clip), "--out", str(locked / "t.h5")]) == 1
        _one_line_error(capsys, "is not writable")
    finally:
        locked.chmod(0o700)


def test_file_outputs_that_are_folders(toy_clip, tmp_path, capsys):
    for argv in (["spider", str(toy_clip)], ["render", str(toy_clip)], ["contacts", str(toy_clip)]):
        assert main([*argv, "--out", str(tmp_path)]) == 1
        _one_line_error(capsys, "--out: is a folder")


# ---- flags: finite floats, ports, the subcommand's name in errors --------------------------------------


def _parsers(parser: argparse.ArgumentParser):
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):  # aliases map to the same parser
                yield from _parsers(sub)


def _float_flags():
    for parser in _parsers(build_parser()):
        for action in parser._actions:
            if action.option_strings and getattr(action.type, "__name__", "") == "finite_float":
                yield parser.prog.split()[1:], action.option_strings[0]


def test_no_flag_takes_a_plain_float():
    plain = [(p.prog, a.option_strings) for p in _parsers(build_parser()) for a in p._actions if a.type is float]
    assert plain == []
    flags = list(_float_flags())
    names = {flag for _, flag in flags}
    assert {"--learning-rate", "--base-y", "--period", "--slowdown", "--threshold", "--fps", "--init-std"} <= names
    assert len(flags) > 40  # train and ablate generate one per float config field


def test_every_float_flag_refuses_nan_and_inf_in_one_line(capsys):
    parser = build_parser()
    for command, flag in _float_flags():
        for bad in ("nan", "inf", "-inf"):
            with pytest.raises(SystemExit) as exit_:
                parse_args(parser, [*command, f"{flag}={bad}"])
            assert exit_.value.code == 1
            line = _one_line_error(
                capsys, f"contrack {' '.join(command)}: error: argument {flag}", "not a finite number"
            )
            assert f"see 'contrack {' '.join(command)} --help'" in line


@pytest.mark.parametrize(
    "argv, needle",
    [
        (
            ["train", "{clip}", "--out", "{tmp}/run", "--learning-rate", "nan"],
            "contrack train: error: argument --learning-rate",
        ),
        (
            ["retarget", "keypoints", "{clip}", "--out", "{tmp}/x.h5", "--base-y", "nan"],
            "contrack retarget keypoints: error: argument --base-y",
        ),
        (
            ["export-real", "{clip}", "--out", "{tmp}/csv", "--period", "nan"],
            "contrack export-real: error: argument --period",
        ),
        (["export-real", "{clip}", "--out", "{tmp}/csv", "--period", "0"], "--period: 0 (expected a number > 0)"),
        (["stream", "{clip}", "--port", "0"], "argument --port: 0 (expected a port number 1-65535)"),
        (["stream", "{clip}", "--port", "70000"], "argument --port: 70000 (expected a port number 1-65535)"),
        (["stream", "{clip}", "--port", "http"], "argument --port: 'http' is not a port number"),
        (
            ["train", "{clip}", "--out", "{tmp}/run", "--bogus"],
            "contrack train: error: unrecognized arguments: --bogus",
        ),
        (["bench", "sim", "{clip}", "--bogus"], "contrack bench sim: error: unrecognized arguments: --bogus"),
        (["bench", "X"], "contrack bench: error: argument BENCH: invalid choice: 'X'"),
        (["retarget", "grab"], "contrack retarget grab: error: the following arguments are required"),
    ],
)
def test_flag_errors_name_the_subcommand(toy_clip, tmp_path, capsys, argv, needle):
    assert main([a.format(clip=toy_clip, tmp=tmp_path) for a in argv]) == 1
    _one_line_error(capsys, needle)
    assert not (tmp_path / "run").exists() and not (tmp_path / "csv").exists()


def test_finite_float_type():
    assert finite_float("1e-3") == 1e-3
    for bad in ("nan", "NaN", "inf", "-Infinity", "x", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            finite_float(bad)


# ---- stats / inspect: every bad file -------------------------------------------------------------------


def test_stats_and_inspect_report_every_bad_file(toy_clip, tmp_path, capsys):
    text = tmp_path / "notes.h5"
    text.write_text("not a clip\n")
    missing = tmp_path / "missing.h5"
    files = [str(text), str(toy_clip), str(missing)]
    for command in ("stats", "inspect"):
        assert main([command, *files]) == 1
        captured = capsys.readouterr()
        assert "Traceback" not in captured.err
        assert f"{text}: <file>: not an HDF5 file" in captured.err
        assert f"{missing}: <file>: does not exist" in captured.err
        assert "2 of 3 clips are invalid" in captured.err
        assert "toy" in captured.out  # the valid clip is still summarised
    assert main(["inspect", "--json", *files]) == 1
    payload = json.loads(capsys.readouterr().out)
    assert [p["valid"] for p in payload] == [False, True, False]
    assert payload[0]["problems"] == [f"{text}: <file>: not an HDF5 file (expected an HDF5 clip file (.h5))"]
    assert main(["inspect", "--json", str(toy_clip)]) == 0
    assert json.loads(capsys.readouterr().out)["valid"] is True  # one clip: one object, as before


# ---- file modes ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o027, 0o640)])
def test_outputs_get_the_usual_file_mode(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        clip = write_clip(make_toy_clip(seconds=1.0, fps=30.0), tmp_path / "toy.h5")
        text = write_text_atomic(tmp_path / "a" / "b.json", "{}\n")
        assert main(["export-real", str(clip), "--out", str(tmp_path / "csv")]) == 0
    finally:
        os.umask(old)
    outputs = [clip, text, *sorted((tmp_path / "csv").iterdir())]
    assert len(outputs) == 4  # the toy clip has one (right) arm
    assert {p.name: oct(p.stat().st_mode & 0o777) for p in outputs} == {p.name: oct(mode) for p in outputs}


# ---- stream: dropped connections -----------------------------------------------------------------------


def _controller(drop_after: int, accept_again: bool):
    """A listening controller: reads ``drop_after`` lines on the first connection and closes it; with
    ``accept_again`` it then reads a second connection to the end. Returns (port, thread, received)."""
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(2)
    received: list[list[str]] = []

    def serve():
        with server:
            conn, _ = server.accept()
            with conn, conn.makefile("r") as f:
                received.append([f.readline().rstrip("\n") for _ in range(drop_after)])
            if accept_again:
                conn, _ = server.accept()
                with conn, conn.makefile("r") as f:
                    received.append([line.rstrip("\n") for line in f])

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return server.getsockname()[1], thread, received


def test_stream_dropped_connection_is_one_line(toy_clip, capsys):
    port, thread, received = _controller(drop_after=3, accept_again=False)
    assert main(["stream", str(toy_clip), "--port", str(port), "--period", "0.1"]) == 1
    thread.join(timeout=10)
    line = _one_line_error(capsys, f"stream: the connection to 127.0.0.1:{port} was lost", "of 20 rows", "last t = ")
    assert "--reconnect" in line
    assert json.loads(received[0][0])["rows"] == 20 and len(received[0]) == 3


def test_stream_reconnects_and_resumes(toy_clip, capsys):
    port, thread, received = _controller(drop_after=3, accept_again=True)
    argv = ["stream", str(toy_clip), "--port", str(port), "--period", "0.1", "--reconnect", "--reconnect-wait", "10"]
    assert main(argv) == 0
    thread.join(timeout=10)
    err = capsys.readouterr().err
    assert "Traceback" not in err and "was lost" in err and "resuming at row" in err
    first, second = received
    header = json.loads(second[0])
    resume = header["resume_from"]
    assert json.loads(first[0]).get("resume_from") is None and 1 <= resume <= 2
    ks = [json.loads(line)["k"] for line in first[1:]] + [json.loads(line)["k"] for line in second[1:-1]]
    assert sorted(set(ks)) == list(range(20))  # nothing lost: the resumed stream repeats the last row sent
    assert [json.loads(line)["k"] for line in second[1:-1]] == list(range(resume, 20))
    assert json.loads(second[-1]) == {"end": True, "rows": 20}


def test_unwritable_folder_is_one_line_even_as_root(toy_clip, tmp_path, capsys, monkeypatch):
    """The permission check itself (root passes ``os.access``, so the refusal is simulated here)."""
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p) == tmp_path else real_access(p, mode))
    assert main(["export-real", str(toy_clip), "--out", str(tmp_path / "csv")]) == 1
    _one_line_error(capsys, f"--out: folder {tmp_path} is not writable")
    assert not (tmp_path / "csv").exists()


def test_a_closed_pipe_ends_quietly(toy_clip):
    """``contrack stats CLIP | head``: the reader has gone away; no traceback, exit 141 (SIGPIPE's code)."""
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "contrack.cli.main", "stats", str(toy_clip)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    proc.stdout.close()  # no reader: the first write fails with EPIPE
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 141
    assert "Traceback" not in err and "Exception ignored" not in err, err
