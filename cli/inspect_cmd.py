"""``contrack inspect CLIP`` and ``contrack stats CLIP...``."""

from __future__ import annotations

import argparse
import json
import sys

from contrack.core.errors import ValidationError
from contrack.datasets.clip import read_clip
from contrack.datasets.stats import clip_stats, format_stats_table
from contrack.datasets.summary import clip_summary, format_summary
from contrack.datasets.validate import validate_clip_file


def _inspect(args: argparse.Namespace) -> int:
    violations = validate_clip_file(args.clip)
    if violations:
        for v in violations:
            print(v, file=sys.stderr)
        print(f"{args.clip}: INVALID ({len(violations)} problem{'s' if len(violations) > 1 else ''})", file=sys.stderr)
        return 1
    summary = clip_summary(read_clip(args.clip, validate=False))
    if args.json:
        print(json.dumps({**summary, "valid": True}))
    else:
        print(format_summary(summary))
        print("valid     yes")
    return 0


def _stats(args: argparse.Namespace) -> int:
    rows = []
    for path in args.clips:
        try:
            rows.append(clip_stats(read_clip(path)))
        except ValidationError as exc:
            for v in exc.violations:
                print(v, file=sys.stderr)
            return 1
    if args.json:
        print(json.dumps([r.as_dict() for r in rows]))
    else:
        print(format_stats_table(rows))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="summarise and fully validate a clip file")
    p.add_argument("clip", help="clip file (.h5)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_inspect)

    p = sub.add_parser(
        "stats",
        help="benchmark statistics per clip (the paper's Table 1 columns)",
        description="One row per clip: dataset, clip, duration, hands, articulated, max object displacement, "
        "end-to-end rotation, contact occupancy. Definitions: contrack.datasets.stats (README).",
    )
    p.add_argument("clips", nargs="+", help="clip files (.h5)")
    p.add_argument("--json", action="store_true", help="print a JSON list of rows")
    p.set_defaults(func=_stats)
