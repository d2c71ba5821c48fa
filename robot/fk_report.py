"""Palm and fingertip world positions at one frame of a clip file (``contrack robot fk``).

Any HDF5 file with the datasets ``qpos`` (T, H, 19), ``is_rhand`` (H,) and ``base_translation`` (H, 3)
works; the positions come from our MuJoCo model (:class:`contrack.robot.kinematics.RobotKinematics`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from contrack.core.errors import UserError, field_error
from contrack.robot.kinematics import RobotKinematics
from contrack.robot.spec import FINGERS, N_ARM_HAND, side_of


@dataclass(frozen=True)
class RobotFrame:
    """The robot fields of one clip frame: ``qpos`` (H, 19), ``is_rhand`` (H,), ``base_translation`` (H, 3)."""

    qpos: np.ndarray
    is_rhand: np.ndarray
    base_translation: np.ndarray
    n_frames: int


def read_robot_frame(path: Path, frame: int) -> RobotFrame:
    """Read and check the three robot fields of ``path`` at ``frame``; problems raise :class:`UserError`.

    Reads with h5py directly (only the one ``qpos`` row), so any HDF5 file with the three fields works.
    """
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise UserError(f"{path}: cannot open as HDF5 ({exc})") from exc
    with h5:
        for key, expected in (("qpos", "(T, H, 19)"), ("is_rhand", "(H,)"), ("base_translation", "(H, 3)")):
            if key not in h5:
                raise field_error(path, key, "missing", f"a dataset of shape {expected}")
        qpos_ds = h5["qpos"]
        shape = qpos_ds.shape
        if len(shape) != 3 or shape[2] != N_ARM_HAND or shape[1] not in (1, 2):
            raise field_error(path, "qpos", f"shape {shape}", f"(T, H, {N_ARM_HAND}) with H = 1 or 2")
        n_frames, n_hands = shape[0], shape[1]
        is_rhand = np.asarray(h5["is_rhand"][()]).reshape(-1)
        base = np.asarray(h5["base_translation"][()], dtype=np.float64)
        if is_rhand.shape != (n_hands,) or not np.isin(is_rhand, (0, 1)).all():
            raise field_error(path, "is_rhand", f"value {is_rhand.tolist()}", f"{n_hands} values, each 0 or 1")
        if n_hands == 2 and is_rhand[0] == is_rhand[1]:
            raise field_error(path, "is_rhand", f"value {is_rhand.tolist()}", "one left (0) and one right (1) hand")
        if base.shape != (n_hands, 3) or not np.isfinite(base).all():
            raise field_error(path, "base_translation", f"shape {base.shape}", f"finite values of shape ({n_hands}, 3)")
        if not 0 <= frame < n_frames:
            raise field_error(
                path, "qpos", f"frame {frame} does not exist (--frame)", f"0 <= frame < {n_frames}, the clip's T"
            )
        qpos = np.asarray(qpos_ds[frame], dtype=np.float64)
    if not np.isfinite(qpos).all():
        raise field_error(path, f"qpos[{frame}]", "non-finite values", "finite joint angles in rad")
    return RobotFrame(qpos=qpos, is_rhand=is_rhand.astype(int), base_translation=base, n_frames=n_frames)


def fk_report(frame: RobotFrame) -> dict:
    """``{"hands": [{"side", "palm", "tips": {finger: [x, y, z]}}]}`` in world coordinates, file order."""
    out = RobotKinematics(frame.is_rhand, frame.base_translation).fk(frame.qpos[None])
    hands = []
    for h, flag in enumerate(frame.is_rhand):
        hands.append(
            {
                "side": side_of(flag),
                "palm": [float(v) for v in out.palm_pos[0, h]],
                "tips": {f: [float(v) for v in out.tips[0, h, i]] for i, f in enumerate(FINGERS)},
            }
        )
    return {"hands": hands}
