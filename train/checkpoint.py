"""Checkpoint files: tensors and plain Python values only, read through restricted unpicklers only.

A checkpoint is a tree of dicts, lists and tuples whose leaves are tensors, numbers, strings, booleans
and None. Numpy arrays in the trainer's state are written as tensors of the same dtype wrapped in a
one-key dict ``{NDARRAY_KEY: tensor}`` and come back as numpy arrays; numpy scalars become Python
numbers. Nothing else is allowed in (a programming error raises ``TypeError`` on save).

Reading is two restricted steps over one allowlist, :func:`checkpoint_global_allowed` (tensor rebuild
functions, torch's storage classes and dtypes, ``OrderedDict`` and ``torch.Size``: all our checkpoints refer
to). First the file must be torch's zip format with its one ``ROOT/data.pkl`` (no TorchScript members),
and that pickle is scanned without running it (:func:`contrack.core.safe_pickle.first_unlisted`); a file
that refers to anything else (``os.system``, a numpy function, a class) is refused there. Then torch's
weights-only loader (``torch.load(weights_only=True)``, whose unpickler resolves only tensors, storages
and plain containers) reads it, so the read is restricted on its own too. A truncated or foreign file is
reported in one line (:class:`~contrack.core.errors.UserError`).
"""

from __future__ import annotations

import pickle
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from contrack.core.atomic import atomic_path
from contrack.core.errors import UserError
from contrack.core.safe_pickle import first_unlisted

CHECKPOINT_FORMAT = "contrack-train-checkpoint/3"
"""Version 3: the config holds the whole env configuration (:class:`contrack.train.config.TrainEnvConfig`).
Version 2 (weights-only loadable: numpy arrays stored as tensors, clip path absolute with its sha256)
recorded only the trainer's env options; its runs are refused rather than continued with today's env
defaults."""
NDARRAY_KEY = "__ndarray__"

_BOILERPLATE = (
    "Weights only load failed",
    "Re-running",
    "Please file",
    "Check the documentation",
    "WeightsUnpickler error",
)


def encode(obj: Any) -> Any:
    """``obj`` with numpy arrays replaced by tagged tensors and numpy scalars by Python numbers."""
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biufc":
            raise TypeError(f"checkpoint: numpy array of dtype {obj.dtype} cannot be stored")
        return {NDARRAY_KEY: torch.from_numpy(np.ascontiguousarray(obj).copy())}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: encode(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(encode(v) for v in obj)
    if obj is None or isinstance(obj, (bool, int, float, str, torch.Tensor)):
        return obj
    raise TypeError(
        f"checkpoint: a {type(obj).__name__} cannot be stored (tensors, numpy arrays and plain values only)"
    )


def decode(obj: Any) -> Any:
    """The inverse of :func:`encode`."""
    if isinstance(obj, dict):
        if len(obj) == 1 and NDARRAY_KEY in obj and isinstance(obj[NDARRAY_KEY], torch.Tensor):
            return obj[NDARRAY_KEY].numpy()
        return {k: decode(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(decode(v) for v in obj)
    return obj


def save_checkpoint(state: dict[str, Any], path: str | Path) -> Path:
    """Write ``state`` (with numpy arrays) to ``path`` atomically."""
    encoded = encode(state)
    with atomic_path(path) as tmp:
        torch.save(encoded, tmp)
    return Path(path)


_REBUILD = {"_rebuild_tensor", "_rebuild_tensor_v2", "_rebuild_tensor_v3"}
_STORAGES = {
    f"{kind}Storage"
    for kind in ("Byte", "Char", "Short", "Int", "Long", "Half", "Float", "Double", "Bool", "BFloat16")
    + ("ComplexFloat", "ComplexDouble")
}


def checkpoint_global_allowed(module: str, name: str) -> bool:
    """Whether a checkpoint's pickle may refer to ``module.name``: what ``torch.save`` writes for a tree of
    dicts, lists and tensors (and nothing that runs code of the file's choosing)."""
    if module == "torch":
        return name in _STORAGES or name == "Size" or isinstance(getattr(torch, name, None), torch.dtype)
    return (
        (module == "torch._utils" and name in _REBUILD)
        or (module == "torch.storage" and name == "UntypedStorage")
        or (module == "collections" and name == "OrderedDict")
    )


def _scan(path: Path) -> None:
    """Refuse (UserError) a checkpoint whose pickles refer to anything :func:`checkpoint_global_allowed` rejects."""
    try:
        with zipfile.ZipFile(path) as archive:
            pickles = [(n, archive.read(n)) for n in archive.namelist() if n.endswith(".pkl")]
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, RuntimeError) as exc:
        try:  # a bare pickle (not torch's zip format): name what it refers to when it refers to something
            what = first_unlisted(path.read_bytes(), checkpoint_global_allowed)
        except (ValueError, EOFError, UnicodeDecodeError, OSError):
            what = None
        if what is not None:
            raise _refused(path, what) from None
        raise _unreadable(path, _reason(exc)) from None
    if len(pickles) != 1 or not pickles[0][0].endswith("/data.pkl"):
        # torch.save writes one ROOT/data.pkl; TorchScript archives (constants.pkl, code/) are not ours
        found = ", ".join(n for n, _ in pickles) or "no data.pkl"
        raise _unreadable(path, f"expected one data.pkl, found {found}")
    for name, data in pickles:
        try:
            what = first_unlisted(data, checkpoint_global_allowed)
        except (ValueError, EOFError, UnicodeDecodeError) as exc:
            raise _unreadable(path, f"{name}: {_reason(exc)}") from None
        if what is not None:
            raise _refused(path, what)


def _refused(path: Path, what: str) -> UserError:
    return UserError(
        f"{path}: checkpoint refers to {what}, which a checkpoint must not contain (refused before any of it ran)"
    )


def _unreadable(path: Path, reason: str) -> UserError:
    return UserError(f"{path}: unreadable checkpoint: truncated, or not a file contrack wrote ({reason})")


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`; refuse anything else in one line
    (:func:`contrack.train.checkpointing.load_checkpoint` also checks it is a whole training checkpoint)."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no checkpoint (train first, or check the run folder)")
    _scan(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch warns about pickle protocols of foreign files
            state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:  # torch's weights-only unpickler refused a global: the second restriction
        found = re.search(r"GLOBAL ([\w.]+)", str(exc))
        if found:
            raise _refused(path, found.group(1)) from None
        raise _unreadable(path, _reason(exc)) from None
    except (RuntimeError, EOFError, OSError, ValueError, KeyError, TypeError, IndexError, zipfile.BadZipFile) as exc:
        raise _unreadable(path, _reason(exc)) from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        found = state.get("format") if isinstance(state, dict) else None
        what = f"format {found!r}" if isinstance(found, str) else "no format"
        raise UserError(
            f"{path}: not a contrack training checkpoint of this version ({what}, expected {CHECKPOINT_FORMAT})"
        )
    return decode(state)


def _reason(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip() and not ln.strip().startswith(_BOILERPLATE)]
    text = lines[0] if lines else type(exc).__name__
    return text if len(text) <= 160 else text[:157] + "..."
