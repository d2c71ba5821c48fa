"""Where the arm bases go: the release's defaults, shifted only when the wrist track is out of reach.

Defaults (the release's): bimanual clips put the right arm base at ``(0, -base_y, 0)`` and the left at
``(0, +base_y, 0)`` (``base_y = 0.4``); a single-hand clip puts its arm at the origin. Bases keep the
identity orientation.

Reach rule. The xArm7 places the palm origin anywhere in a shell around its shoulder (the joint-2 axis,
:data:`SHOULDER_HEIGHT` above the base): for a palm origin farther than about 0.78 m (arm straight) or
closer than about 0.15 m no posture exists, and orientations get restricted toward those bounds. A hand's
base is kept when every palm target lies in ``[reach_min, reach_max]`` of its shoulder (defaults 0.2 and
0.65 m; the release clips' palms lie 0.22 to 0.66 m from the shoulder). Otherwise the base moves along
the straight line through its shoulder and the centroid of that hand's palm targets (3-D: data whose
table sits above z = 0 lift the base), toward the track or away from it, by the smallest distance (1 mm
grid) that puts every palm target in the shell; when no distance along that line does (a track longer
than the shell), the base is placed so that the track's centroid sits at the shell's middle radius, on
the same line. Each hand is placed independently.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from contrack.robot import model_data as md
from contrack.robot.spec import side_of

SHOULDER_HEIGHT = float(md.ARM_JOINTS[0].xyz[2])
"""Height of the shoulder (the joint-2 axis crosses the joint-1 axis there) above the arm base (m)."""


@dataclass(frozen=True)
class Placement:
    """Arm bases (H, 3) and, per hand, whether the default was moved and by how much (m)."""

    base_translation: np.ndarray
    moved: np.ndarray
    shift: np.ndarray


def default_bases(is_rhand: Sequence[int] | np.ndarray, base_y: float = 0.4) -> np.ndarray:
    """The release's bases: (0, -base_y, 0) right and (0, +base_y, 0) left, or the origin for one hand."""
    flags = np.asarray(is_rhand).reshape(-1)
    if len(flags) == 1:
        return np.zeros((1, 3))
    return np.array([[0.0, -base_y if side_of(f) == "right" else base_y, 0.0] for f in flags])


def _violations(shoulders: np.ndarray, palm: np.ndarray, reach_min: float, reach_max: float) -> np.ndarray:
    """(S,) worst reach violation (m, 0 when fine) of a palm track (T, 3) for candidate shoulders (S, 3)."""
    r = np.linalg.norm(palm[None] - shoulders[:, None], axis=-1)
    return np.maximum(np.maximum(r - reach_max, reach_min - r).max(axis=1), 0.0)


def place_bases(
    is_rhand: Sequence[int] | np.ndarray,
    palm_pos: np.ndarray,
    base_y: float = 0.4,
    reach_min: float = 0.2,
    reach_max: float = 0.65,
    resolution: float = 1e-3,
) -> Placement:
    """Bases for palm targets ``palm_pos`` (T, H, 3) by the reach rule of the module docstring.

    The shift along the shoulder-to-centroid line is searched on a ``resolution`` grid (m), both ways
    (toward the track when it is too far, away when it is too close).
    """
    defaults = default_bases(is_rhand, base_y)
    palm = np.asarray(palm_pos, dtype=np.float64)
    up = np.array([0.0, 0.0, SHOULDER_HEIGHT])
    bases = defaults.copy()
    for h in range(len(defaults)):
        track = palm[:, h]
        shoulder = defaults[h] + up
        if _violations(shoulder[None], track, reach_min, reach_max)[0] == 0.0:
            continue
        direction = track.mean(axis=0) - shoulder
        dist = float(np.linalg.norm(direction))
        direction = direction / dist if dist > 1e-9 else np.array([1.0, 0.0, 0.0])
        span = dist + reach_max
        steps = np.arange(-span, span + resolution, resolution)
        viol = _violations(shoulder + steps[:, None] * direction, track, reach_min, reach_max)
        ok = np.flatnonzero(viol == 0.0)
        if ok.size:
            bases[h] = defaults[h] + steps[ok[np.argmin(np.abs(steps[ok]))]] * direction
        else:
            middle = 0.5 * (reach_min + reach_max)
            bases[h] = track.mean(axis=0) - middle * direction - up
    shift = np.linalg.norm(bases - defaults, axis=1)
    return Placement(bases, shift > 0.0, shift)
