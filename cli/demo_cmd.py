"""``contrack demo``: the whole chain on built-in data, end to end, in minutes on a laptop CPU.

The demo runs every stage in pipeline order on a clip it generates itself (a synthetic GRAB-layout
hand-over of a cube): synthetic data, retargeting, contacts, inspection, replay, a short ConTrack training
run, the sampling baseline, evaluation side by side, the real-robot CSV export and a rendered video.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from contrack.cli.main import main as contrack_main
from contrack.core.outputs import check_output


@dataclass
class DemoContext:
    out: Path
    clip: Path
    updates: int = 150

    @property
    def run(self) -> Path:
        return self.out / "run"

    @property
    def spider(self) -> Path:
        return self.out / "spider.h5"

    @property
    def data(self) -> Path:
        return self.out / "synthetic_grab"


@dataclass(frozen=True)
class DemoStep:
    name: str
    run: Callable[[DemoContext], None]


def _run(*argv: str) -> None:
    print(f"$ contrack {' '.join(argv)}", flush=True)
    code = contrack_main(list(argv))
    if code in (130, 143):  # stopped by SIGINT / SIGTERM (the command said what it saved)
        raise SystemExit(code)
    if code != 0:
        raise SystemExit(f"demo: 'contrack {' '.join(argv)}' failed with exit code {code}")


SEQUENCE = "grab/s1/cubesmall_pass_1.npz"
"""The demo's clip: a generated bimanual hand-over of a 6 cm cube in the GRAB layout."""


def _synth(ctx: DemoContext) -> None:
    _run("synth", "grab", "--out", str(ctx.data), "--force")


def _retarget(ctx: DemoContext) -> None:
    _run("retarget", "grab", str(ctx.data / SEQUENCE), "--mano-dir", str(ctx.data / "mano"), "--out", str(ctx.clip))


def _contacts(ctx: DemoContext) -> None:
    _run("contacts", str(ctx.clip))


def _inspect(ctx: DemoContext) -> None:
    _run("inspect", str(ctx.clip))


def _stats(ctx: DemoContext) -> None:
    _run("stats", str(ctx.clip))


def _fk(ctx: DemoContext) -> None:
    _run("robot", "fk", str(ctx.clip), "--frame", "0")


def _replay(ctx: DemoContext) -> None:
    _run("replay", str(ctx.clip))


def _train(ctx: DemoContext) -> None:
    # A CPU-sized run: 64 envs, a smaller initial action std than the release's 1.0 (faster progress
    # with 64 instead of 8000 envs), evaluation every 50 updates (run/eval_curve.csv, run/plots/).
    # --overwrite: an earlier demo's run is replaced (only the files a run writes are deleted)
    _run(
        "train",
        str(ctx.clip),
        "--out",
        str(ctx.run),
        "--updates",
        str(ctx.updates),
        "--init-std",
        "0.5",
        "--eval-every",
        "50",
        "--overwrite",
    )


def _spider(ctx: DemoContext) -> None:
    # A smaller sampling budget than the default (128 x 16) keeps the demo short.
    _run("spider", str(ctx.clip), "--out", str(ctx.spider), "--samples", "64", "--iterations", "8", "--no-progress")


def _eval(ctx: DemoContext) -> None:
    from contrack.evaluation.trajectory_eval import evaluate_trajectory
    from contrack.train.evaluate_run import compare_with_replay, format_comparison

    policy, replay = compare_with_replay(ctx.run)
    print(f"$ contrack eval {ctx.run}; contrack eval {ctx.spider}   (next to the reference replay)")
    print(format_comparison([policy, evaluate_trajectory(ctx.spider), replay]))


def _export(ctx: DemoContext) -> None:
    # The policy adds residuals to a reference retargeted at the xArm's velocity limits, so it can exceed
    # them by a hair: play the commands 20 % slower for the real robot.
    _run("export-real", str(ctx.run), "--out", str(ctx.out / "csv"), "--slowdown", "1.2")


def _render(ctx: DemoContext) -> None:
    _run("render", str(ctx.run), "--out", str(ctx.out / "policy.mp4"))


STEPS: list[DemoStep] = [
    DemoStep("synthetic GRAB data", _synth),
    DemoStep("retarget", _retarget),
    DemoStep("contacts", _contacts),
    DemoStep("inspect", _inspect),
    DemoStep("stats", _stats),
    DemoStep("robot fk", _fk),
    DemoStep("replay (reference in simulation)", _replay),
    DemoStep("train (ConTrack, short CPU run)", _train),
    DemoStep("spider (sampling baseline, no learning)", _spider),
    DemoStep("eval (ConTrack policy, spider, reference replay)", _eval),
    DemoStep("export-real (policy, CSV per arm)", _export),
    DemoStep("render (policy rollout)", _render),
]


def _demo(args: argparse.Namespace) -> int:
    out = check_output(args.out, kind="folder")
    out.mkdir(parents=True, exist_ok=True)
    ctx = DemoContext(out=out, clip=out / "demo_clip.h5", updates=args.updates)
    timings = {}
    for i, step in enumerate(STEPS, 1):
        print(f"\n=== [{i}/{len(STEPS)}] {step.name} ===", flush=True)
        start = time.perf_counter()
        step.run(ctx)
        timings[step.name] = round(time.perf_counter() - start, 2)
    print("\n=== demo finished ===")
    print("stage timings (s): " + json.dumps(timings))
    print(f"outputs in {out}/")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the whole chain on built-in data (minutes on a CPU)")
    p.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    p.add_argument(
        "--updates",
        type=int,
        default=150,
        help="PPO updates of the demo's training run (default 150, ~2 min on 2 cores)",
    )
    p.set_defaults(func=_demo)
