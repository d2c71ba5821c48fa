"""The physics library versions a result was computed with.

Every training run (``config.json``), sampling run (the trajectory's parameters), replay (``contrack replay
--json``) and physics benchmark (``contrack bench sim | retarget | report``) records them, so numbers taken
on different MuJoCo releases are never mixed up (contact behaviour changed between releases; see
``docs/contact_physics.md``).
"""

from __future__ import annotations

import mujoco


def physics_versions() -> dict[str, str]:
    """``{"mujoco_version": ...}``: the version of the MuJoCo Python package in use."""
    return {"mujoco_version": str(mujoco.__version__)}
