"""Shared fixtures: the reference data in ``../shared`` (read at run time, never copied), temp clips."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the first `import mujoco`

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DIR = REPO_ROOT.parent / "shared"
RELEASE_CLIP_DIR = SHARED_DIR / "reference" / "clips" / "xhand"
RELEASE_URDF_DIR = SHARED_DIR / "reference" / "robots" / "contrack_release" / "urdf"


def release_clip_paths() -> list[Path]:
    """The 13 release clips, or [] when ``../shared`` is absent."""
    return sorted(RELEASE_CLIP_DIR.glob("*.h5")) if RELEASE_CLIP_DIR.is_dir() else []


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED_DIR.is_dir():
        pytest.skip("../shared is absent: reference data not available")
    return SHARED_DIR


@pytest.fixture(scope="session")
def release_clips() -> list[Path]:
    clips = release_clip_paths()
    if not clips:
        pytest.skip("../shared/reference/clips/xhand is absent: release clips not available")
    return clips


@pytest.fixture(scope="session")
def release_urdf_dir() -> Path:
    if not RELEASE_URDF_DIR.is_dir():
        pytest.skip("../shared/reference/robots/contrack_release/urdf is absent")
    return RELEASE_URDF_DIR


def release_clip(name_part: str) -> Path:
    """The release clip whose file name contains ``name_part`` (skips when absent)."""
    for path in release_clip_paths():
        if name_part in path.name:
            return path
    pytest.skip(f"release clip '{name_part}' not available")
    raise AssertionError  # unreachable
