"""``contrack refine CLIP --out CLIP2``: resolve an existing clip's hand-object penetration, keep its contacts.

For a clip that has robot ``qpos``, object tracks and link-group contacts but no human data (the release
clips): the object-aware retargeting program with the given motion as the reference
(:mod:`contrack.retarget.refine`): close to the given joint angles (and, with ``--smooth``, velocities),
the hand out of the objects' convex hulls, the annotated link groups on their object's surface, within
joint and velocity limits. Writes a normal clip (atomically, never over the input) with the diagnostics
under ``robot/diagnostics/`` and a ``refine`` stage record; prints the before / after summary. Every field
of :class:`contrack.retarget.config.RetargetSettings` can be overridden with ``--set PATH=VALUE``
(:mod:`contrack.core.config_tree`), as for ``retarget``, starting from
:func:`contrack.retarget.config.refine_settings`.

``bench retarget-quality CLIP...``: per clip, before and after (``refine`` for a clip without human data,
object-aware against ``--no-object`` retargeting for a clip with a ``human/`` group), penetration,
kinematic contact F1, tracking errors, frames/s and the zero-residual replay in simulation
(:mod:`contrack.experiments.retarget_quality`); one JSON line with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from contrack.cli.retarget_cmd import config_from_args
from contrack.core import config_tree
from contrack.core.errors import UserError
from contrack.core.outputs import check_output
from contrack.datasets.clip import write_valid_clip
from contrack.retarget.config import RetargetSettings, refine_settings


def _read(path: str) -> Any:
    from contrack.datasets.clip import read_clip

    p = Path(path)
    if not p.is_file():
        raise UserError(f"{path}: clip file not found (expected an .h5 clip file)")
    return read_clip(p)


def _refine(args: argparse.Namespace) -> int:
    from contrack.retarget.diagnostics import format_summary
    from contrack.retarget.refine import refine_clip

    check_output(args.out, [args.clip])
    config, smooth = config_from_args(args, refine_settings(), flags={})
    t0 = time.perf_counter()
    clip = _read(args.clip)
    log = (lambda _line: None) if args.json else (lambda line: print(line, flush=True))
    result = refine_clip(clip, config, smooth, log=log, stage_params={"input": str(args.clip)})
    out = write_valid_clip(result.clip, Path(args.out))
    before, after = result.before.summary(), result.after.summary()
    if args.json:
        record = {
            "out": str(out),
            "frames": clip.num_frames,
            "seconds": time.perf_counter() - t0,
            "before": before,
            "after": after,
            "notes": list(result.notes),
        }
        print(json.dumps(record))
        return 0
    print("before:")
    print(format_summary(before))
    print("after:")
    print(format_summary(after))
    print(f"wrote {out} in {time.perf_counter() - t0:.1f} s")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``refine`` to the ``contrack`` command line."""
    p = subparsers.add_parser(
        "refine",
        help="resolve an existing clip's penetration, keep its contacts (no human data needed)",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument("clip", metavar="CLIP", help="clip file (.h5) with qpos, object tracks and contacts")
    p.add_argument("--out", required=True, metavar="CLIP2", help="output clip file (.h5), written atomically")
    p.add_argument(
        "--smooth",
        action="store_true",
        help="then the whole-clip program (casadi + IPOPT), also close to the given joint velocities",
    )
    config_tree.add_arguments(
        p, RetargetSettings, {}, set_help="e.g. --set penetration_cost=40, --set smooth.reference_velocity_cost=0.01"
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary line instead of the tables")
    p.set_defaults(func=_refine)


def _bench(args: argparse.Namespace) -> int:
    from contrack.experiments.retarget_quality import run_quality_bench

    log = (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else print
    record = run_quality_bench([Path(c) for c in args.clips], replay=not args.no_replay, log=log, smooth=args.smooth)
    if args.json:
        print(json.dumps(record))
        return 0
    for row in record["clips"]:
        b, a = row["before"], row["after"]
        print(
            f"{row['clip'][:44]:44s} {row['mode']:8s} "
            f"pen med {b['penetration_mm_median']:.2f} -> {a['penetration_mm_median']:.2f} mm, "
            f"max {b['penetration_mm_max']:.2f} -> {a['penetration_mm_max']:.2f} mm, "
            f"F1 {b['contact_f1']} -> {a['contact_f1']}, "
            f"progress {b.get('replay_progress')} -> {a.get('replay_progress')}"
        )
    return 0


def register_bench(bench_subparsers: argparse._SubParsersAction) -> None:
    """Add ``bench retarget-quality``."""
    b = bench_subparsers.add_parser(
        "retarget-quality",
        help="penetration, contact F1, tracking and replay before / after refine or object-aware retargeting",
        description="Per clip: a clip without human data is refined; a clip with a human/ group (written by "
        "'contrack retarget') is retargeted again object-aware and with --no-object. Both versions are measured "
        "the same way: penetration (meshes and hulls), kinematic contact P/R/F1 against the contact annotation, "
        "palm and fingertip errors, frames/s of the per-frame IK, and the zero-residual replay in simulation.",
    )
    b.add_argument("clips", nargs="+", metavar="CLIP", help="clip files (.h5)")
    b.add_argument("--smooth", action="store_true", help="also run the whole-clip program")
    b.add_argument("--no-replay", action="store_true", help="skip the simulated replay (kinematic figures only)")
    b.add_argument("--json", action="store_true", help="print one JSON line")
    b.set_defaults(func=_bench)


__all__ = ["register", "register_bench"]
