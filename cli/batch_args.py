"""The flags every batch command shares (``--workers``, ``--ray``, ``--redo``, ``--match``) and its summary.

A batch command prints one line per failed clip and a count line on stderr, and exits with code 1 when
any clip failed (docs/datasets.md#batch).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from contrack.core.argtypes import POSITIVE_INT


def add_parallel_arguments(p: argparse.ArgumentParser, match: bool = True, redo: bool = True) -> None:
    """Add the batch flags to ``p``."""
    g = p.add_argument_group("batch (a dataset folder)")
    g.add_argument(
        "--workers",
        type=POSITIVE_INT,
        default=None,
        metavar="N",
        help="local worker processes (default: the usable cores); each gets cores / N threads",
    )
    g.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="run the tasks on Ray: a cluster's ADDRESS (e.g. auto, or head:6379), or a local Ray with "
        "--workers CPUs when no ADDRESS is given (pip install -e '.[cluster]')",
    )
    if redo:
        g.add_argument("--redo", action="store_true", help="redo clips whose inputs and settings are unchanged")
    if match:
        g.add_argument("--match", metavar="GLOB", help="only sequences whose id matches GLOB (e.g. 's1/*pass*')")
    g.add_argument("--no-bar", action="store_true", help="no progress bar (done / skipped / failed, ETA)")


def parallel_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~contrack.experiments.dataset_stages.Parallel` of the flags."""
    from contrack.experiments.batch import Parallel

    return Parallel(workers=args.workers, ray=args.ray, progress=not args.no_bar)


def report_counts(counts: Any, what: str, where: str) -> int:
    """Print the failures and the counts of a batch (stderr); exit code 1 when any task failed."""
    for key, error in counts.failures:
        print(f"{key}: failed: {error}", file=sys.stderr)
    print(
        f"{what} {where}: {counts.done} done, {counts.skipped} skipped (up to date), {counts.failed} failed "
        f"in {counts.seconds:.1f} s",
        file=sys.stderr,
    )
    return 1 if counts.failed else 0


__all__ = ["add_parallel_arguments", "parallel_from_args", "report_counts"]
