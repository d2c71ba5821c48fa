"""``contrack retarget grab|arctic|keypoints ... --out CLIP`` and ``contrack bench retarget``.

``retarget``: human hand-object motion (GRAB ``.npz``, ARCTIC ``.mano.npy``, or a keypoint ``.npz``) ->
a clip file for the xArm7 + XHAND1 arms (:mod:`contrack.retarget.pipeline`): per-frame IK (mink, or
``--solver placo``), object-aware by default (hand kept out of the objects' hulls, link groups pulled to
the human's 5 mm contacts; ``--no-object`` turns that off), optionally refined over the whole clip
(``--smooth``, casadi + IPOPT), with per-frame diagnostics stored under ``robot/diagnostics/`` and
summarised on the terminal. With ``--root ROOT --all`` (or ``--match GLOB``) and ``--out DATASET``: every
sequence of the root into a dataset folder, in parallel, cached and resumable
(:mod:`contrack.experiments.dataset_stages`). Every field of
:class:`contrack.retarget.config.RetargetSettings` can be overridden with ``--set PATH=VALUE``
(:mod:`contrack.core.config_tree`): the IK's by name (``--set tip_cost=2``), the whole-clip program's under
``smooth.`` (``--set smooth.acceleration_cost=1e-4``, which implies ``--smooth``).

``bench retarget``: our frames/s and median fingertip error against dex-retargeting on the same release
fingertip targets, plus a 360-frame bimanual timing (:mod:`contrack.retarget.bench`); one JSON line with
``--json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from contrack.cli.batch_args import add_parallel_arguments, parallel_from_args, report_counts
from contrack.core import config_tree
from contrack.core.argtypes import NON_NEGATIVE_FLOAT, POSITIVE_FLOAT
from contrack.core.config_tree import Flag
from contrack.core.errors import UserError
from contrack.core.outputs import check_output
from contrack.retarget.config import SOLVERS, RetargetSettings

# ---- argument helpers --------------------------------------------------------------------------------


def parse_frames(text: str | None) -> tuple[int, int | None] | None:
    """``"A:B"`` -> (A, B), ``"A:"`` -> (A, None), ``":B"`` -> (0, B); None -> None."""
    if text is None:
        return None
    start, sep, end = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return int(start) if start.strip() else 0, int(end) if end.strip() else None
    except ValueError:
        raise UserError(f"--frames: '{text}' (expected START:END raw frames, END exclusive, e.g. 0:240)") from None


RETARGET_FLAGS: dict[config_tree.Path, Flag] = {
    ("hand_scale",): Flag(
        "hand-scale",
        "robot/human hand size (default: estimated per subject from the finger chains)",
        type=POSITIVE_FLOAT,
        metavar="S",
    ),
    ("solver",): Flag("solver", "per-frame IK backend", choices=SOLVERS),
    ("velocity_limit_scale",): Flag(
        "velocity-limit-scale",
        "joint speeds within K x the URDF velocity limits (0: off)",
        type=NON_NEGATIVE_FLOAT,
        metavar="K",
    ),
    ("base_y",): Flag("base-y", "bimanual arm bases at y = -M (right) / +M (left)", metavar="M"),
    ("object_aware",): Flag(
        "no-object",
        "ignore the objects: no clearance from their hulls, no contact targets (the IK of before issue 16); "
        "diagnostics still measure penetration and contacts (same as --set object_aware=false)",
        const=False,
    ),
}
"""Named flags of :class:`~contrack.retarget.config.RetargetSettings` fields (the rest: ``--set``)."""


def config_from_args(
    args: argparse.Namespace, base: RetargetSettings | None = None, flags: dict[config_tree.Path, Flag] = RETARGET_FLAGS
) -> tuple[Any, Any]:
    """The IK config and the smoothing config (None without ``--smooth`` or a ``smooth.*`` setting): ``base``
    (default: :class:`RetargetSettings`'s defaults) with the flags and ``--set`` items of ``args`` applied."""
    overrides = config_tree.given(args, RetargetSettings, flags)
    config, smooth = config_tree.replace(base or RetargetSettings(), overrides).split()
    use_smooth = args.smooth or any(path[0] == "smooth" for path in overrides)
    return config, smooth if use_smooth else None


# ---- the command -------------------------------------------------------------------------------------


def _read_motion(args: argparse.Namespace):
    frames = parse_frames(args.frames)
    if args.dataset == "grab":
        from contrack.datasets.grab import read_grab

        return read_grab(
            args.sequence, root=args.root, mano=args.mano_dir, frames=frames, ground=args.ground, force=args.force
        )
    if args.dataset == "arctic":
        from contrack.datasets.arctic import read_arctic

        return read_arctic(
            args.sequence,
            root=args.root,
            mano=args.mano_dir,
            frames=frames,
            ground=args.ground,
            fix_left=args.fix_left,
            force=args.force,
        )
    from contrack.datasets.keypoints import read_keypoints

    return read_keypoints(args.sequence, frames=frames, force=args.force)


def _input_paths(args: argparse.Namespace) -> list[Path]:
    """The files ``retarget`` reads: the sequence (resolved as its reader does) and the given MANO files."""
    if args.dataset == "grab":
        from contrack.datasets.grab import resolve_sequence

        paths = [resolve_sequence(args.sequence, args.root)[0]]
    elif args.dataset == "arctic":
        from contrack.datasets.arctic import resolve_sequence

        paths = list(resolve_sequence(args.sequence, args.root))
    else:
        paths = [Path(args.sequence)]
    mano = getattr(args, "mano_dir", None)
    if mano is not None:
        paths += sorted(Path(mano).glob("*.pkl")) if Path(mano).is_dir() else [Path(mano)]
    return paths


def _retarget_batch(args: argparse.Namespace) -> int:
    """``retarget grab|arctic --root ROOT --all|--match GLOB --out DATASET``: every sequence, one clip each."""
    from contrack.experiments.dataset_stages import RetargetJob, retarget_dataset

    if args.sequence is not None:
        raise UserError(f"{args.sequence}: SEQ: given with --all / --match (expected one sequence, or a batch)")
    if args.root is None:
        raise UserError("--root: required with --all / --match (the dataset folder to retarget)")
    out = check_output(args.out, [args.root], kind="folder", may_hold_inputs=False)
    config, smooth = config_from_args(args)
    frames = parse_frames(args.frames)

    def make_job(sequence: str, clip: str) -> RetargetJob:
        return RetargetJob(
            dataset=args.dataset,
            sequence=sequence,
            root=str(Path(args.root).resolve()),
            out=clip,
            config=config,
            smooth=smooth,
            mano=None if args.mano_dir is None else str(Path(args.mano_dir).resolve()),
            frames=frames,
            ground=args.ground,
            fix_left=bool(getattr(args, "fix_left", False)),
            force=bool(args.force),
        )

    counts = retarget_dataset(
        args.dataset,
        args.root,
        out,
        make_job,
        pattern=None if args.all else args.match,
        redo=args.redo,
        parallel=parallel_from_args(args),
    )
    return report_counts(counts, "retarget", str(out))


def _retarget(args: argparse.Namespace) -> int:
    from contrack.datasets.clip import write_valid_clip

    if getattr(args, "all", False) or getattr(args, "match", None) is not None:
        return _retarget_batch(args)
    if args.sequence is None:
        raise UserError("SEQ: missing (expected a sequence, or --all / --match GLOB with --root for a batch)")
    from contrack.retarget.diagnostics import format_summary
    from contrack.retarget.pipeline import retarget_motion

    check_output(args.out, [args.sequence, *_input_paths(args)])
    config, smooth = config_from_args(args)
    t0 = time.perf_counter()
    motion = _read_motion(args)
    quiet = args.json
    log = (lambda _line: None) if quiet else (lambda line: print(line, flush=True))
    log(
        f"read {motion.source} {motion.sequence_id}: {motion.n_frames} frames at {motion.fps:g} fps, "
        f"hands {', '.join(motion.sides)}, objects {', '.join(o.name for o in motion.objects) or 'none'}"
    )
    params = {
        "dataset": args.dataset,
        "input": str(args.sequence),
        "frames": args.frames,
        "mano_dir": getattr(args, "mano_dir", None),
        "force": bool(args.force),
    }
    result = retarget_motion(motion, config, smooth, log=log, stage_params=params)
    out = write_valid_clip(result.clip, Path(args.out))
    summary = result.diagnostics.summary()
    if args.json:
        print(
            json.dumps(
                {
                    "out": str(out),
                    "frames": motion.n_frames,
                    "hands": motion.sides,
                    "hand_scale": result.hand_scale,
                    "base_translation": result.placement.base_translation.tolist(),
                    "seconds": time.perf_counter() - t0,
                    **summary,
                }
            )
        )
    else:
        print(format_summary(summary))
        print(f"wrote {out} in {time.perf_counter() - t0:.1f} s")
    return 0


def _add_common(p: argparse.ArgumentParser, mano: bool) -> None:
    p.add_argument(
        "--out",
        required=True,
        metavar="CLIP",
        help="output clip file (.h5), written atomically; with --all / --match a dataset folder",
    )
    p.add_argument("--frames", metavar="A:B", help="raw frame range [A, B) of the sequence (default: all)")
    if mano:
        p.add_argument("--mano-dir", metavar="DIR", help="folder (or file) with MANO_RIGHT.pkl / MANO_LEFT.pkl")
        p.add_argument("--root", metavar="DIR", help="dataset root, when SEQ is an id like s1/cubesmall_pass_1")
    p.add_argument(
        "--smooth", action="store_true", help="refine the per-frame result with one whole-clip program (casadi + IPOPT)"
    )
    config_tree.add_arguments(
        p, RetargetSettings, RETARGET_FLAGS, set_help="e.g. --set tip_cost=2, --set smooth.acceleration_cost=1e-4"
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary line instead of the table")
    p.add_argument(
        "--force",
        action="store_true",
        help="accept implausible input: frame rate outside (1, 1000] Hz, hands / objects more than a few "
        "metres from the origin or each other, a mesh in millimetres (ARCTIC: an object in metres); "
        "a result that is not a valid clip is still not written",
    )


def _add_batch(p: argparse.ArgumentParser) -> None:
    p.add_argument("--all", action="store_true", help="every sequence under --root, into the dataset folder --out")
    add_parallel_arguments(p)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``retarget grab|arctic|keypoints`` to the ``contrack`` command line."""
    p = subparsers.add_parser(
        "retarget",
        help="human hand-object motion -> robot clip (mink IK; --smooth, --solver placo)",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    sub = p.add_subparsers(dest="dataset", metavar="DATASET")
    p.set_defaults(func=lambda _args: (p.print_help(), 2)[1])

    g = sub.add_parser("grab", help="a GRAB sequence (.npz)")
    g.add_argument("sequence", metavar="SEQ", nargs="?", help="GRAB sequence .npz (or an id under --root)")
    _add_common(g, mano=True)
    _add_batch(g)
    g.add_argument(
        "--ground",
        choices=("object", "table", "none"),
        default="object",
        help="z = 0 at the object's lowest point at the first frame (default), the table top, or no shift",
    )
    g.set_defaults(func=_retarget)

    a = sub.add_parser("arctic", help="an ARCTIC sequence (.mano.npy + .object.npy)")
    a.add_argument(
        "sequence", metavar="SEQ", nargs="?", help="ARCTIC .mano.npy (or an id like s01/box_use_01 under --root)"
    )
    _add_common(a, mano=True)
    _add_batch(a)
    a.add_argument(
        "--ground",
        choices=("object", "none"),
        default="object",
        help="z = 0 at the object's lowest point at the first frame (default) or ARCTIC's own frame",
    )
    a.add_argument("--fix-left", action="store_true", help="apply the left-hand MANO shapedirs fix")
    a.set_defaults(func=_retarget)

    k = sub.add_parser("keypoints", help="a keypoint file (.npz: 21 keypoints + wrist pose per hand)")
    k.add_argument("sequence", metavar="FILE", help="keypoint .npz (format: contrack.datasets.keypoints)")
    _add_common(k, mano=False)
    k.set_defaults(func=_retarget)


# ---- the bench ---------------------------------------------------------------------------------------


def _bench(args: argparse.Namespace) -> int:
    from contrack.retarget.bench import run_bench

    log = (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else print
    record = run_bench(args.clip, args.hand, repeats=args.repeats, log=log)
    if args.json:
        print(json.dumps(record))
    else:
        keys = (
            "ours_fps",
            "ours_tip_err_mm",
            "peer_fps",
            "peer_tip_err_mm",
            "peer_default_fps",
            "peer_default_tip_err_mm",
            "bimanual_frames",
            "bimanual_seconds",
            "peer_ftol_abs",
            "fps_ratio_ours_over_peer",
            "meets_tip_target",
            "meets_fps_target",
            "meets_bimanual_target",
        )
        for key in keys:
            value = record[key]
            print(f"{key:28s} {value:.5g}" if isinstance(value, float) else f"{key:28s} {value}")
    return 0


def register_bench(bench_subparsers: argparse._SubParsersAction) -> None:
    """Add ``bench retarget``."""
    from contrack.retarget.bench import DEFAULT_CLIP

    b = bench_subparsers.add_parser(
        "retarget",
        help="our IK vs dex-retargeting on release fingertip targets; bimanual timing",
        description="Hand-only fingertip retargeting of one release hand (exact FK targets): our frames/s and "
        "median tip error against dex-retargeting at its defaults and tightened until its error is no larger "
        "than ours, on one core; then a 360-frame bimanual arm + hand clip. Needs ../shared (or "
        "CONTRACK_SHARED) and the dex_retargeting package.",
    )
    b.add_argument("--clip", default=DEFAULT_CLIP, help=f"release clip name part (default {DEFAULT_CLIP})")
    b.add_argument("--hand", choices=("left", "right"), default="right", help="which hand (default right)")
    b.add_argument("--repeats", type=int, default=3, help="timed repeats, median reported (default 3)")
    b.add_argument("--json", action="store_true", help="print one JSON line")
    b.set_defaults(func=_bench)


__all__ = ["RETARGET_FLAGS", "parse_frames", "register", "register_bench"]
