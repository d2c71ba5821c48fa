"""Per-update logs: a CSV file and TensorBoard, both resumable.

The CSV header is fixed by the first row written (plus the evaluation columns); later rows with missing
keys leave blanks. On resume, rows after the checkpoint's update are dropped (they were logged after the
last checkpoint and will be produced again), as is a row cut short by a killed process, and TensorBoard
purges the same steps.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from contrack.core.atomic import atomic_path
from contrack.core.errors import field_error

EVAL_COLUMNS = ("eval_progress", "eval_success_rate", "eval_obj_pos_err_m", "eval_contact_f1")


def _tb_tag(key: str) -> str:
    groups = {
        "dual": ("w_task", "lambda", "J", "J_star", "ratio", "w_task_next"),
        "loss": (
            "policy_loss",
            "value_loss",
            "entropy",
            "kl",
            "clip_frac",
            "learning_rate",
            "learning_rate_mean",
            "action_std",
        ),
        "perf": ("steps_per_s", "env_steps", "wall_s", "rollout_s", "update_s"),
    }
    for group, keys in groups.items():
        if key in keys or key.startswith("explained_var"):
            return f"{group}/{key}" if key in keys else f"loss/{key}"
    for prefix in ("eval_", "reset_", "episode_", "reward_", "term_", "info_", "curriculum_"):
        if key.startswith(prefix):
            return f"{prefix[:-1]}/{key[len(prefix) :]}"
    return f"train/{key}"


def read_csv(path: Path) -> list[dict[str, str]]:
    """All rows of a log CSV ([] when absent)."""
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


class RunLogger:
    """Writes ``log.csv`` and TensorBoard events under ``run_dir``; ``start_update`` > 0 when resuming."""

    def __init__(self, run_dir: Path, start_update: int = 0, tensorboard: bool = True):
        self.path = Path(run_dir) / "log.csv"
        self.header: list[str] | None = None
        if start_update > 0 and self.path.is_file():
            try:
                rows = [r for r in read_csv(self.path) if _complete(r) and int(r["update"]) <= start_update]
                with self.path.open(newline="") as fh:
                    header = next(csv.reader(fh), None)
            except (UnicodeDecodeError, csv.Error) as exc:
                raise field_error(
                    self.path, "<file>", f"unreadable ({exc})", "the CSV log contrack train writes"
                ) from None
            with atomic_path(self.path) as tmp, tmp.open("w", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=header or [], restval="", extrasaction="ignore")
                writer.writeheader()
                writer.writerows(rows)
            self.header = header
        elif self.path.exists():
            self.path.unlink()
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(
                str(Path(run_dir) / "tb"), purge_step=start_update + 1 if start_update else None
            )

    def log(self, row: dict[str, float]) -> None:
        """Append one update's row (must contain ``update``)."""
        step = int(row["update"])
        if self.header is None:
            self.header = list(row) + [c for c in EVAL_COLUMNS if c not in row]
            with self.path.open("w", newline="") as fh:
                csv.DictWriter(fh, fieldnames=self.header).writeheader()
        with self.path.open("a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self.header, restval="", extrasaction="ignore")
            writer.writerow({k: _fmt(v) for k, v in row.items()})
        if self.writer is not None:
            for key, value in row.items():
                if key != "update" and isinstance(value, (int, float)) and math.isfinite(value):
                    self.writer.add_scalar(_tb_tag(key), value, step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.flush()
            self.writer.close()
            self.writer = None


def _complete(row: Mapping[Any, str | None]) -> bool:
    """A whole row (every column present) with an integer update."""
    if None in row or any(v is None for v in row.values()):
        return False
    return (row.get("update") or "").isdigit()


def _fmt(value: object) -> object:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.7g}"
    return value
