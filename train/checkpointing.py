"""Checkpointing a training run: where checkpoints live, when they are written, what is written beside
them, and the checks before a run continues from one (docs/training.md#checkpoints).

* ``RUN/checkpoints/last.pt`` is the resume point: written every ``checkpoint_every`` updates, after
  ``checkpoint_minutes`` of wall time since the last one, at the end and on SIGINT / SIGTERM
  (:class:`Checkpointer`); ``best.pt`` at every periodic evaluation that beats the best so far. Each
  write of ``last.pt`` also rewrites the run folder's ``reset_hist.npy``, ``reset_library.npz``,
  ``eval_curve.csv``, ``replay.json`` and, at most every :data:`PLOT_EVERY_S` (always at the end), the plots.
* The file format is :mod:`contrack.train.checkpoint`'s (tensors and plain values, weights-only loading);
  :func:`load_checkpoint` also refuses a file that is not a whole training checkpoint.
* :func:`resume_config` is the configuration a run continues with: the stored one, refused when the
  clip's content changed, with only the run options :data:`~contrack.train.run_folder.RESUME_OVERRIDABLE`
  changeable.
"""

from __future__ import annotations

import json
import math
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from contrack.core import config_tree
from contrack.core.atomic import atomic_path, write_text_atomic
from contrack.core.errors import UserError
from contrack.train.checkpoint import read_checkpoint, save_checkpoint
from contrack.train.config import RunConfig, TrainConfig, config_from_dict, flag_of, with_overrides
from contrack.train.plots import make_plots
from contrack.train.reset_library import ResetLibrary
from contrack.train.run_folder import RESUME_OVERRIDABLE, clip_changed

CHECKPOINT_NAME = "last.pt"
BEST_CHECKPOINT_NAME = "best.pt"
"""Written at every periodic evaluation that beats the best so far (progress, then contact F1)."""
PLOT_EVERY_S = 60.0
"""Plots are redrawn at a checkpoint when this long has passed since the last drawing (always at the end)."""
CHECKPOINT_KEYS = (
    "clip",
    "clip_sha256",
    "config",
    "update",
    "env_steps",
    "wall_s",
    "policy",
    "ppo",
    "dual",
    "library",
    "episodes",
    "rng",
)
"""Keys without which a file is not a training checkpoint."""


def checkpoint_path(run_dir: str | Path, which: str = "last") -> Path:
    """``RUN/checkpoints/last.pt`` (resume point) or ``best.pt`` (best periodic evaluation)."""
    if which not in ("last", "best"):
        raise UserError(f"--checkpoint must be 'last' or 'best' (got {which!r})")
    return Path(run_dir) / "checkpoints" / (CHECKPOINT_NAME if which == "last" else BEST_CHECKPOINT_NAME)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a training checkpoint (weights-only: no code in the file runs); one-line errors."""
    state = read_checkpoint(path)
    missing = [k for k in CHECKPOINT_KEYS if k not in state]
    if missing:
        raise UserError(f"{path}: not a complete training checkpoint (no {', '.join(missing)})")
    return state


def rng_state(generator: torch.Generator) -> dict[str, Any]:
    """The action-noise generator's and the torch / numpy / python global RNG states."""
    return {
        "generator": generator.get_state(),
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }


def restore_rng(state: dict[str, Any], generator: torch.Generator) -> None:
    """The inverse of :func:`rng_state`."""
    generator.set_state(state["generator"])
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def resume_config(
    run_dir: str | Path, state: dict[str, Any], overrides: dict[tuple[str, ...], Any] | None
) -> TrainConfig:
    """The stored configuration of the checkpoint ``state`` of ``run_dir``, with ``overrides`` (field path ->
    value) of run options only; :class:`UserError` when the clip changed or an override would break the
    exact continuation."""
    problem = clip_changed(state["clip"], state["clip_sha256"])
    if problem is not None:
        raise UserError(
            f"{run_dir}: {problem}; a run continues only on the clip it started on "
            "(start a new run: --overwrite or another --out)"
        )
    try:
        cfg = config_from_dict(TrainConfig, state["config"])
    except (UserError, TypeError, ValueError, AttributeError) as exc:
        raise UserError(f"{checkpoint_path(run_dir)}: config: {exc}") from None
    if overrides:
        overrides = {p: v for p, v in overrides.items() if config_tree.get(cfg, p) != v}
        bad = [p for p in overrides if p[0] != "run" or p[1] not in RESUME_OVERRIDABLE]
        if bad:
            names = ", ".join(flag_of(p) for p in bad)
            raise UserError(f"{run_dir}: {names} cannot change on --resume (the run continues with its stored config)")
        cfg = with_overrides(cfg, overrides)
    return cfg


class Checkpointer:
    """Writes a run's checkpoints and the files beside them (see the module docstring).

    Args:
        run_dir: the run folder.
        run: the run options (``checkpoint_every``, ``checkpoint_minutes``, ``keep_checkpoints``, ``plots``).
        plot_alpha: the dual controller's target ratio drawn on the plots (None: not adaptive).
    """

    def __init__(self, run_dir: Path, run: RunConfig, plot_alpha: float | None):
        self.run_dir, self.run, self.plot_alpha = run_dir, run, plot_alpha
        self._next_save = math.inf
        self._plotted_at = -math.inf

    def start(self) -> None:
        """Start the wall-clock schedule (``checkpoint_minutes`` from now)."""
        self._next_save = self._from_now()

    def due(self, update: int) -> bool:
        """Whether the schedule asks for a checkpoint after ``update`` (every K updates, or time)."""
        return update % self.run.checkpoint_every == 0 or time.monotonic() >= self._next_save

    def write(self, state: dict[str, Any]) -> Path:
        """Write ``last.pt`` (atomically) and restart the wall-clock schedule."""
        path = save_checkpoint(state, checkpoint_path(self.run_dir))
        self._next_save = self._from_now()
        return path

    def write_best(self, state: dict[str, Any]) -> None:
        save_checkpoint(state, checkpoint_path(self.run_dir, "best"))

    def write_run_files(
        self,
        state: dict[str, Any],
        library: ResetLibrary,
        eval_curve: list[dict[str, float]],
        replay: dict[str, Any] | None,
        final: bool,
    ) -> None:
        """The files beside ``last.pt``: the numbered copy (``keep_checkpoints``), reset histogram, library
        state, eval curve, reference replay, and the plots when ``final`` or :data:`PLOT_EVERY_S` after the last."""
        run_dir = self.run_dir
        if self.run.keep_checkpoints:
            save_checkpoint(state, checkpoint_path(run_dir).with_name(f"ckpt_{state['update']:06d}.pt"))
        with atomic_path(run_dir / "reset_hist.npy") as tmp:
            np.save(tmp, state["reset_hist"])
        with atomic_path(run_dir / "reset_library.npz") as tmp:
            np.savez(
                tmp,
                ema_len=library.ema_len,
                best_len=library.best_len,
                survival_ratio=library.survival_ratio(),
                sampling_probs=library.sampling_probs(),
                boundary_candidates=library.boundary_candidates(),
                states=library.states,
            )
        if eval_curve:
            keys = list(eval_curve[0])
            lines = [",".join(keys)] + [",".join(_csv_num(r.get(k)) for k in keys) for r in eval_curve]
            write_text_atomic(run_dir / "eval_curve.csv", "\n".join(lines) + "\n")
        if replay is not None:
            write_text_atomic(run_dir / "replay.json", json.dumps(replay, indent=2) + "\n")
        if not self.run.plots or not (final or time.monotonic() - self._plotted_at >= PLOT_EVERY_S):
            return
        self._plotted_at = time.monotonic()
        make_plots(run_dir, alpha=self.plot_alpha, replay_progress=None if replay is None else replay.get("progress"))

    def _from_now(self) -> float:
        return time.monotonic() + 60.0 * self.run.checkpoint_minutes if self.run.checkpoint_minutes > 0 else math.inf


def _csv_num(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    return f"{v:.7g}" if isinstance(v, float) else str(v)
