"""Run-folder level helpers: train a run, load its policy, evaluate it (``contrack eval RUN``).

The evaluation output (also written to ``RUN/eval.json``) has the keys of docs/evaluation.md#json-output: ``progress``,
``success_rate``, ``obj_pos_err_m``, ``obj_rot_err_rad``, ``arm_err_rad``, ``finger_err_rad``,
``contact_precision``, ``contact_recall``, ``contact_f1``, ``contact_pt_err_m`` (means over episodes,
``<key>_std`` their standard deviations), plus ``clip``, ``method`` (``contrack`` or the ablation
variant), ``episodes``, and ``run``, ``updates``, ``env_steps`` of the checkpoint evaluated.

Everything that runs a run folder's policy (``eval``, ``export-real``, ``stream``, ``render``, the demo)
loads it with :func:`load_policy`: the run's clip must still have the content it was trained on (sha256)
unless another clip is named explicitly (``--clip``), and that clip must fit the policy.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from contrack.core.atomic import write_text_atomic
from contrack.core.errors import UserError
from contrack.evaluation.episodes import evaluate_policy
from contrack.evaluation.metrics import METRIC_KEYS, format_metric
from contrack.evaluation.perturbation import evaluate_perturbed
from contrack.evaluation.perturbation_config import PerturbationConfig
from contrack.evaluation.replay import METHOD as REPLAY_METHOD
from contrack.evaluation.replay import reference_replay
from contrack.sim.api import PerturbableEnvAPI
from contrack.sim.factory import make_env as make_sim_env
from contrack.train.checkpointing import checkpoint_path, load_checkpoint
from contrack.train.config import TrainConfig, config_from_dict
from contrack.train.device import resolve_device
from contrack.train.envs import make_env, sim_env_config
from contrack.train.evaluator import EVAL_SEED_OFFSET
from contrack.train.networks import ActorCritic, build_policy
from contrack.train.plan import plan_env, run_plan
from contrack.train.run_folder import (
    check_env_fits,
    clear_run,
    clip_identity,
    config_differences,
    read_run_meta,
    run_clip,
)
from contrack.train.runner import Trainer
from contrack.train.variants import method_name


def check_run_dir(run_dir: str | Path) -> Path:
    """The run folder, or :class:`UserError` when it is not one."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"{run_dir}: run folder not found")
    if not checkpoint_path(run_dir).is_file():
        raise UserError(f"{run_dir}: not a training run (no checkpoints/last.pt)")
    return run_dir


def load_policy(
    run_dir: str | Path, checkpoint: str = "last", clip: str | Path | None = None, device: str = "cpu"
) -> tuple[ActorCritic, TrainConfig, dict[str, Any]]:
    """The trained policy of a run folder (``checkpoint`` last or best), its config and the checkpoint's bookkeeping.

    The policy is put on ``device`` (``cpu``, ``cuda`` or ``auto``), whichever device it was trained on.

    ``info["clip"]`` is the clip to run the policy on: ``clip`` when given (``--clip``), else the run's own
    clip, refused when its content changed since training. Check the env built from it with :func:`check_fits`.
    ``info["plan"]`` is the run's plan (:class:`contrack.train.plan.Plan`, the residual's base; refused when
    missing or changed since training), or None.
    """
    run_dir = check_run_dir(run_dir)
    meta = read_run_meta(run_dir)
    path = checkpoint_path(run_dir, checkpoint)
    if not path.is_file():
        raise UserError(
            f"{run_dir}: no checkpoints/{path.name} "
            "(best checkpoints are written at periodic evaluations: train with --eval-every K)"
        )
    torch_device = resolve_device(device)
    state = load_checkpoint(path)
    try:
        cfg = config_from_dict(TrainConfig, state["config"])
        policy = build_policy(cfg, meta["env"]["obs_dim"], meta["env"]["critic_obs_dim"], meta["env"]["action_dim"])
        policy.load_state_dict(state["policy"])
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
        raise UserError(
            f"{path}: the checkpoint does not fit {run_dir / 'config.json'} ({type(exc).__name__}: {str(exc)[:160]})"
        ) from None
    policy.to(torch_device).eval()
    run_on = run_clip(run_dir, state["clip"], state["clip_sha256"], clip)
    info = {
        "clip": run_on,
        "plan": run_plan(run_dir, state.get("plan"), state.get("plan_sha256"), run_on),
        "update": state["update"],
        "env_steps": state["env_steps"],
        "wall_s": state["wall_s"],
        "env": meta["env"],
    }
    return policy, cfg, info


def check_fits(run_dir: str | Path, info: dict[str, Any], env: Any) -> None:
    """Refuse an env (built from ``info["clip"]``) the run's policy cannot run on: other hands or sizes."""
    check_env_fits(run_dir, info["env"], env, info["clip"])


def train_run(
    clip: str,
    cfg: TrainConfig,
    run_dir: Path,
    progress: Callable[[dict], None] | None = None,
    overwrite: bool = False,
    plan: str | Path | None = None,
) -> Trainer:
    """Train ``cfg`` on ``clip`` (on ``plan``'s targets when given) into ``run_dir``, a folder the calling
    command manages (ablate, bench report).

    A checkpoint there with the same clip, plan and settings is continued (to ``cfg``'s ``--updates``); one
    with other settings is refused unless ``overwrite``, which (like a run that never reached its first
    checkpoint) has its files cleared before training starts again.
    """
    path = checkpoint_path(run_dir)
    if path.is_file() and not overwrite:
        state = load_checkpoint(path)
        diffs = config_differences(state["config"], cfg)
        if state["clip"] != clip_identity(clip)[0]:
            diffs.insert(0, f"clip {state['clip']} in the run, {clip} now")
        want_plan = None if plan is None else clip_identity(plan)[0]
        if state.get("plan") != want_plan:
            diffs.insert(0, f"plan {state.get('plan')} in the run, {want_plan} now")
        if int(state["update"]) > cfg.run.updates:
            diffs.append(f"--updates: the run has {state['update']}, more than {cfg.run.updates}")
        if diffs:
            raise UserError(
                f"{run_dir}: holds a run with other settings ({'; '.join(diffs)}); "
                "use --overwrite to train it again from scratch, or another output folder"
            )
        trainer = Trainer.resume(run_dir, {("run", "updates"): cfg.run.updates})
    else:
        clear_run(run_dir)
        trainer = Trainer(clip, cfg, run_dir, plan=plan)
    trainer.train(progress=progress)
    return trainer


def evaluate_run(
    run_dir: str | Path,
    episodes: int = 1,
    write: bool = True,
    checkpoint: str = "last",
    clip: str | Path | None = None,
    perturb: PerturbationConfig | None = None,
    device: str = "cpu",
    physics: str | None = None,
) -> dict[str, Any]:
    """Evaluation metrics of a run's policy from frame 0; written to ``RUN/eval.json`` (``eval_best.json``)
    when ``write``.

    ``clip`` (``--clip``) evaluates on another clip than the run's; the result is then not written.
    ``perturb`` runs the perturbed evaluation instead (:mod:`contrack.evaluation.perturbation`, its
    ``episodes``; ``episodes`` is then ignored), written to ``RUN/eval_perturbed.json``
    (``eval_perturbed_best.json``) with the perturbation settings and draws. ``device`` runs the policy
    there (``--device``).
    ``physics`` (``--physics``) replaces the run's physics backend (``env.sim.physics``); the result is then
    written only when it is the run's own.
    """
    if episodes < 1:
        raise UserError("--episodes must be >= 1")
    policy, cfg, info = load_policy(run_dir, checkpoint, clip, device)
    own_physics = physics is None or physics == cfg.env.sim.physics
    if physics is not None and not own_physics:
        sim = dataclasses.replace(cfg.env.sim, physics=physics)
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, sim=sim))
    name = Path(info["clip"]).stem
    extra: dict[str, Any] = {}
    if perturb is None:
        seed = cfg.run.seed + EVAL_SEED_OFFSET
        env = make_env(info["clip"], cfg.env, episodes, seed, evaluation=True, plan=info["plan"])
        check_fits(run_dir, info, env)
        metrics = evaluate_policy(env, policy.policy_fn(), clip=name, method=method_name(cfg))
    else:
        if cfg.env.kind != "mujoco":
            raise UserError(
                f"{run_dir}: --perturb needs a MuJoCo run (the {cfg.env.kind} env has no physics to perturb)"
            )
        episodes = perturb.episodes
        ecfg = perturb.env_config(sim_env_config(cfg.env, episodes, perturb.seed, evaluation=True))
        env = plan_env(make_sim_env(info["clip"], ecfg, evaluation=True), info["plan"])
        check_fits(run_dir, info, env)
        assert isinstance(env, PerturbableEnvAPI)  # the MuJoCo env
        metrics = evaluate_perturbed(env, perturb, policy_fn=policy.policy_fn(), clip=name, method=method_name(cfg))
        extra = {k: metrics[k] for k in ("unstable", "protocol", "perturbation", "perturbations")}
    out: dict[str, Any] = {"clip": name, "method": method_name(cfg), "episodes": episodes}
    for suffix in ("", "_std", "_n"):
        for key in METRIC_KEYS:
            out[f"{key}{suffix}"] = metrics.get(f"{key}{suffix}")
    out.update(
        {"run": str(run_dir), "checkpoint": checkpoint, "updates": info["update"], "env_steps": info["env_steps"]}
    )
    out = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}
    out.update(extra)
    out["physics"] = cfg.env.sim.physics
    if write and clip is None and own_physics:
        name = evaluation_file_name(checkpoint, perturbed=perturb is not None)
        write_text_atomic(Path(run_dir) / name, json.dumps(out, indent=2) + "\n")
    return out


def evaluation_file_name(checkpoint: str = "last", perturbed: bool = False) -> str:
    """The file in a run folder that :func:`evaluate_run` writes a checkpoint's metrics to: ``eval.json``,
    ``eval_perturbed.json``, and ``_best`` before ``.json`` for the best checkpoint."""
    stem = "eval_perturbed" if perturbed else "eval"
    return f"{stem}.json" if checkpoint == "last" else f"{stem}_{checkpoint}.json"


def format_metrics(m: dict[str, Any]) -> str:
    """A short aligned text table of one evaluation."""
    lines = [
        f"clip      {m['clip']}",
        f"method    {m['method']}  ({m['updates']} updates, {m['env_steps']} env steps)",
        f"episodes  {m['episodes']}{' perturbed' if 'perturbation' in m else ''}",
    ]
    for key in METRIC_KEYS:
        text = format_metric(m.get(key), m.get(f"{key}_std"), m.get(f"{key}_n"), m["episodes"])
        lines.append(f"{key:<18}{text}")
    return "\n".join(lines)


def compare_with_replay(run_dir: str | Path, episodes: int = 1) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(policy metrics, reference-replay metrics)`` of a run's clip: the demo's closing table.

    The replay runs on the same evaluation env as the policy's (one copy); for a run on a plan it is the
    plan's zero-residual replay.
    """
    _, cfg, info = load_policy(run_dir)
    env = make_env(info["clip"], cfg.env, 1, cfg.run.seed + EVAL_SEED_OFFSET, evaluation=True, plan=info["plan"])
    replay = reference_replay(env).metrics(clip=Path(info["clip"]).stem, method=REPLAY_METHOD)
    return evaluate_run(run_dir, episodes), replay


def format_comparison(rows: list[dict[str, Any]]) -> str:
    """A metrics table with one column per result (e.g. the policy and the reference replay)."""
    width = max(12, *(len(str(r["method"])) + 2 for r in rows))
    lines = [f"{'':<18}" + "".join(f"{str(r['method']):>{width}}" for r in rows)]
    for key in METRIC_KEYS:
        cells = "".join(f"{format_metric(r.get(key)):>{width}}" for r in rows)
        lines.append(f"{key:<18}{cells}")
    return "\n".join(lines)
