"""The physics library versions a result was computed with.

Every training run (``config.json``), sampling run (the trajectory's parameters), replay (``contrack replay
--json``) and physics benchmark (``contrack bench sim | retarget | report``) records them, so numbers taken
on different MuJoCo releases are never mixed up (contact behaviour changed between releases; see
``docs/contact_physics.md``). MuJoCo Warp's and Warp's versions are added when the ``gpu`` extra is
installed (the ``warp`` physics backend, docs/warp_physics.md).
"""

from __future__ import annotations

import contextlib
from importlib import metadata

import mujoco


def physics_versions() -> dict[str, str]:
    """``{"mujoco_version": ...}`` (the MuJoCo Python package in use), plus ``mujoco_warp_version`` and
    ``warp_version`` when those packages are installed."""
    out = {"mujoco_version": str(mujoco.__version__)}
    for key, dist in (("mujoco_warp_version", "mujoco-warp"), ("warp_version", "warp-lang")):
        with contextlib.suppress(metadata.PackageNotFoundError):  # the gpu extra is not installed
            out[key] = metadata.version(dist)
    return out
