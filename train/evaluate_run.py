"""Run-folder level helpers: train a run, load its policy, evaluate it (``contrack eval RUN``).

The evaluation output (also written to ``RUN/eval.json``) has SPEC section 9's keys: ``progress``,
``success_rate``, ``obj_pos_err_m``, ``obj_rot_err_rad``, ``arm_err_rad``, ``finger_err_rad``,
``contact_precision``, ``contact_recall``, ``contact_f1``, ``contact_pt_err_m`` (means over episodes,
``<key>_std`` their standard deviations), plus ``clip``, ``method`` (``contrack`` or the ablation
variant), ``episodes``, and ``run``, ``updates``, ``env_steps`` of the checkpoint evaluated.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


from contrack.core.atomic import write_text_atomic
from contrack.core.errors import UserError
from contrack.train.config import TrainConfig, config_from_dict
from contrack.evaluation.metrics import METRIC_KEYS, format_metric
from contrack.train.networks import ActorCritic
from contrack.train.runner import Trainer, build_policy, checkpoint_path, load_checkpoint


def check_run_dir(run_dir: str | Path) -> Path:
    """The run folder, or :class:`UserError` when it is not one."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"{run_dir}: run folder not found")
    if not checkpoint_path(run_dir).is_file():
        raise UserError(f"{run_dir}: not a training run (no checkpoints/last.pt)")
    return run_dir


def load_policy(run_dir: str | Path, checkpoint: str = "last") -> tuple[ActorCritic, TrainConfig, dict[str, Any]]:
    """The trained policy of a run folder (``checkpoint`` last or best), its config and the checkpoint's bookkeeping."""
    run_dir = check_run_dir(run_dir)
    path = checkpoint_path(run_dir, checkpoint)
    if not path.is_file():
        raise UserError(f"{run_dir}: no checkpoints/{path.name} (best checkpoints are written at periodic evaluations: train with --eval-every K)")
    state = load_checkpoint(path)
    cfg = config_from_dict(TrainConfig, state["config"])
    meta = json.loads((run_dir / "config.json").read_text())["env"]
    policy = build_policy(cfg, meta["obs_dim"], meta["critic_obs_dim"], meta["action_dim"])
    policy.load_state_dict(state["policy"])
    policy.eval()
    info = {"clip": state["clip"], "update": state["update"], "env_steps": state["env_steps"], "wall_s": state["wall_s"]}
    return policy, cfg, info


def train_run(clip: str, cfg: TrainConfig, run_dir: Path, progress: Callable[[dict], None] | None = None) -> Trainer:
    """Train ``cfg`` on ``clip`` into ``run_dir`` (continuing its checkpoint when it has one)."""
    if checkpoint_path(run_dir).is_file():
        trainer = Trainer.resume(run_dir, {("run", "updates"): cfg.run.updates})
    else:
        trainer = Trainer(clip, cfg, run_dir)
    trainer.train(progress=progress)
    return trainer


def evaluate_run(run_dir: str | Path, episodes: int = 1, write: bool = True, checkpoint: str = "last") -> dict[str, Any]:
    """SPEC-9 metrics of a run's policy from frame 0; written to ``RUN/eval.json`` (``eval_best.json``) when ``write``."""
    from contrack.train.ablate import method_name
    from contrack.train.envs import evaluate_clip

    if episodes < 1:
        raise UserError("--episodes must be >= 1")
    policy, cfg, info = load_policy(run_dir, checkpoint)
    metrics, _ = evaluate_clip(info["clip"], cfg.env, policy.policy_fn(), episodes, seed=cfg.run.seed + 7919,
                               method=method_name(cfg))  # fmt: skip
    out: dict[str, Any] = {"clip": Path(info["clip"]).stem, "method": method_name(cfg), "episodes": episodes}
    for key in METRIC_KEYS:
        out[key] = metrics.get(key)
    for key in METRIC_KEYS:
        out[f"{key}_std"] = metrics.get(f"{key}_std")
    for key in METRIC_KEYS:
        out[f"{key}_n"] = metrics.get(f"{key}_n")
    out.update({"run": str(run_dir), "checkpoint": checkpoint, "updates": info["update"], "env_steps": info["env_steps"]})
    out = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}
    if write:
        name = "eval.json" if checkpoint == "last" else f"eval_{checkpoint}.json"
        write_text_atomic(Path(run_dir) / name, json.dumps(out, indent=2) + "\n")
    return out


def format_metrics(m: dict[str, Any]) -> str:
    """A short aligned text table of one evaluation."""
    lines = [f"clip      {m['clip']}", f"method    {m['method']}  ({m['updates']} updates, {m['env_steps']} env steps)",
             f"episodes  {m['episodes']}"]  # fmt: skip
    for key in METRIC_KEYS:
        text = format_metric(m.get(key), m.get(f"{key}_std"), m.get(f"{key}_n"), m["episodes"])
        lines.append(f"{key:<18}{text}")
    return "\n".join(lines)



def replay_metrics(clip: str, cfg: TrainConfig) -> dict[str, Any]:
    """The reference replay (zero residual from frame 0) on the same evaluation env as the policy's."""
    from contrack.train.envs import evaluate_clip, make_env

    env = make_env(clip, cfg.env, 1, cfg.run.seed + 7919, evaluation=True)
    zero = np.zeros((1, env.action_dim), dtype=np.float32)
    metrics, _ = evaluate_clip(clip, cfg.env, lambda obs: np.broadcast_to(zero, (len(obs), zero.shape[1])), 1,
                               env=env, method="replay")  # fmt: skip
    return metrics


def compare_with_replay(run_dir: str | Path, episodes: int = 1) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(policy metrics, reference-replay metrics)`` of a run's clip: the demo's closing table."""
    _, cfg, info = load_policy(run_dir)
    return evaluate_run(run_dir, episodes), replay_metrics(info["clip"], cfg)


def format_comparison(rows: list[dict[str, Any]]) -> str:
    """A metrics table with one column per result (e.g. the policy and the reference replay)."""
    width = max(12, *(len(str(r["method"])) + 2 for r in rows))
    lines = [f"{'':<18}" + "".join(f"{str(r['method']):>{width}}" for r in rows)]
    for key in METRIC_KEYS:
        cells = "".join(f"{format_metric(r.get(key)):>{width}}" for r in rows)
        lines.append(f"{key:<18}{cells}")
    return "\n".join(lines)
