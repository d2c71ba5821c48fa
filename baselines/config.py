"""Settings of the SPIDER-like sampling baseline (:mod:`contrack.baselines.spider`), as frozen dataclasses.

A module of its own, light to import (no MuJoCo), so ``contrack spider``'s flags can be built from the
defaults without loading the simulator. The meaning of every setting is in :mod:`contrack.baselines.spider`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from contrack.baselines.sampling import SamplingConfig

RATE_HZ = 60.0


@dataclass(frozen=True)
class WindowGuidanceSchedule:
    """Virtual object gain per optimiser iteration within a replanning window (:mod:`contrack.baselines.spider`)."""

    gain: float = 100.0  # g0, k_p of iteration 0 (1/s^2 per unit mass / inertia); 0 = no guidance
    final_ratio: float = 0.1  # gain of the last guided iteration / g0
    guided_fraction: float = 0.5  # share of the iterations that are guided

    def num_guided(self, iterations: int) -> int:
        if self.gain <= 0 or iterations < 2:
            return 0
        return min(iterations - 1, max(1, int(round(self.guided_fraction * iterations))))

    def gain_at(self, iteration: int, iterations: int) -> float:
        k_g = self.num_guided(iterations)
        if iteration >= k_g:
            return 0.0
        if k_g == 1:
            return float(self.gain)
        return float(self.gain * self.final_ratio ** (iteration / (k_g - 1)))

    def gains(self, iterations: int) -> np.ndarray:
        """(K,) the gain of every iteration."""
        return np.array([self.gain_at(i, iterations) for i in range(iterations)])


@dataclass(frozen=True)
class CostWeights:
    """Per-step cost weights (:mod:`contrack.baselines.spider`): object pose (per m, per rad), mean |joint
    error| (per rad)."""

    obj_pos: float = 1.0
    obj_rot: float = 0.3
    arm: float = 0.3
    finger: float = 0.03
    fail: float = 1.0  # per step after the object broke 0.10 m / 1.00 rad
    assist: float = 0.05  # per unit of virtual-controller help (object weights), guided iterations only


@dataclass(frozen=True)
class SpiderConfig:
    """Everything :func:`contrack.baselines.spider.run_spider` needs besides the clip. Defaults finish a 3 s clip
    in a few minutes on 2 cores."""

    horizon_s: float = 1.6
    knot_dt_s: float = 0.4
    replan_s: float = 0.4  # must be a multiple of knot_dt_s
    # 128 samples x <= 16 iterations per window; stop after 3 stalled (< 1 % gain) unguided iterations in a row
    sampling: SamplingConfig = field(
        default_factory=lambda: SamplingConfig(num_samples=128, max_iterations=16, improvement_check_steps=3)
    )
    arm_noise: float = 0.03  # rad, per-dimension noise scale
    finger_noise: float = 0.15
    arm_max_offset: float = 0.15  # rad, |delta| bound
    finger_max_offset: float = 0.6
    cost: CostWeights = field(default_factory=CostWeights)
    guidance: WindowGuidanceSchedule = field(default_factory=WindowGuidanceSchedule)
    threads: int = 0  # rollout threads; 0 = all cores
    seed: int = 0

    @property
    def knot_steps(self) -> int:
        return _steps(self.knot_dt_s)

    @property
    def num_knots(self) -> int:
        return max(1, int(round(self.horizon_s / self.knot_dt_s)))

    @property
    def horizon_steps(self) -> int:
        return self.num_knots * self.knot_steps

    @property
    def replan_steps(self) -> int:
        return _steps(self.replan_s)

    @property
    def method(self) -> str:
        return "spider" if self.guidance.gain > 0 else "spider-noguide"

    def validate(self) -> None:
        shift = self.replan_steps / self.knot_steps
        if self.knot_steps < 1 or self.replan_steps < 1 or abs(shift - round(shift)) > 1e-9:
            raise ValueError("replan_s must be a positive multiple of knot_dt_s (both >= 1/60 s)")
        if round(shift) > self.num_knots:
            raise ValueError("replan_s must not exceed horizon_s")


def _steps(seconds: float) -> int:
    return int(round(seconds * RATE_HZ))
