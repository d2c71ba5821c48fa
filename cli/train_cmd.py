"""``contrack train CLIP --out RUN``, ``contrack eval RUN`` and ``contrack ablate CLIP... --out DIR``.

Every field of :class:`contrack.train.config.TrainConfig` is a flag (``contrack train --help`` lists
them with their defaults). The CPU defaults (64 envs, 4 minibatches, 200 updates) fit a 2-core machine;
the release trains 8000 envs x 16 minibatches for 5000 updates (see ``SCALING_NOTE`` in the config).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from contrack.cli.batch_args import add_parallel_arguments, parallel_from_args, report_counts
from contrack.cli.sim_cmd import add_physics_argument, physics_env_config
from contrack.core import config_tree
from contrack.core.errors import UserError
from contrack.core.outputs import check_output, print_result
from contrack.evaluation.perturbation_config import EvalTree, PerturbationConfig
from contrack.train.config import (
    DEVICE_CHOICES,
    SCALING_NOTE,
    TrainConfig,
    add_config_arguments,
    config_from_args,
    given_overrides,
    preset_config,
)
from contrack.train.run_folder import CLIP_HELP


def _progress_bar(total: int, initial: int, enabled: bool):
    """A tqdm bar over updates and a per-row callback updating it (no-op when disabled)."""
    if not enabled:
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=total, initial=initial, unit="upd", dynamic_ncols=True, file=sys.stderr)
    last_eval: dict[str, float] = {}

    def on_row(row: dict) -> None:
        if "eval_progress" in row:
            last_eval["p"] = row["eval_progress"]
        prog = last_eval.get("p", row.get("episode_end_progress", float("nan")))
        bar.set_postfix_str(
            f"steps/s {row['steps_per_s']:.0f}  progress {prog:.3f}{'' if 'p' in last_eval else ' (train)'}  "
            f"w_task {row['w_task']:.3f}",
            refresh=False,
        )
        bar.update(1)

    return bar, on_row


def _train_batch(args: argparse.Namespace) -> int:
    """``train DATASET --seeds 0,1 --out RUNS``: one run per clip x seed, finished runs skipped, stopped ones
    continued."""
    from contrack.experiments.ablation import parse_seeds
    from contrack.experiments.dataset_runs import train_dataset

    if args.resume:
        raise UserError("--resume: not for a dataset (a batch continues its stopped runs by itself)")
    out = check_output(args.out, [args.clip], kind="folder", may_hold_inputs=False)
    base = preset_config(given_overrides(args)).validate()
    counts = train_dataset(
        args.clip,
        out,
        base,
        parse_seeds(args.seeds) if args.seeds is not None else [base.run.seed],
        pattern=args.match,
        redo=args.redo or args.overwrite,
        parallel=parallel_from_args(args),
    )
    return report_counts(counts, "train", str(out))


def _train(args: argparse.Namespace) -> int:
    from contrack.datasets.dataset_index import is_dataset
    from contrack.train.checkpointing import checkpoint_path, load_checkpoint

    if is_dataset(args.clip):
        return _train_batch(args)
    if args.seeds is not None or args.match is not None:
        raise UserError("--seeds / --match: only for a dataset folder (expected contrack train DATASET ...)")
    from contrack.train.interrupt import TrainingInterrupted
    from contrack.train.run_folder import clip_identity, prepare_run_dir
    from contrack.train.runner import Trainer

    inputs = [args.clip] + ([args.plan] if args.plan is not None else [])
    out = check_output(args.out, inputs, kind="folder", may_hold_inputs=False)
    prepare_run_dir(out, args.resume, args.overwrite, checkpoint_path(out))
    if args.resume:
        state = load_checkpoint(checkpoint_path(out))
        if state["clip"] != clip_identity(args.clip)[0]:
            raise UserError(f"{out}: was trained on {state['clip']}, not {args.clip}")
        plan = None if args.plan is None else clip_identity(args.plan)[0]
        if args.plan is not None and state.get("plan") != plan:
            raise UserError(f"{out}: was trained on the plan {state.get('plan')}, not {args.plan}")
        trainer = Trainer.resume(out, given_overrides(args))
    else:
        cfg = preset_config(given_overrides(args)).validate()
        trainer = Trainer(args.clip, cfg, out, plan=args.plan)
    cfg = trainer.cfg
    print(
        f"training {Path(args.clip).name}: {trainer.env.num_envs} envs, T = {trainer.env.num_frames}, "
        f"update {trainer.update} -> {cfg.run.updates}, run folder {out}",
        file=sys.stderr,
    )
    bar, on_row = _progress_bar(
        cfg.run.updates, trainer.update, cfg.run.progress_bar and sys.stderr.isatty() or args.bar
    )
    try:
        rows = trainer.train(progress=on_row)
    except TrainingInterrupted as exc:
        again = ["contrack", "train", args.clip, "--out", args.out]
        raise exc.with_hint(shlex.join([*again, "--resume"]), shlex.join([*again, "--overwrite"])) from None
    finally:
        if bar is not None:
            bar.close()
    if rows:
        last = rows[-1]
        print(
            f"done: update {trainer.update}, {trainer.env_steps} env steps, {trainer.wall_s:.0f} s "
            f"({trainer.env_steps / max(trainer.wall_s, 1e-9):.0f} env steps/s), w_task {last['w_task']:.3f}, "
            f"J/J* {last['ratio']:.3f}; checkpoint {checkpoint_path(out)}",
            file=sys.stderr,
        )
    return 0


def _eval_batch(args: argparse.Namespace) -> int:
    from contrack.experiments.dataset_runs import evaluate_runs
    from contrack.train.evaluate_run import format_metrics

    episodes = 1 if args.episodes is None else args.episodes
    rows, counts = evaluate_runs(args.run, episodes, parallel_from_args(args))
    if args.json:
        print(json.dumps(rows))
    else:
        for row in rows:
            print(f"{row['run']}: error: {row['error']}" if "error" in row else format_metrics(row) + "\n")
    return report_counts(counts, "eval", args.run)


def perturbation_from_args(
    args: argparse.Namespace, flags: dict[str, tuple[str, ...]], shared: tuple[str, ...] = ()
) -> PerturbationConfig | None:
    """The :class:`~contrack.evaluation.perturbation_config.PerturbationConfig` of ``--perturb`` and
    ``--set perturb.*`` (None without ``--perturb``); ``flags``: argument attribute -> the field it sets,
    refused without ``--perturb`` unless in ``shared`` (an option that means something without it too)."""
    overrides = config_tree.given(args, EvalTree)
    given = {attr: getattr(args, attr) for attr in flags if getattr(args, attr) is not None}
    names = ["--set perturb.*", *(f"--{a.replace('_', '-')}" for a in flags if a not in shared)]
    if not args.perturb:
        if overrides or set(given) - set(shared):
            raise UserError(f"{' / '.join(names)}: given without --perturb (they set the perturbed evaluation)")
        return None
    for attr, value in given.items():
        path = flags[attr]
        if path in overrides:
            raise UserError(
                f"--{attr.replace('_', '-')}: also given as --set {config_tree.dotted(path)} (give it once)"
            )
        overrides[path] = value
    return config_tree.replace(EvalTree(), overrides).perturb


def _eval(args: argparse.Namespace) -> int:
    from contrack.datasets.trajectory import is_trajectory_file
    from contrack.experiments.dataset_runs import is_runs_folder

    if is_runs_folder(args.run):
        if args.clip is not None or args.checkpoint != "last" or args.perturb or args.device != "cpu":
            raise UserError(
                "--clip / --checkpoint / --perturb / --device: not for a runs folder (each run is evaluated "
                "on its own clip, last checkpoint, unperturbed, on the CPU; evaluate one run for the others)"
            )
        return _eval_batch(args)

    perturb = perturbation_from_args(
        args, {"episodes": ("perturb", "episodes"), "seed": ("perturb", "seed")}, shared=("episodes",)
    )
    if is_trajectory_file(args.run):  # a sampling-baseline (or exported) trajectory: replayed open loop
        if args.clip is not None:
            raise UserError(
                f"{args.clip}: --clip: given for a trajectory file (expected --clip only with a run folder)"
            )
        from contrack.evaluation.trajectory_eval import evaluate_trajectory, format_trajectory_metrics

        if perturb is not None:
            from contrack.evaluation.perturbation import evaluate_trajectory_perturbed

            metrics = evaluate_trajectory_perturbed(args.run, perturb)  # C physics (per-env parameters)
        else:
            if args.episodes not in (None, 1):
                raise UserError(
                    f"--episodes {args.episodes}: a trajectory replays deterministically "
                    "(one episode; several with --perturb)"
                )
            metrics = evaluate_trajectory(args.run, env_config=physics_env_config(args.physics))
        print(json.dumps(metrics) if args.json else format_trajectory_metrics(metrics))
        return 0
    from contrack.train.evaluate_run import evaluate_run, format_metrics

    episodes = 1 if args.episodes is None else args.episodes
    metrics = evaluate_run(
        args.run,
        episodes,
        checkpoint=args.checkpoint,
        clip=args.clip,
        perturb=perturb,
        device=args.device,
        physics=args.physics,
    )
    print(json.dumps(metrics) if args.json else format_metrics(metrics))
    return 0


def _ablate(args: argparse.Namespace) -> int:
    from contrack.experiments.ablation import format_tables, parse_seeds, run_ablation
    from contrack.train.envs import check_clip

    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    if not variants:
        raise UserError("--variants: give at least one variant")
    check_output(args.out, args.clips, kind="folder", may_hold_inputs=False)
    base = config_from_args(TrainConfig(), args).validate()
    for clip in args.clips:
        check_clip(clip, base.env)
    from contrack.train.interrupt import TrainingInterrupted

    try:
        payload = run_ablation(
            args.clips,
            variants,
            parse_seeds(args.seeds),
            base,
            args.out,
            episodes=args.episodes,
            log=lambda s: print(s, file=sys.stderr),
            overwrite=args.overwrite,
        )
    except TrainingInterrupted as exc:
        without = " without --overwrite" if args.overwrite else ""
        again = f"run the contrack ablate command again{without} (finished runs are reused)"
        raise exc.with_hint(again, again) from None
    print(json.dumps(payload["table"]) if args.json else format_tables(payload["table"]))
    print(f"wrote {Path(args.out) / 'ablation.md'} and ablation.json", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train the ConTrack policy on a clip (PPO, dual controller, reset library)",
        description="Train ConTrack on one clip into a run folder: checkpoints/last.pt, log.csv, tb/, "
        "reset_hist.npy, reset_library.npz, plots/. " + SCALING_NOTE,
    )
    p.add_argument("clip", metavar="CLIP|DATASET", help="clip file (.h5), or a dataset folder (a run per clip x seed)")
    p.add_argument("--out", required=True, metavar="RUN", help="run folder (a dataset: the runs folder RUNS)")
    p.add_argument(
        "--seeds", default=None, help="dataset: a count (0..S-1) or a comma list of seeds, one run each (default 1)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last checkpoint (its stored "
        "config; only run options such as --updates may change)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="start again in an --out that holds a run: deletes that run's "
        "files (checkpoints, log.csv, tb/, plots, ...) and nothing else",
    )
    p.add_argument(
        "--plan",
        default=None,
        metavar="TRAJ",
        help="a trajectory file of the clip (contrack spider --out): its joint targets become the base of the "
        "residual (q_tar = q_plan[t] + residual); rewards, contact priors and metrics still compare with the "
        "clip's reference. Recorded with the run (path + sha256) and used by eval, export-real, stream, render",
    )
    p.add_argument("--bar", action="store_true", help=argparse.SUPPRESS)  # force the progress bar off a tty
    add_parallel_arguments(p)
    add_config_arguments(p, TrainConfig)
    p.set_defaults(func=_train)

    p = sub.add_parser("eval", help="evaluate a trained run or a trajectory file from frame 0 (the paper's metrics)")
    p.add_argument(
        "run",
        help="run folder written by contrack train, a trajectory file (contrack spider --out), or a runs folder "
        "(contrack train DATASET --out RUNS: every run, RUNS/eval.json)",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        metavar="M",
        help="evaluation episodes (default: 1; with --perturb 8, each its own draw)",
    )
    p.add_argument(
        "--checkpoint",
        choices=("last", "best"),
        default="last",
        help="a run's last checkpoint, or the best periodic evaluation's (training with --eval-every)",
    )
    p.add_argument("--clip", default=None, metavar="CLIP", help=CLIP_HELP + "; eval.json is then not written")
    add_physics_argument(p, default=None, note="; a run's eval.json is then not written unless it is the run's own")
    p.add_argument(
        "--device",
        choices=DEVICE_CHOICES,
        default="cpu",
        help="where the policy runs (default cpu; a checkpoint loads on either device)",
    )
    p.add_argument(
        "--perturb",
        action="store_true",
        help="perturbed evaluation: seeded episodes with object mass / friction x U(0.7, 1.3), actuator kp / kd "
        "x U(0.8, 1.2), observation noise, one step of action delay, initial object pose noise 5 mm / 5 deg "
        "(docs/evaluation.md#perturbed-evaluation); a run's result goes to eval_perturbed.json",
    )
    p.add_argument("--seed", type=int, default=None, help="with --perturb: seed of the draws (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object (a runs folder: a list)")
    config_tree.add_arguments(p, EvalTree, {}, set_help="with --perturb, e.g. --set perturb.mass_scale=0.5")
    add_parallel_arguments(p, match=False, redo=False)
    p.set_defaults(func=_eval)

    p = sub.add_parser(
        "ablate",
        help="train and evaluate ablation variants with the same budget; markdown + JSON table",
        description="Variants: full, fixed_task, fixed_equal, fixed_w=X, reset_start, reset_uniform, no_contact, "
        "no_contact_dist. Every train flag sets the shared budget and settings.",
    )
    p.add_argument("clips", nargs="+", metavar="CLIP", help="clip files (.h5)")
    p.add_argument(
        "--variants",
        default="full,fixed_task,fixed_equal,reset_start,reset_uniform,no_contact,no_contact_dist",
        help="comma-separated variants (default: all seven)",
    )
    p.add_argument("--seeds", default="1", help="number of seeds (0..S-1) or a comma list (default: 1)")
    p.add_argument("--episodes", type=int, default=1, metavar="M", help="evaluation episodes per run (default: 1)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (runs/, ablation.md, ablation.json)")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="train every run again from scratch (deletes the run files "
        "under OUT/runs; without it finished runs are reused and interrupted ones continue)",
    )
    add_config_arguments(p, TrainConfig)
    p.set_defaults(func=_ablate)


def _bench_train(args: argparse.Namespace) -> int:
    from contrack.train.bench import PHYSICS_PATH, bench_train, physics_overrides
    from contrack.train.envs import check_clip

    overrides = given_overrides(args)
    updates = int(overrides.pop(("run", "updates"), 3))
    physics = getattr(args, "bench_physics", None)  # a build without the train flag --physics adds its own
    if PHYSICS_PATH not in overrides and physics is not None:
        overrides.update(physics_overrides(physics))
    env_settings = preset_config(overrides).env
    env_settings.check()  # bad env settings (e.g. --physics) in one line before anything runs
    check_clip(args.clip, env_settings)
    print(f"bench train: {updates} timed updates after {args.warmup} warm-up ...", file=sys.stderr)
    print_result(bench_train(args.clip, overrides, updates=updates, warmup=args.warmup), args.json)
    return 0


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser(
        "train",
        help="end-to-end training env steps/s, the split physics / rewards+obs / acting / learning, "
        "and the paper's budget (5000 x 16 x 8000 env steps) in hours at that rate",
        description="Times --updates training updates (default 3) after --warmup untimed ones on the clip, "
        "with every train setting (--device, --envs, --env-threads, --set ...).",
    )
    p.add_argument("clip", help="clip file (.h5)")
    p.add_argument("--warmup", type=int, default=1, help="untimed updates first (default 1)")
    p.add_argument("--json", action="store_true", help="print one JSON line")
    add_config_arguments(p, TrainConfig)
    if "--physics" not in p._option_string_actions:
        p.add_argument(
            "--physics",
            dest="bench_physics",
            default="mujoco",
            help="physics backend (env.sim.physics; this build: mujoco)",
        )
    p.set_defaults(func=_bench_train)
