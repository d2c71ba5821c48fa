"""Plausibility checks the human-motion readers apply: catch unit mix-ups before they become a clip.

A GRAB / ARCTIC / keypoint file can be well formed and still wrong: positions in millimetres read as
metres put the hands hundreds of metres from the origin, a frame rate of 0.5 or 12000 Hz is a typo. The
readers call these checks; each problem is one :class:`PlausibilityError` line naming the file, the field
and what was expected, and ``contrack retarget ... --force`` (``force=True``) accepts the data anyway.
Values that cannot work at all (a frame rate that is not a number, or outside the
:data:`~contrack.datasets.validate.FPS_LIMITS` a clip may hold) are refused whatever ``force``.

Limits (data of the supported datasets lie well inside them: GRAB and ARCTIC hands and objects stay within
about 2 m of their mocap origin and of each other):

* frame rate in ``(1, 1000]`` Hz (:data:`FPS_RANGE`);
* every hand wrist and object origin within :data:`MAX_FROM_ORIGIN_M` of the origin, on every frame;
* every two of them within :data:`MAX_APART_M` of each other, on every frame;
* every object mesh smaller than :data:`MAX_OBJECT_SIZE_M` across (a mesh in millimetres is 1000x larger).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from contrack.core.errors import UserError, field_error
from contrack.datasets.human_motion import check_number
from contrack.datasets.validate import FPS_LIMITS

FPS_RANGE = (1.0, 1000.0)
"""Accepted frame rates (Hz): ``low < fps <= high``."""

MAX_FROM_ORIGIN_M = 5.0
"""Largest distance of a hand wrist or object origin from the world origin (m)."""

MAX_APART_M = 3.0
"""Largest distance between two hands, two objects, or a hand and an object on one frame (m)."""

MAX_OBJECT_SIZE_M = 3.0
"""Largest extent of an object mesh along any axis (m)."""

FORCE_HINT = "--force accepts it"


class PlausibilityError(UserError):
    """Well-formed data that is very likely wrong (units, typo); ``--force`` accepts it."""


def implausible(path: str | Path, field: str, problem: str, expected: str, force: bool) -> None:
    """Raise :class:`PlausibilityError` (``path: field: problem (expected ...; --force accepts it)``) unless
    ``force``."""
    if not force:
        raise PlausibilityError(str(field_error(path, field, problem, f"{expected}; {FORCE_HINT}")))


def check_fps(value: Any, path: str | Path, field: str = "fps", *, force: bool = False) -> float:
    """The frame rate ``value`` as a float: a positive finite number, and in :data:`FPS_RANGE` unless ``force``.

    Raises:
        UserError: not a single number, not finite, <= 0 or outside the clip limits
            (:data:`contrack.datasets.validate.FPS_LIMITS`, always); outside :data:`FPS_RANGE` (unless ``force``).
    """
    fps = check_number(value, path, field, "a frame rate in Hz")
    if not np.isfinite(fps) or fps <= 0:
        raise field_error(path, field, f"{fps:g} Hz", "a positive frame rate in Hz")
    if not FPS_LIMITS[0] <= fps <= FPS_LIMITS[1]:
        raise field_error(
            path,
            field,
            f"{fps:g} Hz",
            f"a frame rate in [{FPS_LIMITS[0]:g}, {FPS_LIMITS[1]:g}] Hz (what a clip may hold)",
        )
    low, high = FPS_RANGE
    if not low < fps <= high:
        implausible(path, field, f"{fps:g} Hz", f"a capture frame rate in ({low:g}, {high:g}] Hz", force)
    return fps


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def check_positions(
    path: str | Path, tracks: dict[str, np.ndarray], *, first_frame: int = 0, force: bool = False
) -> None:
    """Every (T, 3) track (hand wrists, object origins; by name) near the origin and near each other.

    ``first_frame`` is the raw frame of row 0 (for the message).
    """
    if not tracks:
        return
    names = list(tracks)
    P = np.stack([np.asarray(tracks[n], np.float64) for n in names])  # (E, T, 3)
    r = np.linalg.norm(P, axis=-1)
    far = r > MAX_FROM_ORIGIN_M
    if far.any():
        e = int(np.argmax(far.any(axis=1)))
        k = _first(far[e])
        implausible(
            path,
            names[e],
            f"{r[e, k]:.3g} m from the origin at frame {first_frame + k} (up to {r[e].max():.3g} m)",
            f"within {MAX_FROM_ORIGIN_M:g} m, positions in metres (millimetres read as metres?)",
            force,
        )
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            d = np.linalg.norm(P[i] - P[j], axis=-1)
            apart = d > MAX_APART_M
            if apart.any():
                k = _first(apart)
                implausible(
                    path,
                    f"{names[i]} / {names[j]}",
                    f"{d[k]:.3g} m apart at frame {first_frame + k}",
                    f"within {MAX_APART_M:g} m of each other, one unit for all positions",
                    force,
                )


def check_motion(motion: Any, path: str | Path, *, force: bool = False) -> None:
    """:func:`check_positions` on a :class:`~contrack.datasets.human_motion.HumanMotion`'s wrists and objects,
    and every object mesh under :data:`MAX_OBJECT_SIZE_M` (unless ``force``)."""
    for obj in motion.objects:
        v = np.asarray(obj.vertices, np.float64)
        size = float((v.max(axis=0) - v.min(axis=0)).max()) if len(v) else 0.0
        if size > MAX_OBJECT_SIZE_M:
            implausible(
                path,
                f"{obj.name} mesh",
                f"{size:.3g} m across",
                f"an object under {MAX_OBJECT_SIZE_M:g} m, vertices in metres (a mesh in millimetres?)",
                force,
            )
    tracks = {f"{h.side} hand": h.wrist_position for h in motion.hands}
    tracks.update({f"object {o.name}": o.translations for o in motion.objects})
    check_positions(path, tracks, first_frame=int(motion.frame_range[0]), force=force)


__all__ = [
    "FPS_RANGE",
    "MAX_APART_M",
    "MAX_FROM_ORIGIN_M",
    "MAX_OBJECT_SIZE_M",
    "PlausibilityError",
    "check_fps",
    "check_motion",
    "check_positions",
    "implausible",
]
