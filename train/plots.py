"""Training plots in ``RUN/plots/`` (matplotlib, Agg backend), drawn from the run folder's files.

* ``dual.png``: w_task and lambda over updates;
* ``task_ratio.png``: J / J* (with alpha) and J, J* over updates;
* ``reset_hist.png``: the reset-frame histogram over training (frame x update, 2-D);
* ``progress.png``: evaluation progress over updates (when periodic evaluation ran), with the reference
  replay's progress as a line when ``replay_progress`` is given.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from contrack.core.atomic import atomic_path
from contrack.train.logger import read_csv


def _column(rows: list[dict[str, str]], key: str) -> np.ndarray:
    return np.array([float(r[key]) if r.get(key) not in (None, "") else np.nan for r in rows])


def _bin_updates(hist: np.ndarray, max_bins: int) -> np.ndarray:
    """Sum consecutive updates so at most ``max_bins`` columns remain (resets per update are few)."""
    n = hist.shape[0]
    if n <= max_bins:
        return hist
    edges = np.linspace(0, n, max_bins + 1).astype(int)
    return np.add.reduceat(hist, edges[:-1], axis=0)


def make_plots(run_dir: str | Path, alpha: float | None = None, replay_progress: float | None = None) -> list[Path]:
    """Draw every plot the run folder has data for; return the written paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    out_dir = run_dir / "plots"
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    rows = read_csv(run_dir / "log.csv")

    def save(fig, name: str) -> None:
        path = out_dir / name
        fig.tight_layout()
        with atomic_path(path) as tmp:  # a killed run leaves no half-written image
            fig.savefig(tmp, dpi=110, format="png")
        plt.close(fig)
        written.append(path)

    if rows:
        u = _column(rows, "update")
        fig, ax = plt.subplots(figsize=(6, 3.5))
        (l1,) = ax.plot(u, _column(rows, "w_task"), label="w_task = sigmoid(lambda)")
        ax.set_xlabel("update")
        ax.set_ylabel("w_task")
        ax.set_ylim(-0.02, 1.02)
        ax2 = ax.twinx()
        (l2,) = ax2.plot(u, _column(rows, "lambda"), color="tab:orange", label="lambda")
        ax2.set_ylabel("lambda")
        ax.legend(handles=[l1, l2], loc="best", fontsize=8)
        ax.set_title("dual controller")
        save(fig, "dual.png")

        fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
        a1.plot(u, _column(rows, "ratio"), label="J / J*")
        if alpha is not None:
            a1.axhline(alpha, color="k", ls="--", lw=0.8, label=f"alpha = {alpha:g}")
        a1.set_ylabel("task return ratio")
        a1.legend()
        a2.plot(u, _column(rows, "J"), label="J (mean of last episodes)")
        a2.plot(u, _column(rows, "J_star"), label="J* (max over window)")
        a2.set_xlabel("update")
        a2.set_ylabel("task return")
        a2.legend()
        save(fig, "task_ratio.png")

    hist_path = run_dir / "reset_hist.npy"
    if hist_path.is_file():
        hist = np.load(hist_path)
        if hist.size:
            fig, ax = plt.subplots(figsize=(6, 3.8))
            from matplotlib.colors import PowerNorm

            binned = _bin_updates(hist, max_bins=100)
            frac = binned / np.maximum(binned.sum(1, keepdims=True), 1)
            im = ax.imshow(
                frac.T,
                aspect="auto",
                origin="lower",
                interpolation="nearest",
                cmap="viridis",
                norm=PowerNorm(gamma=0.4, vmin=0.0, vmax=max(float(frac.max()), 1e-9)),
                extent=(0.5, hist.shape[0] + 0.5, -0.5, hist.shape[1] - 0.5),
            )
            fig.colorbar(im, ax=ax, label="fraction of resets (power scale)")
            ax.set_xlabel("update")
            ax.set_ylabel("reset frame")
            ax.set_title("reset-frame histogram over training")
            save(fig, "reset_hist.png")

    evals = read_csv(run_dir / "eval_curve.csv")
    if evals:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(
            _column(evals, "update"), _column(evals, "progress"), marker="o", ms=3, label="policy (eval from frame 0)"
        )
        if replay_progress is not None:
            ax.axhline(replay_progress, color="k", ls="--", lw=0.8, label="reference replay")
        ax.set_xlabel("update")
        ax.set_ylabel("progress")
        ax.set_ylim(-0.02, 1.02)
        ax.legend()
        save(fig, "progress.png")
    return written
