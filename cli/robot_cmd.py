"""``contrack robot ...``: robot model tools.

``contrack robot fk CLIP --frame N [--json]`` prints the world positions of each hand's palm frame
(``{side}_hand_link``) and five fingertip frames at one frame of a clip, computed with our MuJoCo model
(:mod:`contrack.robot.fk_report`).
Any HDF5 file with the datasets ``qpos`` (T, H, 19), ``is_rhand`` (H,) and ``base_translation`` (H, 3)
works.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def format_table(report: dict, path: Path, frame: int) -> str:
    lines = [f"{path.name}  frame {frame}  (world frame, m)"]
    for h, hand in enumerate(report["hands"]):
        label = f"hand {h} ({hand['side']})"
        lines.append(f"{label:<14}" + "".join(f"{c:>10}" for c in "xyz"))
        rows = [("palm", hand["palm"])] + list(hand["tips"].items())
        lines += [f"  {name:<12}" + "".join(f"{v:>10.4f}" for v in xyz) for name, xyz in rows]
    return "\n".join(lines)


def run_fk(args: argparse.Namespace) -> int:
    from contrack.robot.fk_report import fk_report, read_robot_frame

    path = Path(args.clip)
    report = fk_report(read_robot_frame(path, args.frame))
    print(json.dumps(report) if args.json else format_table(report, path, args.frame))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``robot`` (with its ``fk`` subcommand) to the ``contrack`` command line."""
    robot = subparsers.add_parser(
        "robot",
        help="robot model tools (forward kinematics)",
        description="Tools for the project's xArm7 + XHAND1 MuJoCo model.",
    )
    robot_sub = robot.add_subparsers(dest="robot_command", metavar="ROBOT_COMMAND")
    fk = robot_sub.add_parser(
        "fk",
        help="palm and fingertip world positions at one clip frame",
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
