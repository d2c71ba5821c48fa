"""What the per-frame IK tracks: the robot palm pose and the five fingertip positions of every hand.

:class:`HandTargets` holds world-frame targets for T frames and H hands (file order, fingertips in
:data:`contrack.robot.spec.FINGERS` order). They come either from robot forward kinematics
(:func:`targets_from_fk`: the round trip of a release clip) or from human motion
(:func:`contrack.retarget.human_map.targets_from_human`). :func:`check_targets` turns malformed targets
into one clear :class:`contrack.core.errors.UserError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contrack.core.errors import field_error
from contrack.robot.kinematics import FKResult

N_TIPS = 5


@dataclass(frozen=True)
class HandTargets:
    """World-frame IK targets.

    Attributes:
        palm_pos: (T, H, 3) target of the palm frame origin (``{side}_hand_link``, the wrist face).
        palm_rot: (T, H, 3, 3) target palm rotation (columns = palm axes in world coordinates).
        tips: (T, H, 5, 3) fingertip frame targets, thumb, index, middle, ring, pinky.
    """

    palm_pos: np.ndarray
    palm_rot: np.ndarray
    tips: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.palm_pos.shape[0])

    @property
    def num_hands(self) -> int:
        return int(self.palm_pos.shape[1])

    def frames(self, start: int, stop: int, step: int = 1) -> HandTargets:
        """The targets of frames ``start:stop:step``."""
        sl = slice(start, stop, step)
        return HandTargets(self.palm_pos[sl], self.palm_rot[sl], self.tips[sl])

    def palm_local_tips(self) -> np.ndarray:
        """(T, H, 5, 3) fingertips in their palm frame: ``R^T (tip - p)``."""
        return np.einsum("thji,thkj->thki", self.palm_rot, self.tips - self.palm_pos[:, :, None])

    def with_palm(self, palm_pos: np.ndarray, palm_rot: np.ndarray) -> HandTargets:
        """The same palm-frame fingertips carried by another palm pose (T, H, 3) / (T, H, 3, 3)."""
        local = self.palm_local_tips()
        tips = np.einsum("thij,thkj->thki", palm_rot, local) + palm_pos[:, :, None]
        return HandTargets(np.asarray(palm_pos, float), np.asarray(palm_rot, float), tips)


def targets_from_fk(fk: FKResult) -> HandTargets:
    """Targets that a robot posture reaches exactly: its own palm pose and fingertips."""
    return HandTargets(fk.palm_pos.copy(), fk.palm_rot.copy(), fk.tips.copy())


def check_targets(targets: HandTargets, n_hands: int, source: str = "targets") -> HandTargets:
    """Check shapes and finiteness; return float64 copies. Problems raise one :class:`UserError`.

    ``source`` names the input in the message (a file name, ``"human motion"``).
    """
    arrays = {
        "palm_pos": (np.asarray(targets.palm_pos, dtype=np.float64), (n_hands, 3)),
        "palm_rot": (np.asarray(targets.palm_rot, dtype=np.float64), (n_hands, 3, 3)),
        "tips": (np.asarray(targets.tips, dtype=np.float64), (n_hands, N_TIPS, 3)),
    }
    n_frames = None
    for name, (a, trailing) in arrays.items():
        if a.ndim != 1 + len(trailing) or a.shape[1:] != trailing:
            raise field_error(source, name, f"shape {a.shape}", f"(T, {', '.join(map(str, trailing))})")
        if n_frames is None:
            n_frames = a.shape[0]
        elif a.shape[0] != n_frames:
            raise field_error(source, name, f"{a.shape[0]} frames", f"{n_frames} frames like palm_pos")
    if not n_frames:
        raise field_error(source, "palm_pos", "no frames", "at least one frame")
    for name, (a, _) in arrays.items():
        bad = ~np.isfinite(a.reshape(n_frames, -1)).all(axis=1)
        if bad.any():
            frames = np.flatnonzero(bad)
            raise field_error(
                source,
                name,
                f"NaN/Inf on {len(frames)} frames, first frame {int(frames[0])}",
                "finite targets on every frame",
            )
    rot = arrays["palm_rot"][0]
    ortho = np.abs(np.einsum("thji,thjk->thik", rot, rot) - np.eye(3)).max()
    if ortho > 1e-4:
        raise field_error(source, "palm_rot", f"not a rotation (|R^T R - I| = {ortho:.2e})", "orthonormal matrices")
    return HandTargets(arrays["palm_pos"][0], arrays["palm_rot"][0], arrays["tips"][0])
