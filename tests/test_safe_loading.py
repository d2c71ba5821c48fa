"""No code runs from data files: malicious pickles in MANO ``.pkl``, GRAB ``.npz`` and ARCTIC ``.npy`` are refused
before any of it runs; real-layout files (numpy 1 / Python 2 MANO pickles with chumpy and scipy) still load;
files that are not what their name says give one line."""

from __future__ import annotations

import os
import pickle
import re
import shlex
import shutil
import sys
import types
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from _synth_data import arctic_dir, grab_dir

from contrack.cli.main import main
from contrack.core import safe_pickle
from contrack.core.errors import UserError
from contrack.core.safe_pickle import load_npy, load_npz, loads, pickle_globals
from contrack.datasets.grab import load_grab_npz
from contrack.human.mano import load_mano, mano_forward
from contrack.human.synthetic_mano import generate_mano_dicts, synthetic_mano, write_mano_model
from contrack.train import checkpoint
from contrack.train.checkpoint import checkpoint_global_allowed

SEQ = "s1/cubesmall_pass_1"
ARCTIC_RAW = "data/arctic_data/data/raw_seqs/s01"


class _Payload:
    """Unpickles to ``os.system("touch MARKER")``: the classic pickle exploit."""

    def __init__(self, marker):
        self.command = f"touch {shlex.quote(str(marker))}"

    def __reduce__(self):
        return (os.system, (self.command,))


def _cli(capsys, *argv) -> tuple[int, str]:
    rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


REFUSED = r": pickle refers to posix\.system, which a data file must not contain$"


def test_payload_is_live(tmp_path):
    """The exploit really runs under a plain ``pickle.loads`` (so the refusals below prove something)."""
    marker = tmp_path / "ran"
    pickle.loads(pickle.dumps(_Payload(marker)))
    assert marker.exists()


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_restricted_unpickler_refuses_every_protocol(tmp_path, protocol):
    marker = tmp_path / "ran"
    data = pickle.dumps({"v_template": np.zeros(3), "evil": _Payload(marker)}, protocol=protocol)
    assert ("posix", "system") in pickle_globals(data)
    with pytest.raises(UserError, match=r"^model\.pkl" + REFUSED):
        loads(data, "model.pkl")
    assert not marker.exists()


def test_global_built_at_load_time_is_refused(tmp_path):
    """``STACK_GLOBAL`` whose module string comes from a memo slot the scan cannot attribute: refused."""

    def unicode(b: bytes) -> bytes:
        return b"\x8c" + bytes([len(b)]) + b

    def crafted(marker) -> bytes:
        # push 'posix', push 'x', POP: the top is 'posix' (the scan only knows "something"); memoize it, POP,
        # recall it from the memo and name 'system' from it, then call it.
        return (
            b"\x80\x04"
            + unicode(b"posix")
            + unicode(b"x")
            + b"0"
            + b"\x94"
            + b"0"
            + b"h\x00"
            + unicode(b"system")
            + b"\x93"
            + unicode(f"touch {shlex.quote(str(marker))}".encode())
            + b"\x85R."
        )

    control = tmp_path / "control"
    pickle.loads(crafted(control))  # live under the plain unpickler
    assert control.exists()
    marker = tmp_path / "ran"
    with pytest.raises(
        UserError, match="pickle refers to a global named at load time, which a data file must not contain"
    ):
        loads(crafted(marker), "x.pkl")
    assert not marker.exists()


def test_malicious_mano_pickle_refused_through_retarget(capsys, tmp_path):
    marker = tmp_path / "ran"
    mano = tmp_path / "mano"
    write_mano_model(mano)
    evil = {**generate_mano_dicts(0)["left"], "hands_extra": _Payload(marker)}
    (mano / "MANO_LEFT.pkl").write_bytes(pickle.dumps(evil, protocol=2))
    out = tmp_path / "clip.h5"
    rc, err = _cli(
        capsys, "retarget", "grab", SEQ, "--root", grab_dir(), "--mano-dir", mano, "--frames", "0:3", "--out", out
    )
    assert rc == 1
    assert re.search(re.escape(str(mano / "MANO_LEFT.pkl")) + REFUSED, _one_error_line(err))
    assert not marker.exists() and not out.exists()


def test_malicious_grab_npz_refused_through_retarget(capsys, tmp_path):
    marker = tmp_path / "ran"
    data = load_grab_npz(grab_dir() / "grab" / f"{SEQ}.npz")
    data["rhand"]["params"]["evil"] = _Payload(marker)
    evil = tmp_path / "evil.npz"
    np.savez(evil, **{k: np.array(v, dtype=object) if isinstance(v, dict) else v for k, v in data.items()})
    assert b"posix" in zipfile.ZipFile(evil).read("rhand.npy")
    out = tmp_path / "clip.h5"
    rc, err = _cli(capsys, "retarget", "grab", evil, "--out", out)
    assert rc == 1 and re.search(re.escape(str(evil)) + REFUSED, _one_error_line(err))
    assert not marker.exists() and not out.exists()


@pytest.mark.parametrize("which", ["mano", "object"])
def test_malicious_arctic_npy_refused_through_retarget(capsys, tmp_path, which):
    marker = tmp_path / "ran"
    raw = arctic_dir() / ARCTIC_RAW
    seq = tmp_path / "s01"
    seq.mkdir()
    for part in ("mano", "object"):
        shutil.copy(raw / f"box_use_01.{part}.npy", seq / f"box_use_01.{part}.npy")
    if which == "mano":
        hands = load_npy(raw / "box_use_01.mano.npy").item()
        hands["right"]["evil"] = _Payload(marker)
        np.save(seq / "box_use_01.mano.npy", np.array(hands, dtype=object), allow_pickle=True)
    else:
        np.save(seq / "box_use_01.object.npy", np.array([_Payload(marker)], dtype=object), allow_pickle=True)
    out = tmp_path / "clip.h5"
    rc, err = _cli(
        capsys,
        "retarget",
        "arctic",
        seq / "box_use_01.mano.npy",
        "--mano-dir",
        arctic_dir() / "data/body_models/mano",
        "--out",
        out,
    )
    assert rc == 1 and re.search(re.escape(str(seq / f"box_use_01.{which}.npy")) + REFUSED, _one_error_line(err))
    assert not marker.exists() and not out.exists()


# ---- what real files hold still loads ----------------------------------------------------------------


class _FakeCh:
    """Pickles like chumpy's ``Ch``: its state is the attribute dict (array ``x``, a set, bookkeeping)."""

    def __init__(self, x):
        self.x = np.asarray(x)
        self._dirty_vars = {"x"}
        self._itr = None

    def __getstate__(self):
        return dict(self.__dict__)


class _FakeSelect(_FakeCh):
    """A chumpy class from another module (``chumpy.reordering``)."""


@pytest.mark.parametrize("protocol", [0, 2])
def test_python2_era_mano_pickle_loads(tmp_path, monkeypatch, protocol):
    """A MANO file as written by Python 2 / numpy 1 / old scipy with chumpy: ``numpy.core.multiarray``,
    ``scipy.sparse.csc``, ``chumpy.ch.Ch``, ``chumpy.reordering``, ``copy_reg`` and ``__builtin__`` names."""
    data = generate_mano_dicts(0)["right"]
    fake = {name: types.ModuleType(name) for name in ("chumpy", "chumpy.ch", "chumpy.reordering")}
    for cls, module, name in ((_FakeCh, "chumpy.ch", "Ch"), (_FakeSelect, "chumpy.reordering", "Select")):
        cls.__module__, cls.__qualname__, cls.__name__ = module, name, name
        setattr(fake[module], name, cls)
    for name, module in fake.items():
        monkeypatch.setitem(sys.modules, name, module)
    old = {
        **data,
        "bs_style": b"lbs",
        "shapedirs": _FakeCh(data["shapedirs"]),
        "v_template": _FakeSelect(data["v_template"]),
    }
    raw = pickle.dumps(old, protocol=protocol)  # fix_imports: builtins -> __builtin__, copyreg -> copy_reg
    raw = raw.replace(b"numpy._core.multiarray", b"numpy.core.multiarray").replace(
        b"scipy.sparse._csc", b"scipy.sparse.csc"
    )
    names = {f"{m}.{n}" for m, n in pickle_globals(raw)}
    assert {
        "numpy.core.multiarray._reconstruct",
        "scipy.sparse.csc.csc_matrix",
        "chumpy.ch.Ch",
        "chumpy.reordering.Select",
        "__builtin__.set",
    } <= names
    if protocol == 0:
        assert {"copy_reg._reconstructor", "__builtin__.object"} <= names
    for name in fake:
        monkeypatch.setitem(sys.modules, name, None)  # chumpy not importable while loading
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(raw)
    model = load_mano(path)
    ref = synthetic_mano("right")
    np.testing.assert_array_equal(model.shapedirs, ref.shapedirs)
    np.testing.assert_array_equal(model.v_template, ref.v_template)
    np.testing.assert_array_equal(model.J_regressor, ref.J_regressor)
    out = mano_forward(model, hand_pose=np.ones((1, 6)), flat_hand_mean=False)
    np.testing.assert_allclose(
        out.vertices, mano_forward(ref, hand_pose=np.ones((1, 6)), flat_hand_mean=False).vertices, atol=1e-12
    )


def test_npy_npz_reader_round_trips_what_numpy_writes(tmp_path):
    """What ``np.savez`` writes comes back equal, dtype and shape included (compared with the arrays written,
    not with numpy's own pickle-allowing reader)."""
    arrays = {
        "f": np.asfortranarray(np.arange(12.0).reshape(3, 4)),
        "s": np.array("text"),
        "i": np.arange(5, dtype=">i4"),
        "rec": np.zeros(3, dtype=[("a", "<f4"), ("b", "<i2", (2,))]),
        "empty": np.zeros((0, 3)),
        "obj": np.array({"k": np.arange(3), "n": np.float64(2.5), "b": b"\x00\xff", "set": {1, 2}}, dtype=object),
    }
    np.savez(tmp_path / "a.npz", **arrays)
    ours = load_npz(tmp_path / "a.npz")
    assert sorted(ours) == sorted(arrays)
    for key, ref in arrays.items():
        if key == "obj":
            a, b = ours[key].item(), ref.item()
            assert a.keys() == b.keys() and a["set"] == b["set"] and a["b"] == b["b"] and a["n"] == b["n"]
            np.testing.assert_array_equal(a["k"], b["k"])
        else:
            assert ours[key].dtype == ref.dtype and ours[key].shape == ref.shape
            np.testing.assert_array_equal(ours[key], ref)
    np.save(tmp_path / "f.npy", arrays["f"])
    np.testing.assert_array_equal(load_npy(tmp_path / "f.npy"), arrays["f"])
    assert load_npy(tmp_path / "f.npy").flags.writeable
    with pytest.raises(UserError, match=r"obj: holds pickled Python objects \(an object array\)"):
        load_npz(tmp_path / "a.npz", allow_objects=False)


# ---- files that are not what their name says ---------------------------------------------------------


@pytest.fixture()
def impostors(tmp_path, release_clips):
    text = tmp_path / "text"
    text.write_text("frame,x,y\n0,1,2\n")
    empty = tmp_path / "empty"
    empty.write_bytes(b"")
    return {"a text file": text, "an HDF5 file": release_clips[0], "an empty file": empty}


@pytest.mark.parametrize("command", ["grab", "keypoints", "arctic", "mano"])
def test_wrong_content_gives_one_line(capsys, tmp_path, impostors, command):
    for what, src in impostors.items():
        folder = tmp_path / f"{command}_{src.name}"
        folder.mkdir()
        if command == "arctic":
            target = folder / "box_use_01.mano.npy"
            shutil.copy(arctic_dir() / ARCTIC_RAW / "box_use_01.object.npy", folder / "box_use_01.object.npy")
            argv = ["retarget", "arctic", target, "--mano-dir", arctic_dir() / "data/body_models/mano"]
        elif command == "mano":
            write_mano_model(folder)
            target = folder / "MANO_LEFT.pkl"
            argv = ["retarget", "grab", SEQ, "--root", grab_dir(), "--mano-dir", folder, "--frames", "0:3"]
        else:
            target = folder / "seq.npz"
            argv = ["retarget", command, target]
        shutil.copy(src, target)
        rc, err = _cli(capsys, *argv, "--out", folder / "out.h5")
        line = _one_error_line(err)
        assert rc == 1 and line.startswith(f"error: {target}: file: {what}, not a"), line
        assert not (folder / "out.h5").exists()


def test_hdf5_clip_check_is_not_fooled_by_a_zip(tmp_path, capsys):
    """The reverse: an ``.npz`` given where a clip is expected is one line too."""
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    rc, err = _cli(capsys, "replay", tmp_path / "x.npz")
    assert rc == 1 and "not an HDF5 file" in _one_error_line(err)


@pytest.mark.parametrize("form", ["torch.save", "bare pickle"])
def test_malicious_checkpoint_refused_before_torch_reads_it(tmp_path, monkeypatch, form):
    """A checkpoint's pickles are scanned against their own allowlist before ``torch.load`` sees the file: the
    refusal does not depend on torch's weights-only unpickler (replaced here by one that would run anything)."""
    marker, path = tmp_path / "ran", tmp_path / "last.pt"
    evil = {"format": checkpoint.CHECKPOINT_FORMAT, "x": _Payload(marker)}
    if form == "torch.save":
        torch.save(evil, path)
    else:
        path.write_bytes(pickle.dumps(evil, protocol=2))
    monkeypatch.setattr(checkpoint.torch, "load", lambda f, **kw: pickle.loads(Path(f).read_bytes()))
    with pytest.raises(UserError, match=r"checkpoint refers to posix\.system, which a checkpoint must not contain"):
        checkpoint.read_checkpoint(path)
    assert not marker.exists()


def test_checkpoint_allowlist_holds_what_torch_save_writes_and_nothing_that_runs_code():
    for module, name in [
        ("torch._utils", "_rebuild_tensor_v2"),
        ("torch", "FloatStorage"),
        ("torch", "uint32"),
        ("torch.storage", "UntypedStorage"),
        ("collections", "OrderedDict"),
    ]:
        assert checkpoint_global_allowed(module, name), (module, name)
    for module, name in [("posix", "system"), ("torch", "load"), ("builtins", "eval"), ("torch._utils", "x")]:
        assert not checkpoint_global_allowed(module, name), (module, name)


def test_checkpoint_unpickler_refuses_on_its_own(tmp_path, monkeypatch):
    """The second restriction holds without the first: with the scan switched off, torch's weights-only
    loader refuses the payload before it runs."""
    marker, path = tmp_path / "ran", tmp_path / "last.pt"
    torch.save({"format": checkpoint.CHECKPOINT_FORMAT, "x": _Payload(marker)}, path)
    monkeypatch.setattr(checkpoint, "_scan", lambda p: None)
    with pytest.raises(UserError, match=r"checkpoint refers to posix\.system, which a checkpoint must not contain"):
        checkpoint.read_checkpoint(path)
    assert not marker.exists()
    state = {"w": torch.arange(6.0).reshape(2, 3), "a": np.arange(4, dtype=np.int32), "n": 3}
    saved = checkpoint.save_checkpoint({"format": checkpoint.CHECKPOINT_FORMAT, **state}, tmp_path / "ok.pt")
    back = checkpoint.read_checkpoint(saved)  # what torch.save writes for our trees resolves
    assert torch.equal(back["w"], state["w"]) and np.array_equal(back["a"], state["a"]) and back["n"] == 3


def test_checkpoint_with_more_than_one_pickle_is_refused(tmp_path):
    """torch.save writes one ROOT/data.pkl; an archive with others (TorchScript's constants.pkl) is not ours."""
    path = tmp_path / "last.pt"
    torch.save({"format": checkpoint.CHECKPOINT_FORMAT}, path)
    with zipfile.ZipFile(path, "a") as archive:
        archive.writestr("last/constants.pkl", pickle.dumps(("x",), protocol=2))
    with pytest.raises(UserError, match=r"unreadable checkpoint.*expected one data\.pkl, found .*constants\.pkl"):
        checkpoint.read_checkpoint(path)


def test_writers_make_only_pickles_the_reader_accepts(tmp_path):
    """``save_npy`` / ``save_npz`` (the synthetic GRAB / ARCTIC layouts) write object arrays the restricted
    reader loads back, and refuse, writing nothing, one that names anything else."""
    data = np.array({"pose": np.zeros((2, 3)), "name": "s01"}, dtype=object)
    safe_pickle.save_npy(tmp_path / "a.npy", data)
    back = safe_pickle.load_npy(tmp_path / "a.npy")
    assert back.item()["name"] == "s01" and np.array_equal(back.item()["pose"], np.zeros((2, 3)))
    safe_pickle.save_npz(tmp_path / "b.npz", meta=data, x=np.arange(3))
    assert np.array_equal(safe_pickle.load_npz(tmp_path / "b.npz")["x"], np.arange(3))
    evil = np.array({"x": _Payload(tmp_path / "ran")}, dtype=object)
    with pytest.raises(ValueError, match=r"posix\.system would not be readable data"):
        safe_pickle.save_npy(tmp_path / "c.npy", evil)
    with pytest.raises(ValueError, match=r"posix\.system would not be readable data"):
        safe_pickle.save_npz(tmp_path / "d.npz", meta=evil)
    assert not (tmp_path / "c.npy").exists() and not (tmp_path / "d.npz").exists()
    assert not (tmp_path / "ran").exists()
