"""``contrack inspect CLIP...`` and ``contrack stats CLIP...``.

Both check every file given and report every problem of every invalid one (not only the first file's),
then exit with code 1 when any file was invalid. Given one dataset folder, every clip of its index
(:mod:`contrack.datasets.dataset_report`); exit code 1 when any clip failed.
"""

from __future__ import annotations

import argparse
import json
import sys

from contrack.core.errors import UserError, ValidationError
from contrack.datasets.clip import read_clip
from contrack.datasets.dataset_index import is_dataset
from contrack.datasets.dataset_report import (
    dataset_rows,
    dataset_totals,
    format_inspection,
    format_rows,
    inspect_dataset,
    rows_csv,
)
from contrack.datasets.stats import clip_stats, format_stats_table
from contrack.datasets.summary import clip_summary, format_summary
from contrack.datasets.validate import validate_clip_file


def _report_invalid(path: str, violations: list) -> None:
    for v in violations:
        print(v, file=sys.stderr)
    print(f"{path}: INVALID ({len(violations)} problem{'s' if len(violations) > 1 else ''})", file=sys.stderr)


def _dataset(args: argparse.Namespace) -> str | None:
    """The dataset folder given as the only argument, else None (clip files)."""
    if len(args.clips) == 1 and is_dataset(args.clips[0]):
        return args.clips[0]
    return None


def _inspect_dataset(args: argparse.Namespace, folder: str) -> int:
    report = inspect_dataset(folder)
    print(json.dumps(report) if args.json else format_inspection(report))
    return 1 if report["failed"] else 0


def _stats_dataset(args: argparse.Namespace, folder: str) -> int:
    rows = dataset_rows(folder)
    if args.json:
        print(json.dumps({"clips": rows, "totals": dataset_totals(rows)}))
    elif args.csv:
        sys.stdout.write(rows_csv(rows))
    else:
        print(format_rows(rows))
    return 1 if any(r["status"] != "ok" for r in rows) else 0


def _inspect(args: argparse.Namespace) -> int:
    """Validate every clip given; summarise the valid ones, report every problem of every invalid one."""
    folder = _dataset(args)
    if folder is not None:
        return _inspect_dataset(args, folder)
    payload, bad = [], 0
    for i, path in enumerate(args.clips):
        violations = validate_clip_file(path)
        if violations:
            _report_invalid(path, violations)
            bad += 1
            payload.append({"clip": path, "valid": False, "problems": [str(v) for v in violations]})
            continue
        summary = clip_summary(read_clip(path, validate=False))
        payload.append({**summary, "valid": True})
        if not args.json:
            print(("\n" if i else "") + format_summary(summary))
            print("valid     yes")
    if args.json and (len(args.clips) > 1 or not bad):
        print(json.dumps(payload if len(args.clips) > 1 else payload[0]))
    if bad and len(args.clips) > 1:
        print(f"{bad} of {len(args.clips)} clips are invalid", file=sys.stderr)
    return 1 if bad else 0


def _stats(args: argparse.Namespace) -> int:
    """One row per valid clip; every problem of every invalid clip on stderr (then exit code 1)."""
    folder = _dataset(args)
    if folder is not None:
        return _stats_dataset(args, folder)
    if args.csv:
        raise UserError("--csv: only for a dataset folder (expected contrack stats DATASET --csv)")
    rows, bad = [], 0
    for path in args.clips:
        try:
            rows.append(clip_stats(read_clip(path)))
        except ValidationError as exc:
            _report_invalid(path, exc.violations)
            bad += 1
        except UserError as exc:
            print(f"{path}: {exc}", file=sys.stderr)
            bad += 1
    if args.json:
        print(json.dumps([r.as_dict() for r in rows]))
    elif rows:
        print(format_stats_table(rows))
    if bad:
        print(
            f"{bad} of {len(args.clips)} clips are invalid{'; the table has the others' if rows else ''}",
            file=sys.stderr,
        )
    return 1 if bad else 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="summarise and fully validate clip files (every problem of every file)")
    p.add_argument(
        "clips", nargs="+", metavar="CLIP", help="clip files (.h5), or one dataset folder (every clip, the failures)"
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print the summary as JSON (a list with 'valid' and 'problems' when several clips are given)",
    )
    p.set_defaults(func=_inspect)

    p = sub.add_parser(
        "stats",
        help="benchmark statistics per clip (the paper's Table 1 columns)",
        description="One row per clip: dataset, clip, duration, hands, articulated, max object displacement, "
        "end-to-end rotation, contact occupancy. Definitions: contrack.datasets.stats (README).",
    )
    p.add_argument("clips", nargs="+", help="clip files (.h5), or one dataset folder (a row per clip plus totals)")
    p.add_argument("--json", action="store_true", help="print a JSON list of rows (dataset: rows and totals)")
    p.add_argument("--csv", action="store_true", help="dataset folder: print CSV, the totals as the last row")
    p.set_defaults(func=_stats)
