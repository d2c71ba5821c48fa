"""Synthetic GRAB / ARCTIC folders generated once per test session (shared by several test modules)."""

from __future__ import annotations

import atexit
import shutil
import tempfile
from functools import cache
from pathlib import Path

_ROOT = Path(tempfile.mkdtemp(prefix="contrack-synth-tests-"))
atexit.register(shutil.rmtree, _ROOT, ignore_errors=True)


@cache
def grab_dir() -> Path:
    from contrack.datasets.synth_grab import write_grab

    write_grab(_ROOT / "grab", seed=0)
    return _ROOT / "grab"


@cache
def arctic_dir() -> Path:
    from contrack.datasets.synth_arctic import write_arctic

    write_arctic(_ROOT / "arctic", seed=0)
    return _ROOT / "arctic"


def scratch() -> Path:
    """A fresh folder under the session root."""
    return Path(tempfile.mkdtemp(dir=_ROOT))
