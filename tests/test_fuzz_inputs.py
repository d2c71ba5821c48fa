"""Fuzzing: seeded random byte flips and truncations of a release clip copy, of a synthetic GRAB ``.npz`` (the
file as written, and its ``.npy`` members re-zipped so the flips get past the zip checksums), of an ARCTIC
``.npy`` and of a keypoint ``.npz`` (about 350 cases) never give a traceback through ``inspect``, ``contacts``,
``retarget`` and ``replay``: every case ends with exit 0, or exit 1 and one ``error:`` line (``inspect``: its
list of violations)."""

from __future__ import annotations

import contextlib
import io
import shutil
import traceback
import zipfile
from pathlib import Path

import numpy as np
import pytest
from _synth_data import arctic_dir, grab_dir

from contrack.cli.main import main

SEQ = "s1/cubesmall_pass_1"


@pytest.fixture(autouse=True)
def _private_hull_cache(monkeypatch, tmp_path):
    """Mutated meshes must not fill the user's hull cache."""
    monkeypatch.setenv("CONTRACK_CACHE", str(tmp_path / "cache"))


def mutate(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """A truncation (1 in 4) or 1 to 8 random byte flips of ``data``."""
    if rng.random() < 0.25:
        n = int(rng.integers(0, len(data)))
        return data[:n], f"truncated to {n} bytes"
    out = bytearray(data)
    positions = rng.integers(0, len(out), size=int(rng.integers(1, 9)))
    for p in positions:
        out[p] ^= int(rng.integers(1, 256))
    return bytes(out), f"bytes {sorted(int(p) for p in positions)} flipped"


def mutate_member(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """The ``.npz`` with one ``.npy`` member mutated (:func:`mutate`), re-zipped with valid checksums."""
    with zipfile.ZipFile(io.BytesIO(data)) as zin:
        members = {info.filename: zin.read(info) for info in zin.infolist()}
    name = sorted(members)[int(rng.integers(0, len(members)))]
    members[name], what = mutate(members[name], rng)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zout:
        for key, content in members.items():
            zout.writestr(key, content)
    return buf.getvalue(), f"{name}: {what}"


class Runner:
    """Runs ``contrack`` commands in-process and records every case that breaks the one-line promise."""

    def __init__(self) -> None:
        self.failures: list[str] = []
        self.exit_codes: dict[str, list[int]] = {}

    def __call__(self, case: str, source: Path, *argv: object) -> int:
        """Run ``contrack argv...`` on the file ``source`` (named in every error line)."""
        args = [str(a) for a in argv]
        out, err = io.StringIO(), io.StringIO()
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                rc = main(args)
        except BaseException:  # noqa: BLE001 - SystemExit included: every escape is a failure
            self.failures.append(f"{case}: {' '.join(args[:2])}: raised\n{traceback.format_exc()[-1500:]}")
            return -1
        self.exit_codes.setdefault(args[0], []).append(rc)
        text = err.getvalue()
        lines = [line for line in text.strip().splitlines() if line.strip()]
        if rc not in (0, 1) or "Traceback" in text:
            self.failures.append(f"{case}: {' '.join(args[:2])}: exit {rc}\n{text[-1500:]}")
        elif rc == 1 and not self._error_lines(args[0], lines, str(source)):
            self.failures.append(f"{case}: {' '.join(args[:2])}: exit 1 without a clean error report\n{text[-1500:]}")
        return rc

    @staticmethod
    def _error_lines(command: str, lines: list[str], source: str) -> bool:
        """One ``error: ...`` line, or (a file failing validation) ``error: SOURCE: ...`` then one line per
        further violation ``SOURCE: ...``; ``inspect``: violation lines, then ``SOURCE: INVALID (...)``."""
        if command == "inspect":
            return bool(lines) and all(x.startswith(source + ": ") for x in lines) and "INVALID" in lines[-1]
        starts = [k for k, x in enumerate(lines) if x.startswith("error: ")]
        return len(starts) == 1 and all(x.startswith(source + ": ") for x in lines[starts[0] + 1 :])

    def check(self, expect_some_valid: bool = True) -> None:
        assert not self.failures, f"{len(self.failures)} cases broke:\n" + "\n".join(self.failures[:5])
        for command, codes in self.exit_codes.items():
            assert set(codes) <= {0, 1}, command
        if expect_some_valid:  # the fuzzing reached past the parsers at least once
            assert any(0 in codes for codes in self.exit_codes.values())


def _clip_commands(run: Runner, case: str, clip: Path) -> None:
    run(case, clip, "inspect", clip)
    run(case, clip, "contacts", clip, "--out", clip.with_suffix(".contacts.h5"))
    run(case, clip, "replay", clip)


def test_fuzz_release_clip(tmp_path, release_clips):
    source = min(release_clips, key=lambda p: p.stat().st_size)  # the smallest: a 40-frame DexterHand clip
    data = source.read_bytes()
    rng = np.random.default_rng(11)
    run = Runner()
    for i in range(110):
        mutated, what = mutate(data, rng)
        clip = tmp_path / f"case{i}.h5"
        clip.write_bytes(mutated)
        _clip_commands(run, f"{source.name} case {i} ({what})", clip)
        clip.unlink()
    run.check()
    assert run.exit_codes["inspect"].count(1) > 50  # most mutations are caught by validation


def _fuzz_grab(tmp_path: Path, mutator, cases: int, seed: int, downstream: int) -> Runner:
    source = grab_dir() / "grab" / f"{SEQ}.npz"
    data = source.read_bytes()
    rng = np.random.default_rng(seed)
    run = Runner()
    followed = 0
    for i in range(cases):
        mutated, what = mutator(data, rng)
        seq = source.parent / f"fuzz{seed}_{i}_pass_1.npz"  # beside the original, so its meshes resolve
        seq.write_bytes(mutated)
        clip = tmp_path / f"case{i}.h5"
        try:
            rc = run(f"{seq.name} ({what})", seq, "retarget", "grab", seq, "--frames", "0:3", "--out", clip)
        finally:
            seq.unlink()
        if rc == 0 and followed < downstream:
            followed += 1
            _clip_commands(run, f"clip retargeted from {seq.name} ({what})", clip)
    return run


def test_fuzz_grab_npz_file(tmp_path):
    run = _fuzz_grab(tmp_path, mutate, cases=40, seed=3, downstream=5)
    run.check(expect_some_valid=False)  # the zip checksums catch nearly every flip


def test_fuzz_grab_npz_members(tmp_path):
    run = _fuzz_grab(tmp_path, mutate_member, cases=90, seed=5, downstream=12)
    run.check()
    assert run.exit_codes["retarget"].count(1) > 30


def test_fuzz_arctic_npy(tmp_path):
    root = tmp_path / "arctic"
    shutil.copytree(arctic_dir(), root)
    raw = root / "data/arctic_data/data/raw_seqs/s01"
    rng = np.random.default_rng(7)
    run = Runner()
    for part, cases in (("mano", 30), ("object", 15)):
        target = raw / f"box_use_01.{part}.npy"
        data = target.read_bytes()
        for i in range(cases):
            mutated, what = mutate(data, rng)
            target.write_bytes(mutated)
            run(
                f"{target.name} case {i} ({what})",
                target,
                "retarget",
                "arctic",
                raw / "box_use_01.mano.npy",
                "--frames",
                "0:3",
                "--out",
                tmp_path / "clip.h5",
            )
        target.write_bytes(data)
    run.check()


def test_fuzz_keypoint_npz(tmp_path):
    from contrack.datasets.grab import read_grab
    from contrack.datasets.keypoints import write_keypoints

    motion = read_grab(SEQ, root=grab_dir(), with_vertices=False, frames=(0, 4))
    data = write_keypoints(tmp_path / "kp.npz", motion).read_bytes()
    rng = np.random.default_rng(13)
    run = Runner()
    for i in range(60):
        mutated, what = (mutate if i % 4 == 0 else mutate_member)(data, rng)
        path = tmp_path / f"case{i}.npz"
        path.write_bytes(mutated)
        run(f"keypoints case {i} ({what})", path, "retarget", "keypoints", path, "--out", tmp_path / "clip.h5")
    run.check()


def test_coacd_abort_is_one_error(tmp_path):
    """A fuzz finding: coacd aborts the process (a C++ assertion) on a collapsed mesh; it now runs in a child."""
    from contrack.core.errors import UserError
    from contrack.datasets.hulls import HullConfig, decompose

    faces = np.array(
        [
            [0, 6, 4],
            [0, 2, 6],
            [1, 7, 3],
            [1, 5, 7],
            [0, 5, 1],
            [0, 4, 5],
            [2, 7, 6],
            [2, 3, 7],
            [0, 3, 2],
            [0, 1, 3],
            [4, 7, 5],
            [4, 6, 7],
        ]
    )
    with pytest.raises(
        UserError,
        match=r"object mesh \(8 vertices, 12 faces\): the convex decomposition \(coacd\) failed \(killed by signal",
    ):
        decompose(np.zeros((8, 3)), faces, HullConfig())
