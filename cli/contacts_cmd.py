"""``contrack contacts CLIP`` and ``contrack bench contacts``.

``contacts``: segment contacts (15) from the clip's MANO vertices, or the stored ones of a release clip, and
the link-group targets (10) built from them; written atomically in place or to ``--out``. Given a dataset
folder, every clip whose contacts are missing, stale or failed (:mod:`contrack.experiments.dataset_stages`).

``bench contacts``: the exact contact query against brute force on release meshes
(:mod:`contrack.contacts.bench`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from contrack.cli.batch_args import add_parallel_arguments, parallel_from_args, report_counts
from contrack.contacts.bench import BRUTE_SECONDS, MANO_VERTICES, bench_contacts
from contrack.contacts.mesh_query import DEFAULT_MAX_EDGE
from contrack.contacts.stage import annotate_clip
from contrack.core.argtypes import POSITIVE_FLOAT
from contrack.core.errors import UserError
from contrack.core.outputs import check_output
from contrack.datasets.clip import DEFAULT_CONTACT_THRESHOLD, read_clip, write_clip
from contrack.datasets.dataset_index import is_dataset

# ---- contrack contacts -------------------------------------------------------------------------------


def _contacts_batch(args: argparse.Namespace) -> int:
    """``contacts DATASET``: every retarget-done clip whose contacts are missing, stale or failed."""
    from contrack.experiments.dataset_stages import contacts_dataset

    if args.out is not None:
        raise UserError(f"{args.out}: --out: given with a dataset folder (its clips are updated in place)")
    counts = contacts_dataset(
        args.clip,
        threshold=args.threshold,
        embodiment=args.embodiment,
        pattern=args.match,
        redo=args.redo,
        parallel=parallel_from_args(args),
    )
    return report_counts(counts, "contacts", args.clip)


def _contacts(args: argparse.Namespace) -> int:
    if is_dataset(args.clip):
        return _contacts_batch(args)
    path = Path(args.clip)
    # updating CLIP in place (atomically) is the stage's design, so --out CLIP is allowed and means the same
    out = check_output(args.out if args.out else path)
    clip = read_clip(path)
    out_clip, report = annotate_clip(clip, threshold=args.threshold, embodiment=args.embodiment, max_edge=args.max_edge)
    write_clip(out_clip, out)
    if args.json:
        print(
            json.dumps(
                {
                    "clip": str(path),
                    "out": str(out),
                    "source": report.source,
                    "frames": report.num_frames,
                    "hands": report.hands,
                    "objects": report.num_objects,
                    "threshold": report.threshold,
                    "segment_occupancy": report.segment_occupancy,
                    "link_occupancy": report.link_occupancy,
                    "pair_fps": report.pair_fps,
                    "notes": report.notes,
                }
            )
        )
    else:
        print(report.format())
        print(f"  wrote {out}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "contacts",
        help="segment contacts (5 mm, from MANO vertices) and XHAND1 link-group targets",
        description="With MANO vertices in the clip (human/<h>/vertices): every vertex within THRESHOLD of an "
        "object surface (exact unsigned distance) is in contact; a finger segment is in contact when any of its "
        "vertices is, at the mean of those vertices (object frame). Without MANO (release clips) the stored "
        "segment contacts are kept. Then the 10 link groups (c = max, y = sum(c y) / max(sum c, 1)) are written "
        "to link_contacts/.",
    )
    p.add_argument("clip", metavar="CLIP|DATASET", help="clip file (.h5), or a dataset folder (all its clips)")
    p.add_argument("--out", help="write here instead of updating CLIP in place")
    p.add_argument(
        "--threshold",
        type=POSITIVE_FLOAT,
        default=None,
        help=f"contact distance in m (default {DEFAULT_CONTACT_THRESHOLD})",
    )
    p.add_argument("--embodiment", default=None, help="link-group table (default: the clip's, else xarm7_xhand)")
    p.add_argument("--max-edge", type=POSITIVE_FLOAT, default=DEFAULT_MAX_EDGE, help=argparse.SUPPRESS)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    add_parallel_arguments(p)
    p.set_defaults(func=_contacts)


# ---- contrack bench contacts -------------------------------------------------------------------------


def _bench(args: argparse.Namespace) -> int:
    summary = bench_contacts(args.frames, args.bruteforce_frames, args.threshold)
    results, pinned = summary["meshes"], summary["single_core"]
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"contacts bench: {MANO_VERTICES} points/frame, threshold {args.threshold} m, {pinned}")
    for name, r in results.items():
        print(
            f"  {name:24s} {r['faces']:7d} faces: accelerated {r['fps_bvh']:7.0f} frames/s "
            f"(per-frame calls {r['fps_bvh_per_frame_calls']:.0f}), brute force {r['fps_bruteforce']:.2f} frames/s "
            f"on {r['bruteforce_frames']} frames; max |diff| {r['max_abs_diff_m']:.1e} m; "
            f"disagreements {r['label_disagreements']} (labels) / {r['distance_label_disagreements']} (distances)"
        )
    print(f"  worst: {summary['fps_bvh']:.0f} frames/s per pair, {summary['label_disagreements']} disagreements")
    return 0


def register_bench(bench_subparsers: argparse._SubParsersAction) -> None:
    p = bench_subparsers.add_parser(
        "contacts",
        help="frames/s of the exact 5 mm contact query vs brute force on release meshes",
        description="Accelerated exact contact query vs brute force on the largest release mesh and the coarse "
        "ARCTIC box part (778 points per frame, one core). Reads ../shared/reference/clips/xhand.",
    )
    p.add_argument("--json", action="store_true", help="print one JSON line")
    p.add_argument("--frames", type=int, default=360, help="frames timed with the accelerated query (default 360)")
    p.add_argument(
        "--bruteforce-frames",
        type=int,
        default=0,
        help=f"frames checked by brute force (default: as many as fit in {BRUTE_SECONDS:g} s per mesh, at least 2)",
    )
    p.add_argument("--threshold", type=POSITIVE_FLOAT, default=DEFAULT_CONTACT_THRESHOLD, help="contact distance in m")
    p.set_defaults(func=_bench)
