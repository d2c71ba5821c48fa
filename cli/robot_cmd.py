"""``contrack robot ...``: robot model tools.

``contrack robot fk CLIP --frame N [--json]`` prints the world positions of each hand's palm frame
(``{side}_hand_link``) and five fingertip frames at one frame of a clip, computed with our MuJoCo model.
Any HDF5 file with the datasets ``qpos`` (T, H, 19), ``is_rhand`` (H,) and ``base_translation`` (H, 3)
works.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from contrack.core.errors import UserError, field_error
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

    Reads with h5py directly (only the one ``qpos`` row); swap for ``contrack.datasets`` once it reads clips.
    """
    import h5py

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
    from contrack.robot.kinematics import RobotKinematics

    out = RobotKinematics(frame.is_rhand, frame.base_translation).fk(frame.qpos[None])
    hands = []
    for h, flag in enumerate(frame.is_rhand):
        hands.append({
            "side": side_of(flag),
            "palm": [float(v) for v in out.palm_pos[0, h]],
            "tips": {f: [float(v) for v in out.tips[0, h, i]] for i, f in enumerate(FINGERS)},
        })
    return {"hands": hands}


def format_table(report: dict, path: Path, frame: int) -> str:
    lines = [f"{path.name}  frame {frame}  (world frame, m)"]
    for h, hand in enumerate(report["hands"]):
        label = f"hand {h} ({hand['side']})"
        lines.append(f"{label:<14}" + "".join(f"{c:>10}" for c in "xyz"))
        rows = [("palm", hand["palm"])] + list(hand["tips"].items())
        lines += [f"  {name:<12}" + "".join(f"{v:>10.4f}" for v in xyz) for name, xyz in rows]
    return "\n".join(lines)


def run_fk(args: argparse.Namespace) -> int:
    path = Path(args.clip)
    report = fk_report(read_robot_frame(path, args.frame))
    print(json.dumps(report) if args.json else format_table(report, path, args.frame))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``robot`` (with its ``fk`` subcommand) to the ``contrack`` command line."""
    robot = subparsers.add_parser(
        "robot", help="robot model tools (forward kinematics)",
        description="Tools for the project's xArm7 + XHAND1 MuJoCo model.",
    )
    robot_sub = robot.add_subparsers(dest="robot_command", metavar="ROBOT_COMMAND")
    fk = robot_sub.add_parser(
        "fk", help="palm and fingertip world positions at one clip frame",
        description="Palm (*_hand_link) and fingertip world positions at one frame, hands in file order. "
        "CLIP is any HDF5 file with qpos (T, H, 19), is_rhand (H,) and base_translation (H, 3).",
    )
    fk.add_argument("clip", metavar="CLIP", help="HDF5 clip file")
    fk.add_argument("--frame", type=int, default=0, metavar="N", help="frame index, 0 <= N < T (default 0)")
    fk.add_argument("--json", action="store_true", help="print JSON instead of a table")
    fk.set_defaults(func=run_fk)

    def _robot_help(_args: argparse.Namespace) -> int:
        robot.print_help()
        return 2

    robot.set_defaults(func=_robot_help)
