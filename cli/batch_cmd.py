"""``contrack bench batch``: retarget + contacts over N generated sequences with 1 and W local workers and a
local Ray (:mod:`contrack.experiments.batch_bench`); one JSON line."""

from __future__ import annotations

import argparse
import json
import sys

from contrack.cli.retarget_cmd import parse_frames
from contrack.core.argtypes import POSITIVE_INT


def _bench(args: argparse.Namespace) -> int:
    from contrack.experiments.batch_bench import bench_batch

    frames = parse_frames(args.frames)
    record = bench_batch(
        args.sequences,
        frames or (0, None),
        args.workers,
        ray=not args.no_ray,
        log=lambda line: print(line, file=sys.stderr, flush=True),
    )
    print(json.dumps(record))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """No top-level command: the benchmark is ``contrack bench batch``."""


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser(
        "batch",
        help="batch retarget + contacts: 1 vs W local workers vs a local Ray (one JSON line)",
        description=__doc__,
    )
    p.add_argument("--sequences", type=POSITIVE_INT, default=20, help="synthetic GRAB sequences (default 20)")
    p.add_argument("--frames", default="0:120", metavar="A:B", help="frames of each sequence (default 0:120)")
    p.add_argument("--workers", type=POSITIVE_INT, default=2, help="workers of the parallel runs (default 2)")
    p.add_argument("--no-ray", action="store_true", help="leave out the Ray run (Ray not installed)")
    p.add_argument("--json", action="store_true", help="print one JSON line (the only output; accepted for symmetry)")
    p.set_defaults(func=_bench)


__all__ = ["register", "register_bench"]
