"""Atomic output: write to a temporary file (or folder) beside the target, then rename.

An interrupted or failing write never leaves a half-written clip, checkpoint or CSV behind, and an
existing file at the target is replaced only once the new one is complete.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from contrack.core.errors import field_error


@contextlib.contextmanager
def atomic_path(target: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto ``target`` on success.

    The temporary file is removed when the body raises. Parent folders are created. The result gets the
    usual mode of a new file (0666 less the umask, e.g. 0644), not the private 0600 of ``mkstemp``.

    Example:
        >>> with atomic_path("out/clip.h5") as tmp:      # doctest: +SKIP
        ...     write_something(tmp)
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    suffix = target.suffix if suffix is None else suffix
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{suffix}", dir=target.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_text_atomic(target: str | Path, text: str) -> Path:
    """Write ``text`` to ``target`` atomically and return the path."""
    with atomic_path(target) as tmp:
        tmp.write_text(text)
    return Path(target)


@contextlib.contextmanager
def atomic_directory(target: str | Path, *, replace: bool = False) -> Iterator[Path]:
    """Yield an empty temporary folder; on success it becomes ``target``.

    Raises:
        UserError: ``target`` exists, is not empty and ``replace`` is False.
    """
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise field_error(target, "--out", "exists and is not a folder", "a new or empty folder")
    if target.is_dir() and any(target.iterdir()) and not replace:
        raise field_error(target, "--out", "folder exists and is not empty", "a new or empty folder, or --force")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it private; give it the usual folder mode
        old = None
        if target.exists():
            old = target.parent / f".{target.name}.old-{os.getpid()}"
            os.replace(target, old)
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
