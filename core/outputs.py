"""Checks on the paths a command writes, made before any work starts.

No command overwrites one of its inputs: :func:`check_output` refuses an output path that is an input
(the same file after symlinks and hard links), and reports in one line an output that cannot be written
(a file where a folder is needed or the reverse, a parent that is a file, a folder without write
permission). Every command calls it on each ``--out`` (or results folder) with the paths it reads.

Example:
    >>> check_output("clip.h5", inputs=["seq.npz"])                 # doctest: +SKIP
    >>> check_output("csv/", inputs=["run/"], kind="folder")         # doctest: +SKIP
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Literal

from contrack.core.errors import field_error


def same_path(a: str | Path, b: str | Path) -> bool:
    """True when ``a`` and ``b`` name the same file or folder (after symlinks; hard links when both exist)."""
    try:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def _inside(path: str | Path, folder: str | Path) -> bool:
    real, top = os.path.realpath(path), os.path.realpath(folder)
    return real != top and os.path.commonpath([real, top]) == top


def _nearest_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists() or candidate.is_symlink():
            return candidate
    return Path(".")  # unreachable for absolute paths; "." for a relative one


def check_output(
    path: str | Path,
    inputs: Iterable[str | Path | None] = (),
    *,
    flag: str = "--out",
    kind: Literal["file", "folder"] = "file",
    may_hold_inputs: bool = True,
) -> Path:
    """Refuse (:class:`~contrack.core.errors.UserError`, one line) an output path that would not work.

    Args:
        path: the output file or folder.
        inputs: every path the command reads (None entries are skipped).
        flag: the flag named in the message.
        kind: ``"file"`` (an existing file is replaced atomically; a folder there is an error) or
            ``"folder"`` (created if needed; an existing file there is an error).
        may_hold_inputs: for a folder, whether an input may lie inside it (False for folders a command
            fills with its own layout, such as run folders).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    out = Path(path)
    for inp in inputs:
        if inp is None:
            continue
        if same_path(out, inp):
            raise field_error(out, flag, f"is the input {inp}", "an output path that is none of the command's inputs")
        if kind == "folder" and not may_hold_inputs and _inside(inp, out):
            raise field_error(
                out, flag, f"holds the input {inp}", "a folder that does not contain the command's inputs"
            )
    if kind == "file" and out.is_dir():
        raise field_error(out, flag, "is a folder", "a file path")
    if kind == "folder" and out.exists() and not out.is_dir():
        raise field_error(out, flag, "exists and is not a folder", "a new or existing folder")
    where = _nearest_existing(out if kind == "folder" else out.parent)
    if not where.is_dir():
        raise field_error(out, flag, f"{where} is not a folder", "a path below folders only")
    if not os.access(where, os.W_OK | os.X_OK):
        raise field_error(out, flag, f"folder {where} is not writable", "a location this user may write to")
    return out


__all__ = ["check_output", "same_path"]


def print_result(result: dict, as_json: bool, width: int = 28) -> None:
    """A benchmark's result on stdout: one JSON line, or one aligned ``key value`` line per key."""
    if as_json:
        print(json.dumps(result))
        return
    for k, v in result.items():
        print(f"{k:<{width}}{v}")
