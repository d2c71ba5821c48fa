"""Where the reference data for benchmarks lives: ``../shared`` beside the repository root.

Benchmarks (``contrack bench contacts``, ``contrack bench retarget``) read release clips and URDFs from
there at run time; ``$CONTRACK_SHARED`` points elsewhere. Nothing is copied into the repository.
"""

from __future__ import annotations

import os
from pathlib import Path


def shared_dir() -> Path:
    """``../shared`` beside the repository root (or ``$CONTRACK_SHARED``)."""
    env = os.environ.get("CONTRACK_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared"
