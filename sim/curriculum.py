"""The pose-break thresholds of a batch of envs and the release's threshold curriculum.

An episode terminates when some object is more than ``pos_threshold`` (m) or ``rot_threshold`` (rad) from
its reference pose. With ``TerminationConfig.curriculum`` on, the thresholds tighten as training succeeds:
after each reset call the success rate of the episodes that just ended enters an EMA (``ema_alpha``,
starting at 0), ``w = clip((ema - sr_low) / (sr_high - sr_low), 0, 1)`` and each threshold becomes
``(1 - w) * start + w * final`` (0.10 -> 0.05 m, 1.00 -> 0.50 rad by default). In evaluation mode the
start values hold and the curriculum is not updated (see docs/simulation.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from contrack.sim.config import TerminationConfig


class ThresholdCurriculum:
    """The current thresholds (:attr:`thresholds`) and the state of the curriculum over them."""

    def __init__(self, config: TerminationConfig):
        self.config = config
        self.eval_mode = False
        self.success_ema = 0.0
        self.pos_threshold = config.pos_threshold
        self.rot_threshold = config.rot_threshold

    @property
    def thresholds(self) -> tuple[float, float]:
        """The pose-break thresholds in force (m, rad): the start values in evaluation mode."""
        if self.eval_mode:
            return self.config.pos_threshold, self.config.rot_threshold
        return self.pos_threshold, self.rot_threshold

    def update(self, success: np.ndarray | float) -> None:
        """Fold the success (bool per ending episode, or a rate) of one reset call into the EMA and thresholds;
        a no-op with the curriculum off, in evaluation mode, or for no episode."""
        tc = self.config
        s = np.asarray(success, dtype=np.float64).reshape(-1)
        if not tc.curriculum or self.eval_mode or s.size == 0:
            return
        self.success_ema = (1.0 - tc.ema_alpha) * self.success_ema + tc.ema_alpha * float(s.mean())
        w = float(np.clip((self.success_ema - tc.sr_low) / (tc.sr_high - tc.sr_low), 0.0, 1.0))
        self.pos_threshold = (1.0 - w) * tc.pos_threshold + w * tc.final_pos_threshold
        self.rot_threshold = (1.0 - w) * tc.rot_threshold + w * tc.final_rot_threshold

    def state_dict(self) -> dict[str, Any]:
        return {
            "success_ema": self.success_ema,
            "pos_threshold": self.pos_threshold,
            "rot_threshold": self.rot_threshold,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.success_ema = float(state["success_ema"])
        self.pos_threshold = float(state["pos_threshold"])
        self.rot_threshold = float(state["rot_threshold"])
