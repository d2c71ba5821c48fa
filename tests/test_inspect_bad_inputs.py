"""`contrack inspect` on broken copies of a release clip: one precise message each, exit code 1,
nothing written next to the input."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import release_clip

from contrack.cli.main import main

SOURCE = "dexterhand-Cuboid_01"  # small: 40 frames, one hand, one object


def _replace(f: h5py.File, key: str, data: np.ndarray) -> None:
    del f[key]
    f.create_dataset(key, data=data)


def _not_hdf5(p: Path) -> None:
    p.write_text("this is not an HDF5 file\n")


def _truncated(p: Path) -> None:
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 3])


def _missing_key(p: Path) -> None:
    with h5py.File(p, "a") as f:
        del f["qpos"]


def _wrong_shape(p: Path) -> None:
    with h5py.File(p, "a") as f:
        _replace(f, "qpos", f["qpos"][()][:, :, :18])


def _wrong_dtype(p: Path) -> None:
    with h5py.File(p, "a") as f:
        _replace(f, "object_tracks/0/faces", f["object_tracks/0/faces"][()].astype(np.float32))


def _non_unit_quat(p: Path) -> None:
    with h5py.File(p, "a") as f:
        q = f["object_tracks/0/orientations_xyzw"][()]
        q[7] *= 1.5
        _replace(f, "object_tracks/0/orientations_xyzw", q)


def _nan_translation(p: Path) -> None:
    with h5py.File(p, "a") as f:
        t = f["object_tracks/0/translations"][()]
        t[5, 1] = np.nan
        _replace(f, "object_tracks/0/translations", t)


def _inf_qpos(p: Path) -> None:
    with h5py.File(p, "a") as f:
        q = f["qpos"][()]
        q[3, 0, 10] = np.inf
        _replace(f, "qpos", q)


def _point_where_no_contact(p: Path) -> None:
    with h5py.File(p, "a") as f:
        flags = f["contacts/0/is_contact"][()]
        points = f["contacts/0/points"][()]
        t, h, s = np.argwhere(flags == 0)[0]
        points[t, h, s] = [0.01, 0.0, 0.0]
        _replace(f, "contacts/0/points", points)


def _nan_where_contact(p: Path) -> None:
    with h5py.File(p, "a") as f:
        flags = f["contacts/0/is_contact"][()]
        points = f["contacts/0/points"][()]
        t, h, s = np.argwhere(flags == 1)[0]
        points[t, h, s] = np.nan
        _replace(f, "contacts/0/points", points)


def _outside_limits(p: Path) -> None:
    with h5py.File(p, "a") as f:
        q = f["qpos"][()]
        q[4, 0, 7 + 4] = 2.5  # left_hand_index_joint1, limit 1.919
        _replace(f, "qpos", q)


def _frame_mismatch(p: Path) -> None:
    with h5py.File(p, "a") as f:
        _replace(f, "object_tracks/0/translations", f["object_tracks/0/translations"][()][:-3])


CASES: list[tuple[str, Callable[[Path], None], list[str]]] = [
    ("not_hdf5", _not_hdf5, ["<file>: not an HDF5 file"]),
    ("truncated", _truncated, ["<file>:", "truncated"]),
    ("missing_key", _missing_key, ["qpos: missing (expected required key)"]),
    ("wrong_shape", _wrong_shape, ["qpos: shape (40, 1, 18) (expected (T, H, 19))"]),
    ("wrong_dtype", _wrong_dtype, ["object_tracks/0/faces: dtype float32 (expected integer indices (uint32))"]),
    (
        "non_unit_quaternion",
        _non_unit_quat,
        ["object_tracks/0/orientations_xyzw: 1 non-unit quaternions, first at frame 7", "expected unit norm"],
    ),
    (
        "nan_translation",
        _nan_translation,
        ["object_tracks/0/translations: 1 non-finite values (NaN/Inf), first at index (5, 1)"],
    ),
    ("inf_qpos", _inf_qpos, ["qpos: 1 non-finite values (NaN/Inf), first at index (3, 0, 10)"]),
    (
        "point_without_contact",
        _point_where_no_contact,
        ["contacts/0/points: 1 points not NaN where is_contact == 0", "expected NaN exactly where is_contact == 0"],
    ),
    ("nan_with_contact", _nan_where_contact, ["contacts/0/points: 1 non-finite points where is_contact == 1"]),
    (
        "outside_joint_limits",
        _outside_limits,
        [
            "qpos[:, 0, 11]: left_hand_index_joint1 (left) outside its limits on 1 frames, first frame 4, worst 2.5000",
            "expected [0.0000, 1.9190] rad",
        ],
    ),
    ("frame_mismatch", _frame_mismatch, ["object_tracks/0/translations: shape (37, 3) (expected (T=40, 3))"]),
]


@pytest.mark.parametrize("name, breaker, expected", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_reported(name, breaker, expected, tmp_path, capsys):
    src = release_clip(SOURCE)
    broken = tmp_path / f"{name}.h5"
    shutil.copy(src, broken)
    breaker(broken)
    before = sorted(p.name for p in tmp_path.iterdir())
    code = main(["inspect", str(broken)])
    err = capsys.readouterr().err
    assert code == 1
    assert err and all(line.startswith(str(broken)) for line in err.splitlines()), err  # every line names the file
    for text in expected:
        assert text in err, f"{text!r} not in:\n{err}"
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written next to the input


def test_stats_rejects_invalid_clip(tmp_path, capsys):
    broken = tmp_path / "broken.h5"
    shutil.copy(release_clip(SOURCE), broken)
    _missing_key(broken)
    assert main(["stats", str(broken)]) == 1
    assert "qpos: missing" in capsys.readouterr().err


def test_inspect_valid_clip(capsys):
    assert main(["inspect", str(release_clip(SOURCE))]) == 0
    out = capsys.readouterr().out
    assert "40 at 20 fps (2.00 s)" in out and "valid     yes" in out
