"""The DexMachina-like guidance schedule: the virtual-object gain over the training updates, decaying as
tracking improves (:class:`contrack.train.config.GuidanceConfig`; the wrench itself is the simulator's,
:mod:`contrack.sim.virtual_object`). Only the training env is guided; evaluation envs never are.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from contrack.core.errors import UserError
from contrack.sim.api import GuidedEnvAPI, TrackingEnvAPI
from contrack.train.config import GuidanceConfig


class GuidanceGainDecay:
    """The gain of the next update (:attr:`gain`); :meth:`step` after every update moves it."""

    def __init__(self, cfg: GuidanceConfig, total_updates: int):
        self.cfg = cfg
        self.total_updates = int(total_updates)
        self.gain = float(cfg.gain_init)
        self.enabled = cfg.gain_init > 0.0
        self._window: list[float] = []

    def step(self, update: int, episode_end_progress: float) -> float:
        """Record one update's mean training-episode end progress; return the gain for the next update."""
        c = self.cfg
        if np.isfinite(episode_end_progress):
            self._window = (self._window + [float(episode_end_progress)])[-c.check_every :]
        check = update >= c.wait_updates and update % c.check_every == 0 and len(self._window) == c.check_every
        if self.gain > 0.0 and check and float(np.mean(self._window)) >= c.progress_threshold:
            self.gain *= c.decay
        if self.gain < c.min_gain or update >= (1.0 - c.zero_fraction) * self.total_updates:
            self.gain = 0.0
        return self.gain

    def apply(self, env: TrackingEnvAPI) -> None:
        """Give the training env the current gain (nothing when guidance is off); :class:`UserError` for an
        env without virtual object controllers."""
        if not self.enabled:
            return
        if not isinstance(env, GuidedEnvAPI):
            raise UserError("guidance (--guidance-gain) needs an env with virtual object controllers (the MuJoCo env)")
        env.set_virtual_gain(self.gain)

    def state_dict(self) -> dict[str, Any]:
        return {"gain": self.gain, "window": list(self._window)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore the gain and window (the schedule's length follows the resumed run's ``--updates``)."""
        self.gain, self._window = float(state["gain"]), list(state["window"])
