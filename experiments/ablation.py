"""Ablation study (``contrack ablate``): train each variant with the same budget on each clip and seed,
evaluate, tabulate.

The variants (``full``, ``fixed_task``, ``fixed_equal``, ``fixed_w=X``, ``alpha=X``, ``reset_start``,
``reset_uniform``, ``no_contact``, ``no_contact_dist``) are config changes defined in
:mod:`contrack.train.variants`; this module orchestrates the trainer (:mod:`contrack.train`) over them
and writes the tables (:mod:`contrack.evaluation.tables`).

The trade-off plot ``OUT/tradeoff.png`` places every variant in the plane of progress and contact F1
(circles: adaptive, ``alpha=X``; squares: fixed weights), the paper's alpha-sweep figure.

Runs go to ``OUT/runs/<variant>/<clip>/seed<S>/`` (a finished run with its ``eval.json`` and the same
settings is reused and an interrupted run continues from its checkpoint, so an interrupted study continues;
a run there with other settings is refused unless ``overwrite`` trains every run again); the table (mean +- std
over seeds and clips of each run's metrics) goes to ``OUT/ablation.md`` and ``OUT/ablation.json``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from contrack.core.atomic import atomic_path, write_text_atomic
from contrack.core.errors import UserError
from contrack.evaluation.tables import aggregate, markdown_table
from contrack.train.config import TrainConfig, with_overrides
from contrack.train.evaluate_run import evaluate_run, train_run
from contrack.train.run_folder import config_differences
from contrack.train.variants import variant_config, variant_overrides

LABELS = {
    "full": "Full (ours)",
    "fixed_task": "Fixed task",
    "fixed_equal": "Fixed 1:1",
    "reset_start": "Reset from start",
    "reset_uniform": "Reset uniform",
    "no_contact": "w/o contact reward",
    "no_contact_dist": "w/o contact distance reward",
}
GROUPS = {
    "Adaptive vs. fixed task-style mixing": ("full", "fixed_task", "fixed_equal", "fixed_w=", "alpha="),
    "Reset library": ("full", "reset_start", "reset_uniform"),
    "Contact prior reward": ("full", "no_contact", "no_contact_dist"),
}


def parse_seeds(text: str) -> list[int]:
    """``"3"`` -> [0, 1, 2]; ``"0,5,9"`` -> [0, 5, 9]."""
    try:
        if "," in text:
            return [int(s) for s in text.split(",") if s.strip()]
        n = int(text)
    except ValueError:
        raise UserError(f"--seeds {text}: expected a count (e.g. 3) or a comma list (e.g. 0,5)") from None
    if n < 1:
        raise UserError("--seeds must be >= 1")
    return list(range(n))


def format_tables(table: dict[str, dict[str, float]], title: str = "") -> str:
    """Markdown tables in the shape of the paper's ablation tables (best value in bold)."""
    lines = [f"# {title}" if title else "# Ablations", ""]
    variants = list(table)
    shown: set[str] = set()
    for group, members in GROUPS.items():
        rows = [v for v in variants if v in members or any(m.endswith("=") and v.startswith(m) for m in members)]
        if len(rows) < 2 and not (len(rows) == 1 and rows[0] != "full"):
            continue
        shown.update(rows)
        lines += markdown_table(group, rows, table, LABELS)
    rest = [v for v in variants if v not in shown]
    if rest:
        lines += markdown_table("Other variants", rest, table, LABELS)
    return "\n".join(lines)


def run_ablation(
    clips: list[str],
    variants: list[str],
    seeds: list[int],
    base: TrainConfig,
    out_dir: str | Path,
    episodes: int = 1,
    train_fn: Callable[[str, TrainConfig, Path], Any] | None = None,
    eval_fn: Callable[[Path, int], dict[str, Any]] | None = None,
    log: Callable[[str], None] = print,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Train and evaluate every (variant, clip, seed); write and return the aggregated table.

    ``train_fn(clip, cfg, run_dir)`` and ``eval_fn(run_dir, episodes) -> metrics`` default to the
    trainer (:func:`contrack.train.evaluate_run.train_run`, with ``overwrite``) and
    :func:`contrack.train.evaluate_run.evaluate_run`.
    """
    train: Callable[[str, TrainConfig, Path], Any] = train_fn or (
        lambda clip, cfg, run_dir: train_run(clip, cfg, run_dir, overwrite=overwrite)
    )
    evaluate: Callable[[Path, int], dict[str, Any]] = eval_fn or evaluate_run
    out_dir = Path(out_dir)
    for v in variants:
        variant_overrides(v)  # validate names before any training
    results = []
    total = len(variants) * len(clips) * len(seeds)
    i = 0
    for variant in variants:
        for clip in clips:
            for seed in seeds:
                i += 1
                cfg = with_overrides(variant_config(base, variant), {("run", "seed"): seed})
                run_dir = out_dir / "runs" / variant / Path(clip).stem / f"seed{seed}"
                eval_path = run_dir / "eval.json"
                if not overwrite and _finished(run_dir, cfg, episodes):
                    log(f"[{i}/{total}] {variant} {Path(clip).stem} seed {seed}: done before, reusing")
                    metrics = json.loads(eval_path.read_text())
                else:
                    log(f"[{i}/{total}] {variant} {Path(clip).stem} seed {seed}: training {cfg.run.updates} updates")
                    train(clip, cfg, run_dir)
                    metrics = evaluate(run_dir, episodes)
                results.append(
                    {"variant": variant, "clip": str(clip), "seed": seed, "run": str(run_dir), "metrics": metrics}
                )
    table = aggregate(results)
    payload = {
        "variants": variants,
        "clips": [str(c) for c in clips],
        "seeds": seeds,
        "updates": base.run.updates,
        "envs": base.env.num_envs,
        "episodes": episodes,
        "table": table,
        "runs": results,
    }
    title = (
        f"Ablations: {len(clips)} clip(s) x {len(seeds)} seed(s), {base.run.updates} updates x {base.env.num_envs} envs"
    )
    write_text_atomic(out_dir / "ablation.json", json.dumps(_jsonable(payload), indent=2) + "\n")
    write_text_atomic(out_dir / "ablation.md", format_tables(table, title) + "\n")
    plot_tradeoff(table, out_dir / "tradeoff.png")
    return payload


def plot_tradeoff(table: dict[str, dict[str, float]], path: Path) -> Path | None:
    """Progress vs contact F1 of every variant (mean, with std bars); None when nothing is finite."""
    points = [(v, t) for v, t in table.items() if math.isfinite(t["progress"]) and math.isfinite(t["contact_f1"])]
    if not points:
        return None
    import matplotlib  # optional heavy dependency: only when a plot is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    for v, t in points:
        fixed = v in ("fixed_task", "fixed_equal") or v.startswith("fixed_w=")
        ax.errorbar(
            t["progress"],
            t["contact_f1"],
            xerr=t["progress_std"],
            yerr=t["contact_f1_std"],
            fmt="s" if fixed else "o",
            capsize=2,
            label=LABELS.get(v, v),
        )
    ax.set_xlabel("progress")
    ax.set_ylabel("contact F1")
    ax.set_title("task-style trade-off")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def _finished(run_dir: Path, cfg: TrainConfig, episodes: int) -> bool:
    """Whether ``run_dir`` holds this run evaluated: its ``eval.json`` at ``cfg``'s updates and its settings."""
    try:
        data = json.loads((run_dir / "eval.json").read_text())
        stored = json.loads((run_dir / "config.json").read_text())["config"]
        same = not config_differences(stored, cfg)
    except (OSError, ValueError, KeyError, TypeError, UserError):
        return False
    return same and data.get("updates") == cfg.run.updates and data.get("episodes") == episodes


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    return obj
