"""``contrack replay CLIP`` (the reference-replay row of every results table) and ``contrack bench sim CLIP``.

``replay`` runs the clip's reference with zero residual from frame 0 in the MuJoCo tracking environment
(:func:`contrack.evaluation.replay.replay_clip`) and prints the evaluation metrics (docs/evaluation.md#metrics)
(method ``replay``). ``bench sim`` prints env steps/s
against raw ``mujoco.rollout`` stepping of the same model (:mod:`contrack.sim.bench`). Both take the env
settings with ``--set env.<group>.<field>=VALUE`` (:class:`contrack.sim.config.EnvTree`; threads from
``--threads``); the settings changed are echoed in the JSON as ``settings``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from contrack.core import config_tree
from contrack.core.cores import usable_cores
from contrack.core.errors import UserError
from contrack.core.outputs import print_result
from contrack.core.versions import physics_versions
from contrack.evaluation.metrics import METRIC_KEYS, format_metric
from contrack.sim.config import PHYSICS_BACKENDS, PHYSICS_FLAG, PHYSICS_PATH, EnvConfig, EnvSettings, EnvTree

ENV_FLAGS: dict[config_tree.Path, config_tree.Flag] = {PHYSICS_PATH: PHYSICS_FLAG}
"""Named flags of env settings (``--physics``; the rest: ``--set env.<path>=VALUE``)."""


def _check_clip(path: str) -> Path:
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{path}: clip file not found (expected an .h5 clip file)")
    return p


def _env_settings(args: argparse.Namespace) -> tuple[EnvSettings, dict[str, object]]:
    """The ``--set env.*`` settings and the changed values by dotted path (threads come from ``--threads``)."""
    overrides = config_tree.given(args, EnvTree, ENV_FLAGS)
    if ("env", "sim", "nthread") in overrides:
        raise UserError("--set env.sim.nthread: give the threads with --threads")
    settings = config_tree.replace(EnvTree(), overrides).env
    settings.check()
    return settings, {config_tree.dotted(p): v for p, v in overrides.items()}


def add_physics_argument(p: argparse.ArgumentParser, default: str | None = "mujoco", note: str = "") -> None:
    """``--physics mujoco|warp`` of a command whose env settings are not on the config tree (spider, eval)."""
    p.add_argument(
        "--physics",
        choices=PHYSICS_BACKENDS,
        default=default,
        help=f"{PHYSICS_FLAG.help}{note} (default: {default or 'the run' + chr(39) + 's'})",
    )


def physics_env_config(physics: str | None) -> EnvConfig | None:
    """The default env config with the ``--physics`` backend (None: the caller's default)."""
    if physics is None:
        return None
    base = EnvConfig()
    return dataclasses.replace(base, sim=dataclasses.replace(base.sim, physics=physics))


def format_value(value: object) -> str:
    """A metric's text: 4 decimals, ``n/a`` when undefined (None or NaN)."""
    return format_metric(value) if value is None or isinstance(value, float) else str(value)


def _replay(args: argparse.Namespace) -> int:
    from contrack.evaluation.replay import replay_clip

    settings, changed = _env_settings(args)
    result = {**replay_clip(_check_clip(args.clip), nthread=args.threads, settings=settings), **physics_versions()}
    if changed:
        result["settings"] = changed
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"clip      {result['clip']}")
    print(f"method    {result['method']} (zero residual from frame 0)")
    for key in METRIC_KEYS:
        print(f"{key:<18}{format_value(result[key])}")
    print(f"{'mujoco':<18}{result['mujoco_version']}")
    return 0


def _bench_sim(args: argparse.Namespace) -> int:
    from contrack.sim.bench import bench_sim

    if args.envs < 1 or args.steps < 1 or args.reps < 1:
        raise UserError(f"--envs, --steps and --reps must be positive (got {args.envs}, {args.steps}, {args.reps})")
    settings, changed = _env_settings(args)
    cfg = dataclasses.replace(
        settings.env_config(args.envs, 0), sim=dataclasses.replace(settings.sim, nthread=args.threads)
    )
    print(f"bench sim: {args.envs} envs x {args.steps} steps x {args.reps} reps ...", file=sys.stderr)
    result = bench_sim(_check_clip(args.clip), num_envs=args.envs, steps=args.steps, reps=args.reps, config=cfg)
    if args.scaling:
        from contrack.sim.bench import bench_sim_scaling

        top = args.threads if args.threads > 0 else usable_cores()
        print(f"bench sim: thread scaling over 1..{top} threads ...", file=sys.stderr)
        result.update(
            bench_sim_scaling(args.clip, top, num_envs=args.envs, steps=args.steps, reps=args.reps, config=cfg)
        )
    if changed:
        result["settings"] = changed
    print_result(result, args.json)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="replay the reference with zero residual in simulation and print the evaluation metrics",
        description="Runs the clip's retargeted reference (zero residual action) from frame 0 in the MuJoCo "
        "tracking environment and prints progress, success, object / joint errors and contact P/R/F1 "
        "(the evaluation metrics; method 'replay').",
    )
    p.add_argument("clip", help="clip file (.h5)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--threads", type=int, default=1, help="rollout threads (default 1: one env)")
    config_tree.add_arguments(p, EnvTree, ENV_FLAGS, set_help="e.g. --set env.scene.object_friction=2")
    p.set_defaults(func=_replay)


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser(
        "sim",
        help="env steps/s vs raw mujoco.rollout stepping of the same model",
        description="Steps N envs with zero residual and compares with one raw mujoco.rollout call of the same "
        "model from the same states with the same controls (interleaved repetitions, best of each).",
    )
    p.add_argument("clip", help="clip file (.h5)")
    p.add_argument("--envs", type=int, default=64, help="number of environments (default 64)")
    p.add_argument("--steps", type=int, default=100, help="env steps per repetition (default 100)")
    p.add_argument("--reps", type=int, default=10, help="interleaved repetitions (default 10)")
    p.add_argument("--threads", type=int, default=0, help="rollout threads (default: the cores this process may use)")
    p.add_argument(
        "--scaling",
        action="store_true",
        help="also run at 1, 2, 4, ... --threads threads and report each count's steps/s and speed-up ('scaling')",
    )
    p.add_argument("--json", action="store_true", help="print one JSON line")
    config_tree.add_arguments(p, EnvTree, ENV_FLAGS, set_help="e.g. --set env.sim.solver_iterations=50")
    p.set_defaults(func=_bench_sim)
