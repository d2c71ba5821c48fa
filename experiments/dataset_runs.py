"""Training and evaluation over a dataset folder: one run per clip x seed (docs/datasets.md#runs).

Layout of a runs folder::

    RUNS/runs.json                     one record per run: run, clip, sequence, seed, status, error, seconds,
                                       update, env_steps (rewritten atomically after every finished run)
    RUNS/<clip>/seed<S>/               a run folder of ``contrack train`` (checkpoints, log.csv, eval.json)

:func:`train_dataset` sends one task per run that is not finished with the same settings; a run that was
stopped is continued from its last checkpoint (:func:`contrack.train.evaluate_run.train_run`, the resume
machinery of ``contrack train --resume``), ``redo`` starts every run again. :func:`evaluate_runs` evaluates
every trained run (``RUN/eval.json``); :func:`runs_report` is ``contrack bench report RUNS``: the main
table over the runs' evaluations (mean +- std over clips x seeds per method).
"""

from __future__ import annotations

import fnmatch
import json
from pathlib import Path
from typing import Any

from contrack.core.atomic import write_text_atomic
from contrack.core.errors import UserError, field_error
from contrack.datasets.dataset_index import read_json_index, require_dataset
from contrack.evaluation.tables import aggregate
from contrack.experiments.batch import Counts, Outcome, Parallel, Task, run_tasks
from contrack.experiments.report import Report
from contrack.train.checkpointing import checkpoint_path, load_checkpoint
from contrack.train.config import TrainConfig, with_overrides
from contrack.train.evaluate_run import evaluate_run, train_run
from contrack.train.run_folder import clip_identity, config_differences

RUNS_INDEX = "runs.json"
RUNS_FORMAT = "contrack-runs"


def is_runs_folder(path: str | Path) -> bool:
    """Whether ``path`` is a runs folder written by :func:`train_dataset` (holds ``runs.json``)."""
    return (Path(path) / RUNS_INDEX).is_file()


def read_runs(folder: str | Path) -> dict[str, dict[str, Any]]:
    """The run records of a runs folder, by run path (relative to it); none when there is no index."""
    path = Path(folder) / RUNS_INDEX
    data = read_json_index(path, RUNS_FORMAT)
    if data is None:
        return {}
    if not isinstance(data.get("runs"), list):
        raise field_error(path, "runs", "missing or not a list", "a list of run records")
    runs = {}
    for i, r in enumerate(data["runs"]):
        if not isinstance(r, dict) or not isinstance(r.get("run"), str) or ".." in Path(r["run"]).parts:
            raise field_error(path, f"runs[{i}].run", "missing or outside the folder", "a relative run folder")
        runs[r["run"]] = r
    return runs


def _write_runs(folder: Path, runs: dict[str, dict[str, Any]]) -> None:
    payload = {"format": RUNS_FORMAT, "version": 1, "runs": [runs[k] for k in sorted(runs)]}
    write_text_atomic(folder / RUNS_INDEX, json.dumps(payload, indent=1) + "\n")


def run_config(base: TrainConfig, seed: int, threads: int) -> TrainConfig:
    """``base`` for one seed, with the worker's thread budget for torch (acting and the PPO epochs) and no
    progress bar.

    The physics runs on one thread per task (``env.sim.nthread=1``): the parallelism is the tasks', and a run
    keeps the same settings whatever ``--workers`` the batch that continues it has (the thread count of the
    physics is part of a run's settings; torch's is a run option).
    """
    overrides: dict[tuple[str, ...], Any] = {("run", "seed"): seed, ("run", "progress_bar"): False}
    overrides |= {("env", "sim", "nthread"): 1, ("run", "torch_threads"): threads, ("run", "learner_threads"): threads}
    return with_overrides(base, overrides).validate()


def finished_with(run_dir: Path, clip: str, cfg: TrainConfig) -> bool:
    """Whether ``run_dir`` holds a finished run of ``clip`` with these settings and at least its updates."""
    path = checkpoint_path(run_dir)
    if not path.is_file():
        return False
    state = load_checkpoint(path)
    return (
        bool(state["finished"])
        and state["clip"] == clip_identity(clip)[0]
        and int(state["update"]) >= cfg.run.updates
        and not config_differences(state["config"], cfg)
    )


def train_clip(clip: str, base: TrainConfig, seed: int, run_dir: str, redo: bool, threads: int = 1) -> dict:
    """Worker task: train (or continue) one run; its record fields."""
    trainer = train_run(clip, run_config(base, seed, threads), Path(run_dir), overwrite=redo)
    return {"update": trainer.update, "env_steps": trainer.env_steps, "wall_s": round(trainer.wall_s, 3)}


def train_dataset(
    dataset: str | Path,
    runs_dir: str | Path,
    base: TrainConfig,
    seeds: list[int],
    *,
    pattern: str | None = None,
    redo: bool = False,
    parallel: Parallel | None = None,
) -> Counts:
    """Train one run per ok clip (matching ``pattern``) x seed into ``runs_dir``; finished runs are skipped."""
    folder, out = Path(dataset), Path(runs_dir)
    records = require_dataset(folder)
    out.mkdir(parents=True, exist_ok=True)
    runs = read_runs(out)
    tasks, skipped = [], 0
    for key, record in records.items():
        sequence = record.get("source", {}).get("sequence", key)
        if record["status"] != "ok" or (pattern is not None and not fnmatch.fnmatchcase(sequence, pattern)):
            continue
        clip = str((folder / key).resolve())
        for seed in seeds:
            name = f"{Path(key).stem}/seed{seed}"
            runs.setdefault(name, {"run": name, "clip": clip, "sequence": sequence, "seed": seed, "status": "new"})
            if not redo and finished_with(out / name, clip, run_config(base, seed, 1)):
                skipped += 1
                continue
            tasks.append(Task(name, train_clip, (clip, base, seed, str((out / name).resolve()), redo)))
    if not tasks and not skipped:
        raise UserError(f"{dataset}: no ok clips{f' matching {pattern!r}' if pattern else ''} to train on")
    _write_runs(out, runs)

    def done(outcome: Outcome) -> None:
        record = runs[outcome.key]
        if outcome.ok:
            record.update(status="ok", error="", seconds=round(outcome.seconds, 3), **outcome.value)
        else:
            record.update(status="failed", error=outcome.error, seconds=round(outcome.seconds, 3))
        _write_runs(out, runs)

    return run_tasks(
        tasks,
        done,
        parallel,
        skipped=skipped,
        desc="train",
    )


def evaluate_one(run_dir: str, episodes: int, threads: int = 1) -> dict[str, Any]:
    """Worker task: the evaluation metrics of one run (written to its ``eval.json``)."""
    del threads
    return evaluate_run(run_dir, episodes)


def evaluate_runs(
    runs_dir: str | Path, episodes: int = 1, parallel: Parallel | None = None
) -> tuple[list[dict[str, Any]], Counts]:
    """Evaluate every trained run of ``runs_dir``: (metrics per run, with run / sequence / seed; counts)."""
    out = Path(runs_dir)
    runs = read_runs(out)
    trained = {k: r for k, r in runs.items() if checkpoint_path(out / k).is_file()}
    if not trained:
        raise UserError(f"{runs_dir}: no trained runs (train them with contrack train DATASET --out {runs_dir})")
    results: dict[str, dict[str, Any]] = {}

    def done(outcome: Outcome) -> None:
        run = runs[outcome.key]
        head = {"run": outcome.key, "sequence": run.get("sequence"), "seed": run.get("seed")}
        results[outcome.key] = {**outcome.value, **head} if outcome.ok else {**head, "error": outcome.error}

    tasks = [Task(k, evaluate_one, (str(out / k), episodes)) for k in sorted(trained)]
    counts = run_tasks(tasks, done, parallel, desc="eval")
    rows = [results[k] for k in sorted(results)]
    write_text_atomic(out / "eval.json", json.dumps(rows, indent=1) + "\n")
    return rows, counts


def runs_report(runs_dir: str | Path) -> Report:
    """The main table over a runs folder: each run's ``eval.json`` (evaluated now when absent); runs without
    a finished checkpoint are listed as missing."""
    out = Path(runs_dir)
    rows, missing = [], []
    for key in sorted(read_runs(out)):
        path = out / key
        state = load_checkpoint(checkpoint_path(path)) if checkpoint_path(path).is_file() else None
        if state is None or not state["finished"]:
            missing.append(("?", key))
            continue
        eval_file = path / "eval.json"
        metrics = json.loads(eval_file.read_text()) if eval_file.is_file() else evaluate_run(path)
        minutes = float(state["wall_s"]) / 60.0
        rows.append(
            {"method": metrics["method"], "clip": key, "metrics": metrics, "source": "disk", "minutes": minutes}
        )
    table = aggregate(rows, key="method") if rows else {}
    return Report(rows, missing, table)


__all__ = [
    "RUNS_INDEX",
    "evaluate_runs",
    "finished_with",
    "is_runs_folder",
    "read_runs",
    "run_config",
    "runs_report",
    "train_clip",
    "train_dataset",
]
