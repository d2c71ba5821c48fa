"""``contrack spider CLIP --out TRAJ``: the SPIDER-like sampling baseline (:mod:`contrack.baselines.spider`).

Optimises joint targets for the clip in physics (receding horizon, annealed sampling, virtual object or
contact guidance annealed to zero, optionally over randomised physics groups), writes the trajectory file
(method ``spider``, ``spider-contact``, or ``spider-noguide`` with ``--no-guidance``) and prints its
evaluation metrics next to the reference replay's (both re-simulated from the reference frame-0 state with
gain 0; the trajectory's are what ``contrack eval TRAJ`` reports).

Every field of :class:`~contrack.baselines.config.SpiderConfig` is reachable with ``--set PATH=VALUE``
(:mod:`contrack.core.config_tree`, e.g. ``--set sampling.temperature=0.2``, ``--set cost.obj_rot=0.5``);
the common ones have flags (:data:`SPIDER_FLAGS`). The whole config is recorded in the trajectory's
``params["config"]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from contrack.baselines.config import AGGREGATES, COMMIT_RULES, GUIDANCE_MODES, SpiderConfig, with_arm_scale
from contrack.cli.sim_cmd import add_physics_argument, format_value, physics_env_config
from contrack.core import config_tree
from contrack.core.argtypes import NON_NEGATIVE_FLOAT, POSITIVE_FLOAT
from contrack.core.config_tree import Flag
from contrack.core.errors import UserError
from contrack.core.outputs import check_output
from contrack.evaluation.metrics import METRIC_KEYS

SPIDER_FLAGS: dict[config_tree.Path, Flag] = {
    ("sampling", "num_samples"): Flag("samples", "samples (= parallel envs) per iteration"),
    ("sampling", "max_iterations"): Flag("iterations", "max optimiser iterations per replanning window"),
    ("threads",): Flag("threads", "rollout threads (0: all cores)"),
    ("guidance", "gain"): Flag(
        "guidance-gain", "guidance gain g0 of iteration 0, 1/s^2 per unit mass", type=NON_NEGATIVE_FLOAT
    ),
    ("guidance", "mode"): Flag(
        "guidance",
        "object: pull each object toward its reference pose (today's variant); contact: pull the reference "
        "contact points on the object toward the matching robot links (SPIDER's virtual contact guidance)",
        choices=GUIDANCE_MODES,
    ),
    ("commit",): Flag(
        "commit",
        "the plan a window commits: best = the best evaluated unguided sample, mean = the optimiser's mean "
        "after its last iteration (SPIDER's rule); default: mean with --guidance contact, else best",
        choices=COMMIT_RULES,
    ),
    ("robust", "groups"): Flag(
        "robust-groups", "K randomised physics groups scoring every sample (1 = off; SPIDER's worst case)"
    ),
    ("robust", "aggregate"): Flag("robust-aggregate", "a sample's cost over the groups", choices=AGGREGATES),
    ("seed",): Flag("seed", "random seed"),
}
"""Named flags of :class:`~contrack.baselines.config.SpiderConfig` fields (the rest: ``--set``)."""


def config_from_args(args: argparse.Namespace):
    """The :class:`~contrack.baselines.config.SpiderConfig` the flags and ``--set`` ask for."""
    overrides = config_tree.given(args, SpiderConfig, SPIDER_FLAGS)
    if args.no_guidance:
        overrides[("guidance", "gain")] = 0.0
    cfg = config_tree.replace(SpiderConfig(), overrides)
    if args.arm_scale is not None:
        for path in (("arm_max_offset",), ("arm_noise",)):
            if path in overrides:
                raise UserError(f"--arm-scale: also given as --set {config_tree.dotted(path)} (give one)")
        cfg = with_arm_scale(cfg, args.arm_scale)
    if cfg.threads < 0:
        raise UserError(f"--threads must be >= 0 (got {cfg.threads})")
    try:
        cfg.validate()
    except ValueError as exc:
        raise UserError(f"spider config: {exc}") from None
    return cfg


def _spider(args: argparse.Namespace) -> int:
    from contrack.baselines.spider import run_spider

    clip = Path(args.clip)
    if not clip.is_file():
        raise UserError(f"{args.clip}: clip file not found (expected an .h5 clip file)")
    out = check_output(args.out, [clip])
    out.parent.mkdir(parents=True, exist_ok=True)
    cfg = config_from_args(args)
    print(
        f"spider {clip.stem}: {cfg.sampling.num_samples} samples x <= {cfg.sampling.max_iterations} iterations, "
        f"{cfg.guidance.mode} guidance gain {cfg.guidance.gain:g}, commit {cfg.commit_rule}, "
        f"{cfg.robust.groups} physics group(s), arm offsets <= {cfg.arm_max_offset:g} rad, seed {cfg.seed}",
        file=sys.stderr,
    )
    result = run_spider(clip, cfg, out=out, progress=not args.no_progress, env_config=physics_env_config(args.physics))
    if args.json:
        payload = dict(result.metrics)
        payload.update(
            {
                "replay": result.replay,
                "trajectory": str(out),
                "wall_s": round(result.wall_s, 3),
                "resim_exact": result.resim_exact,
                "iterations": int(sum(w.iterations for w in result.windows)),
                "windows": len(result.windows),
            }
        )
        print(json.dumps(payload))
        return 0
    print(f"clip       {result.metrics['clip']}")
    print(f"trajectory {out}  ({len(result.windows)} windows, {result.wall_s:.1f} s)")
    print(f"{'':<20}{result.metrics['method']:>14}{'replay':>14}")
    for key in METRIC_KEYS:
        print(f"{key:<20}{format_value(result.metrics[key]):>14}{format_value(result.replay[key]):>14}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "spider",
        help="SPIDER-like sampling baseline: optimise joint targets in physics, write a trajectory file",
        description="Receding-horizon annealed sampling (1.6 s horizon, 4 knots 0.4 s apart, replan every 0.4 s, "
        "top-10 % softmax update) of joint-target offsets around the clip's reference, with virtual object "
        "or contact guidance (--guidance) annealed to zero within every window. Writes a trajectory file "
        "(contrack eval / export-real accept it) and prints its metrics next to the reference replay.",
    )
    p.add_argument("clip", help="clip file (.h5)")
    p.add_argument("--out", required=True, help="trajectory file to write (.h5)")
    p.add_argument(
        "--no-guidance",
        action="store_true",
        help="no virtual object guidance (plain annealed sampling; = --set guidance.gain=0)",
    )
    p.add_argument(
        "--arm-scale",
        type=POSITIVE_FLOAT,
        default=None,
        metavar="RAD",
        help="arm exploration authority: arm offsets bounded by RAD around the reference, arm noise 0.2 RAD "
        "(default 0.15 / 0.03; 0.01 = ConTrack's arm residual range, docs/baselines.md#arm-authority)",
    )
    config_tree.add_arguments(p, SpiderConfig, SPIDER_FLAGS, set_help="e.g. --set sampling.temperature=0.2")
    add_physics_argument(p)
    p.add_argument("--json", action="store_true", help="print one JSON object (the trajectory's metrics + replay)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_spider)
