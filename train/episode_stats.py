"""One update's statistics of the training rollout, and their part of the ``log.csv`` row.

:class:`EpisodeStats` sums, over the rollout's env steps, the per-step means (over envs) of the reward
groups, of every named reward term and of every scalar ``info`` entry, and lists the episodes that ended
(length, start and end frame, returns per group, terminated or timed out) with the reset library's
bookkeeping of those reset calls. :meth:`EpisodeStats.row` turns them into the columns ``reward_*``,
``episode_*``, ``reset_*``, ``term_*``, ``info_*`` and ``curriculum_*`` (docs/training.md#logs-and-plots).
"""

from __future__ import annotations

import numpy as np

from contrack.sim.api import StepResult
from contrack.train.reset_library import ResetLibrary

GROUPS = ("rg", "rs", "rp")


class EpisodeStats:
    """Accumulators of one update (a fresh instance per rollout) for ``num_envs`` envs of a ``num_frames`` clip."""

    def __init__(self, num_envs: int, num_frames: int):
        self.num_envs, self.num_frames = num_envs, num_frames
        self.steps = 0
        self.rewards = dict.fromkeys(GROUPS, 0.0)  # sums over steps of the mean over envs
        self.terms: dict[str, float] = {}
        self.info: dict[str, float] = {}
        self.lengths: list[int] = []  # of the episodes that ended
        self.starts: list[int] = []
        self.ends: list[int] = []
        self.returns: dict[str, list[float]] = {g: [] for g in GROUPS}  # undiscounted, per group
        self.terminated = 0
        self.timeouts = 0
        self.reset_calls = 0
        self.overwritten = 0  # reset library states replaced

    def add_step(self, res: StepResult) -> None:
        """One env step: the means over envs of its rewards, terms and scalar info."""
        for g in GROUPS:
            self.rewards[g] += float(np.mean(res.rewards[g]))
        for k, v in res.terms.items():
            self.terms[k] = self.terms.get(k, 0.0) + float(np.mean(v))
        for k, v in res.info.items():
            v = np.asarray(v)
            if v.shape == (self.num_envs,) and v.dtype.kind in "fiub":
                self.info[k] = self.info.get(k, 0.0) + float(np.mean(v))
        self.steps += 1

    def add_episodes(
        self,
        lengths: np.ndarray,
        starts: np.ndarray,
        ends: np.ndarray,
        returns: dict[str, np.ndarray],
        terminated: np.ndarray,
        overwritten: int,
    ) -> None:
        """The episodes of one reset call: lengths, start / end frames, returns per group, which terminated."""
        self.lengths += lengths.tolist()
        self.starts += starts.tolist()
        self.ends += ends.tolist()
        for g in GROUPS:
            self.returns[g] += returns[g].tolist()
        self.terminated += int(terminated.sum())
        self.timeouts += int((~terminated).sum())
        self.overwritten += overwritten
        self.reset_calls += 1

    def row(self, library: ResetLibrary, reset_counts: np.ndarray, thresholds: tuple[float, float]) -> dict[str, float]:
        """The update's columns of ``log.csv``; ``reset_counts`` (T,): the update's resets per start frame,
        ``thresholds``: the env's pose-break thresholds after the update."""
        steps = max(self.steps, 1)
        t_last = self.num_frames - 1
        row = {f"reward_{g}": self.rewards[g] / steps for g in GROUPS}
        row.update(
            {
                "episode_count": len(self.lengths),
                "episode_len": _mean(self.lengths),
                "episode_start": _mean(self.starts),
                "episode_end_progress": _mean(self.ends) / t_last if self.ends else float("nan"),
                "episode_success": _mean([float(e >= t_last) for e in self.ends]),
                **{f"episode_{g}": _mean(self.returns[g]) for g in GROUPS},
                "episode_terminated": self.terminated,
                "episode_timeouts": self.timeouts,
                "reset_overwritten": self.overwritten,
                "reset_calls": self.reset_calls,
                "reset_ema_len_mean": float(library.ema_len.mean()),
                "reset_u_mean": float(library.survival_ratio().mean()),
                "reset_best_len_mean": float(library.best_len.mean()),
                "reset_frame_mean": float(np.average(np.arange(self.num_frames), weights=reset_counts))
                if reset_counts.sum()
                else float("nan"),
            }
        )
        row.update({f"term_{k}": v / steps for k, v in self.terms.items()})
        row.update({f"info_{k}": v / steps for k, v in self.info.items()})
        row["curriculum_pos_threshold"], row["curriculum_rot_threshold"] = (float(x) for x in thresholds)
        return row


def _mean(x: list[int] | list[float]) -> float:
    return float(np.mean(x)) if x else float("nan")
