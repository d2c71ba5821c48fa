"""``contrack bench report CLIP... --methods replay,spider,contrack,...``: the paper's main table."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from contrack.cli.train_cmd import perturbation_from_args
from contrack.core import config_tree
from contrack.core.argtypes import POSITIVE_FLOAT
from contrack.core.atomic import write_text_atomic
from contrack.core.errors import UserError
from contrack.core.outputs import check_output
from contrack.core.versions import physics_versions
from contrack.evaluation.perturbation_config import EvalTree
from contrack.train.config import DEVICE_CHOICES


def _runs_report(args: argparse.Namespace, runs: str) -> int:
    """``bench report RUNS``: the table over the evaluations of a runs folder (contrack train DATASET)."""
    from contrack.experiments.dataset_runs import runs_report

    report = runs_report(runs)
    payload = {**report.as_json(), **physics_versions()}
    write_text_atomic(Path(runs) / "report.json", json.dumps(payload, indent=2) + "\n")
    write_text_atomic(Path(runs) / "report.md", report.markdown() + "\n")
    print(json.dumps(payload) if args.json else report.markdown())
    return 0


def _report(args: argparse.Namespace) -> int:
    from contrack.experiments.dataset_runs import is_runs_folder
    from contrack.experiments.report import Budget, build_report, check_methods, write_scatter

    if len(args.clips) == 1 and is_runs_folder(args.clips[0]):
        return _runs_report(args, args.clips[0])

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if not methods:
        raise UserError(
            "--methods: give at least one method (replay, spider, contrack, maniptrans, dexmachina, or a variant)"
        )
    check_methods(methods)
    if args.minutes is not None and args.minutes <= 0:
        raise UserError(f"--minutes: {args.minutes:g}, expected a positive number of minutes")
    updates = args.updates if args.updates is not None else (UNCAPPED if args.minutes else 200)
    budget = Budget(
        updates=updates,
        minutes=args.minutes or 0.0,
        envs=args.envs,
        seed=args.seed,
        spider_samples=args.spider_samples,
        spider_iterations=args.spider_iterations,
        checkpoint=args.checkpoint,
        eval_every=args.eval_every,
        train_overrides={
            ("run", "device"): args.device,
            **({("ppo", "init_std"): args.init_std} if args.init_std is not None else {}),
        },
    )
    results = check_output(args.results, args.clips, flag="--results", kind="folder")
    for name in ("report.json", "report.md", "scatter.png"):
        check_output(results / name, args.clips, flag="--results")
    from contrack.train.interrupt import TrainingInterrupted

    try:
        report = build_report(
            [Path(c) for c in args.clips],
            methods,
            results,
            budget,
            args.run_missing,
            log=lambda s: print(s, file=sys.stderr),
            overwrite=args.overwrite,
            perturb=perturbation_from_args(args, {"perturb_episodes": ("perturb", "episodes")}),
        )
    except TrainingInterrupted as exc:
        again = "run the same contrack bench report command again (the interrupted run continues)"
        raise exc.with_hint(again, again) from None
    payload = {**report.as_json(), **physics_versions()}
    write_text_atomic(results / "report.json", json.dumps(payload, indent=2) + "\n")
    write_text_atomic(results / "report.md", report.markdown() + "\n")
    if report.rows:
        write_scatter(report.rows, results / "scatter.png")
    if args.json:
        print(json.dumps(payload))
    else:
        print(report.markdown())
        print(f"wrote {results / 'report.md'}, report.json and scatter.png", file=sys.stderr)
    return 0


UNCAPPED = 10**9
"""``--updates`` of a run under ``--minutes`` when none is given: the clock stops it."""


def register(sub: argparse._SubParsersAction) -> None:
    """No top-level command: the report is ``contrack bench report``."""


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser(
        "report",
        help="the paper's main table (mean +- std over clips) from runs on disk, or run now with a budget",
        description="Rows: methods; columns: progress, object position / rotation error, finger error, contact F1, "
        "contact point error (mean +- std over clips), then a per-clip table with the minutes each result used, "
        "and RESULTS/scatter.png (progress against contact F1). Results are read from --results (replay/<clip>.json, "
        "<method>/<clip>/ run folders, spider/<clip>.traj.h5); with --run-missing the missing ones are computed "
        "with the budget flags and stored there.",
    )
    p.add_argument(
        "clips",
        nargs="+",
        help="clip files (.h5), or one runs folder (contrack train DATASET --out RUNS: mean +- std over its "
        "clips x seeds per method, RUNS/report.md and report.json; the other flags do not apply)",
    )
    p.add_argument(
        "--methods",
        default="replay,spider,contrack",
        help="comma-separated: replay, spider, spider-contact, contrack, contrack-plan (ConTrack trained on "
        "spider-contact's trajectory, --plan), contrack-object-plan (on spider's), maniptrans, dexmachina, or an "
        "ablation variant "
        "(default: replay,spider,contrack)",
    )
    p.add_argument(
        "--minutes",
        type=POSITIVE_FLOAT,
        default=None,
        help="wall-clock budget of every trained method per clip (--max-minutes; --updates then only caps it); "
        "the minutes each result used are recorded",
    )
    p.add_argument(
        "--perturb",
        action="store_true",
        help="also a perturbed table: every result found evaluated in seeded perturbed episodes "
        "(docs/evaluation.md#perturbed-evaluation; the seed is --set perturb.seed=S)",
    )
    p.add_argument(
        "--perturb-episodes", type=int, default=None, metavar="N", help="with --perturb: episodes per result (8)"
    )
    p.add_argument("--results", default="bench_results", help="results folder (default: bench_results)")
    p.add_argument("--run-missing", action="store_true", help="compute results that are not on disk (budget below)")
    p.add_argument(
        "--updates",
        type=int,
        default=None,
        help="training updates per missing run (default 200; with --minutes: no cap but the clock)",
    )
    p.add_argument("--envs", type=int, default=64, help="training envs per missing run (default 64)")
    p.add_argument(
        "--init-std",
        type=POSITIVE_FLOAT,
        default=None,
        help="initial action std of missing runs (default: the trainer's)",
    )
    p.add_argument(
        "--spider-samples", type=int, default=128, help="samples per iteration of missing spider runs (default 128)"
    )
    p.add_argument(
        "--spider-iterations", type=int, default=16, help="iterations per window of missing spider runs (default 16)"
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="with --run-missing: train unfinished runs again from scratch "
        "instead of continuing them (needed when their settings differ from the budget)",
    )
    p.add_argument(
        "--device",
        choices=DEVICE_CHOICES,
        default="cpu",
        help="learner device of missing training runs (default cpu)",
    )
    p.add_argument(
        "--checkpoint",
        choices=("last", "best"),
        default="last",
        help="which checkpoint of every trained run is reported: last (default) or best (its best periodic "
        "evaluation; missing runs then train with --eval-every)",
    )
    p.add_argument(
        "--eval-every",
        type=int,
        default=50,
        metavar="K",
        help="with --checkpoint best: the periodic evaluation of missing runs, every K updates (default 50)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    config_tree.add_arguments(p, EvalTree, {}, set_help="with --perturb, e.g. --set perturb.seed=1")
    p.set_defaults(func=_report)
