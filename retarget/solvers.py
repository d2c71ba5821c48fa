"""The per-frame IK backend chosen by name (``contrack retarget --solver mink|placo``).

Both backends (:class:`contrack.retarget.ik.MinkRetargeter`, :class:`contrack.retarget.placo_ik.PlacoRetargeter`)
share :class:`contrack.retarget.ik.FrameRetargeter`'s frame loop and interface.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from contrack.retarget.config import RetargetConfig
from contrack.retarget.ik import FrameRetargeter, MinkRetargeter
from contrack.retarget.object_model import ObjectModel
from contrack.retarget.placo_ik import PlacoRetargeter


def make_retargeter(
    is_rhand: Sequence[int] | np.ndarray,
    base_translation: np.ndarray,
    fps: float,
    config: RetargetConfig | None = None,
    hand_only: bool = False,
    object_model: ObjectModel | None = None,
) -> FrameRetargeter:
    """The per-frame backend named by ``config.solver`` (``mink`` or ``placo``), same interface.

    Object terms (``object_model``) and a reference motion exist in the mink backend only.
    """
    cfg = config or RetargetConfig()
    if cfg.solver == "placo":
        if object_model is not None:
            raise ValueError("the placo backend has no object terms (use the mink solver, or no objects)")
        return PlacoRetargeter(is_rhand, base_translation, fps, cfg, hand_only=hand_only)
    return MinkRetargeter(is_rhand, base_translation, fps, cfg, hand_only=hand_only, object_model=object_model)
