"""The benchmark report (``contrack bench report``): the paper's main table (methods x metrics, mean +- std
over clips), orchestrating the trainer, the sampling baseline and the reference replay.

Each (method, clip) result comes from disk when it is there, else it is computed now when the caller
allows it (``run_missing``) with the given budget, and stored, so a report can be built up over several
calls. Layout of the results folder::

    RESULTS/replay/<clip>.json                  reference replay metrics (cheap: always computed)
    RESULTS/<method>/<clip>/                    a training run folder (contrack, maniptrans, dexmachina,
                                                or an ablation variant): its eval.json (evaluated if absent);
                                                an unfinished run (interrupted) counts as missing, and
                                                ``run_missing`` continues it (``overwrite``: starts it again)
    RESULTS/spider/<clip>.traj.h5               a sampling-baseline trajectory (+ <clip>.json metrics)

A result that is neither on disk nor computed is reported as missing, plainly, and left out of the means.

With a :class:`~contrack.evaluation.perturbation_config.PerturbationConfig` (``--perturb``) every result
found also gets its perturbed evaluation (docs/evaluation.md#perturbed-evaluation: the same seeded
episodes for policies, trajectories and the replay), a second table of the same columns; they are stored
next to the nominal ones (``RESULTS/replay/<clip>.perturbed.json``, ``RESULTS/spider/<clip>.perturbed.json``,
``RUN/eval_perturbed.json``) and reused while their recorded perturbation settings are the same.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from contrack.baselines.config import SpiderConfig
from contrack.baselines.spider import run_spider
from contrack.core.atomic import write_text_atomic
from contrack.core.errors import UserError
from contrack.evaluation.perturbation import evaluate_replay_perturbed, evaluate_trajectory_perturbed
from contrack.evaluation.perturbation_config import PerturbationConfig
from contrack.evaluation.replay import replay_clip
from contrack.evaluation.tables import aggregate, markdown_table
from contrack.evaluation.trajectory_eval import evaluate_trajectory
from contrack.train.checkpointing import checkpoint_path, load_checkpoint
from contrack.train.config import preset_config, with_overrides
from contrack.train.evaluate_run import evaluate_run, train_run
from contrack.train.variants import variant_overrides

TRAINED_METHODS = ("contrack", "maniptrans", "dexmachina")
"""Methods trained with ``contrack train`` (``--preset``); ablation variant names are accepted too."""
LABELS = {
    "replay": "Reference replay",
    "contrack": "ConTrack (ours)",
    "maniptrans": "ManipTrans-like",
    "dexmachina": "DexMachina-like",
    "spider": "SPIDER-like",
}


@dataclass
class Budget:
    """What a missing result may cost when it is computed now."""

    updates: int = 200
    envs: int = 64
    seed: int = 0
    spider_samples: int = 128
    spider_iterations: int = 16
    train_overrides: dict[tuple[str, ...], Any] = field(default_factory=dict)  # e.g. {("ppo", "init_std"): 0.5}


@dataclass
class Report:
    rows: list[dict[str, Any]]  # {"method", "clip", "metrics", "source"}
    missing: list[tuple[str, str]]  # (method, clip)
    table: dict[str, dict[str, float]]
    perturbation: PerturbationConfig | None = None
    perturbed_rows: list[dict[str, Any]] = field(default_factory=list)  # as ``rows``, perturbed metrics
    perturbed_table: dict[str, dict[str, float]] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "methods": self.table,
            "per_clip": [
                {"method": r["method"], "clip": r["clip"], "source": r["source"], **r["metrics"]} for r in self.rows
            ],
            "missing": [{"method": m, "clip": c} for m, c in self.missing],
        }
        if self.perturbation is not None:
            out["perturbed"] = {
                "perturbation": dataclasses.asdict(self.perturbation),
                "methods": self.perturbed_table,
                "per_clip": [
                    {"method": r["method"], "clip": r["clip"], "source": r["source"], **r["metrics"]}
                    for r in self.perturbed_rows
                ],
            }
        return out

    def markdown(self) -> str:
        methods = list(self.table)
        lines = markdown_table("Main comparison", methods, self.table, LABELS, what="clips")
        if self.perturbation is not None and self.perturbed_table:
            p = self.perturbation
            lines += markdown_table(
                f"Perturbed ({p.episodes} episodes per clip, seed {p.seed}: mass / friction ±{p.mass_scale:g} / "
                f"±{p.friction_scale:g}, kp / kd ±{p.kp_scale:g} / ±{p.kd_scale:g}, {p.action_delay_steps} step "
                f"action delay, object pose noise {1000 * p.object_pos_noise_m:g} mm / {p.object_yaw_noise_deg:g} deg)",
                list(self.perturbed_table),
                self.perturbed_table,
                LABELS,
                what="clips; each run the mean over its episodes",
            )
        if self.missing:
            lines += [
                "Missing (not on disk, not computed; left out of the means): "
                + ", ".join(f"{m} on {c}" for m, c in self.missing),
                "",
            ]
        return "\n".join(lines)


def _read_json(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _replay(clip: Path, out: Path) -> dict[str, Any]:
    cached = _read_json(out)
    if cached is not None:
        return cached
    metrics = replay_clip(clip)
    write_text_atomic(out, json.dumps(metrics, indent=2) + "\n")
    return metrics


def _trained(
    method: str,
    clip: Path,
    run: Path,
    budget: Budget,
    run_missing: bool,
    log: Callable[[str], None],
    overwrite: bool = False,
) -> tuple[dict | None, str]:
    if checkpoint_path(run).is_file():
        state = load_checkpoint(checkpoint_path(run))
        if state["finished"]:
            if (run / "eval.json").is_file():
                return _read_json(run / "eval.json"), "disk"
            return evaluate_run(run), "disk (evaluated now)"
        log(
            f"report: {run} is unfinished (update {state['update']} of {state['config']['run']['updates']})"
            + ("" if run_missing else ": left out (--run-missing continues it)")
        )
    if not run_missing:
        return None, "missing"
    if method in TRAINED_METHODS:
        cfg = preset_config({("run", "preset"): method})
    else:  # an ablation variant of ConTrack, by name
        cfg = with_overrides(preset_config({}), variant_overrides(method))
    cfg = with_overrides(
        cfg,
        {
            ("run", "updates"): budget.updates,
            ("env", "num_envs"): budget.envs,
            ("run", "seed"): budget.seed,
            ("run", "progress_bar"): False,
            **budget.train_overrides,
        },
    )
    log(f"report: training {method} on {clip.stem} ({budget.updates} updates, {budget.envs} envs)")
    train_run(str(clip), cfg.validate(), run, overwrite=overwrite)
    return evaluate_run(run), "computed now"


def _spider(
    clip: Path, traj: Path, budget: Budget, run_missing: bool, log: Callable[[str], None]
) -> tuple[dict | None, str]:
    metrics_path = traj.with_suffix("").with_suffix(".json")
    if traj.is_file():
        cached = _read_json(metrics_path)
        if cached is None:
            cached = evaluate_trajectory(traj)
            write_text_atomic(metrics_path, json.dumps(cached, indent=2) + "\n")
        return cached, "disk"
    if not run_missing:
        return None, "missing"
    log(
        f"report: sampling spider on {clip.stem} "
        f"({budget.spider_samples} samples x {budget.spider_iterations} iterations)"
    )
    base = SpiderConfig()
    sampling = dataclasses.replace(
        base.sampling, num_samples=budget.spider_samples, max_iterations=budget.spider_iterations
    )
    cfg = dataclasses.replace(base, sampling=sampling, seed=budget.seed)
    result = run_spider(clip, cfg, out=traj, progress=False)
    write_text_atomic(metrics_path, json.dumps(result.metrics, indent=2) + "\n")
    return result.metrics, "computed now"


def build_report(
    clips: list[Path],
    methods: list[str],
    results_dir: Path,
    budget: Budget | None = None,
    run_missing: bool = False,
    log: Callable[[str], None] = lambda s: None,
    overwrite: bool = False,
    perturb: PerturbationConfig | None = None,
) -> Report:
    """Collect (or compute) every (method, clip) result and aggregate mean +- std over clips per method.

    ``overwrite``: unfinished runs are trained again from scratch instead of continued. ``perturb``: also the
    perturbed evaluation of every result found (module docstring).
    """
    budget = budget or Budget()
    for clip in clips:
        if not clip.is_file():
            raise UserError(f"{clip}: clip file not found (expected an .h5 clip)")
    rows: list[dict[str, Any]] = []
    missing: list[tuple[str, str]] = []
    perturbed: list[dict[str, Any]] = []
    metrics: dict[str, Any] | None
    for method in methods:
        for clip in clips:
            name = clip.stem
            if method == "replay":
                metrics, source = _replay(clip, results_dir / "replay" / f"{name}.json"), "computed (replay)"
            elif method.startswith("spider"):
                metrics, source = _spider(clip, results_dir / "spider" / f"{name}.traj.h5", budget, run_missing, log)
            else:
                metrics, source = _trained(
                    method, clip, results_dir / method / name, budget, run_missing, log, overwrite
                )
            if metrics is None:
                missing.append((method, name))
                continue
            rows.append({"method": method, "clip": name, "metrics": metrics, "source": source})
            if perturb is not None:
                p_metrics, p_source = _perturbed(method, clip, results_dir, perturb, log)
                perturbed.append({"method": method, "clip": name, "metrics": p_metrics, "source": p_source})
    table = aggregate(rows, key="method") if rows else {}
    p_table = aggregate(perturbed, key="method") if perturbed else {}
    return Report(rows, missing, table, perturb, perturbed, p_table)


def _perturbed(
    method: str, clip: Path, results_dir: Path, config: PerturbationConfig, log: Callable[[str], None]
) -> tuple[dict[str, Any], str]:
    """The perturbed metrics of a result that exists (module docstring): from disk when recorded with the
    same settings, else evaluated now and stored."""
    name = clip.stem
    if method == "replay":
        path = results_dir / "replay" / f"{name}.perturbed.json"
    elif method.startswith("spider"):
        path = results_dir / "spider" / f"{name}.perturbed.json"
    else:
        path = results_dir / method / name / "eval_perturbed.json"
    cached = _read_json(path)
    if cached is not None and cached.get("perturbation") == dataclasses.asdict(config):
        return cached, "disk"
    log(f"report: perturbed evaluation of {method} on {name} ({config.episodes} episodes, seed {config.seed})")
    if method == "replay":
        metrics = evaluate_replay_perturbed(clip, config)
    elif method.startswith("spider"):
        metrics = evaluate_trajectory_perturbed(results_dir / "spider" / f"{name}.traj.h5", config)
    else:
        return evaluate_run(results_dir / method / name, perturb=config), "computed now"  # writes its file
    write_text_atomic(path, json.dumps(metrics, indent=2) + "\n")
    return metrics, "computed now"
