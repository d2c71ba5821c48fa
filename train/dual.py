"""The task/style dual controller (paper Algorithm 1; docs/training.md#dual-controller).

* ``J`` = mean undiscounted task return (sum of rg) of the last 100 completed episodes, whatever their
  start frame;
* ``J*`` = max of ``J`` over the last 20 updates, the current one included (so ``J / J* <= 1``);
  with ``j_star = "running_max"`` instead ``J* <- max(J, decay * J*)`` over all updates (Algorithm 1's
  running maximum for ``decay = 1``; a slow decay lets one lucky estimate be forgotten), so a task return
  that erodes stays measured against its best and moves weight back to the task
  (docs/training.md#dual-controller);
* after each PPO update: ``lambda <- lambda + eta * (alpha - J / (J* + 1e-8))``, unbounded, ``lambda_0 = 0``;
* the task weight used by an update is ``w = sigmoid(lambda)`` from before it.

While no episode has completed yet, ``J`` is undefined and lambda is left unchanged. The ablations fix
``w`` (1 = fixed task, 0.5 = fixed 1:1); ``J``, ``J*`` and the ratio are still tracked and logged.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from contrack.train.config import DualConfig


def sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x)) if x >= 0 else math.exp(x) / (1.0 + math.exp(x))


class DualController:
    """Holds lambda and its two buffers; see the module docstring."""

    def __init__(self, cfg: DualConfig):
        self.cfg = cfg
        self.lam = float(cfg.lambda_init)
        self.episode_returns: deque[float] = deque(maxlen=cfg.episode_window)
        self.j_history: deque[float] = deque(maxlen=cfg.update_window)
        self.j_star: float | None = None  # the running maximum (j_star = "running_max"); None until J exists
        self.last: dict[str, float] = {}

    @property
    def w_task(self) -> float:
        """The task weight the next PPO update uses."""
        return float(self.cfg.fixed_w) if self.cfg.mode == "fixed" else sigmoid(self.lam)

    def add_episodes(self, task_returns: np.ndarray) -> None:
        """Record the undiscounted rg sums of episodes that just completed."""
        self.episode_returns.extend(float(x) for x in np.asarray(task_returns, dtype=np.float64).ravel())

    def step(self) -> dict[str, float]:
        """After a PPO update: estimate J, J*, the ratio, and move lambda. Returns what to log."""
        w_used = self.w_task
        if self.episode_returns:
            j = float(np.mean(self.episode_returns))
            self.j_history.append(j)
            j_star = self._next_j_star(j)
            ratio = j / (j_star + 1e-8)
            if self.cfg.mode == "adaptive":
                self.lam += self.cfg.eta * (self.cfg.alpha - ratio)
        else:
            j = j_star = ratio = float("nan")
        self.last = {
            "w_task": w_used,
            "lambda": self.lam,
            "w_task_next": self.w_task,
            "J": j,
            "J_star": j_star,
            "ratio": ratio,
        }
        return self.last

    def _next_j_star(self, j: float) -> float:
        """J* after the estimate ``j`` of this update (the window's max, or the decayed running maximum)."""
        if self.cfg.j_star == "window":
            return max(self.j_history)
        self.j_star = j if self.j_star is None else max(j, self.cfg.j_star_decay * self.j_star)
        return self.j_star

    def state_dict(self) -> dict:
        return {
            "lambda": self.lam,
            "episode_returns": list(self.episode_returns),
            "j_history": list(self.j_history),
            "j_star": self.j_star,
        }

    def load_state_dict(self, state: dict) -> None:
        self.lam = float(state["lambda"])
        stored = state.get("j_star")  # absent in checkpoints from before the option
        self.j_star = None if stored is None else float(stored)
        self.episode_returns = deque(state["episode_returns"], maxlen=self.cfg.episode_window)
        self.j_history = deque(state["j_history"], maxlen=self.cfg.update_window)
