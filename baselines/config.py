"""Settings of the SPIDER-like sampling baseline (:mod:`contrack.baselines.spider`), as frozen dataclasses.

A module of its own, light to import (no MuJoCo), so ``contrack spider``'s flags can be built from the
defaults without loading the simulator. The meaning of every setting is in :mod:`contrack.baselines.spider`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from contrack.baselines.sampling import SamplingConfig

RATE_HZ = 60.0
DEFAULT_ARM_MAX_OFFSET = 0.15
"""The sampler's default arm offset bound (rad); ConTrack's arm residual range is 0.01 (``--arm-scale``)."""


GUIDANCE_MODES = ("object", "contact")
COMMIT_RULES = ("best", "mean")
AGGREGATES = ("max", "mean")


@dataclass(frozen=True)
class WindowGuidanceSchedule:
    """Guidance gain per optimiser iteration within a replanning window (:mod:`contrack.baselines.spider`).

    ``mode``: ``object`` pulls each object toward its reference pose (the virtual object controller,
    :mod:`contrack.sim.virtual_object`); ``contact`` pulls the reference contact points on the object toward
    the matching robot links (SPIDER's virtual contact guidance, :mod:`contrack.sim.contact_guidance`), the
    sites whose link is not in contact toward their reference position with ``free_ratio`` x the gain.
    """

    gain: float = 100.0  # g0, k_p of iteration 0 (1/s^2 per unit mass / inertia); 0 = no guidance
    final_ratio: float = 0.1  # gain of the last guided iteration / g0
    guided_fraction: float = 0.5  # share of the iterations that are guided
    mode: str = field(default="object", metadata={"choices": GUIDANCE_MODES})
    free_ratio: float = 1.0  # contact mode: stiffness of the sites not in contact / gain (SPIDER: the same)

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
class RobustConfig:
    """Robustification over randomised physics groups (SPIDER's domain-randomised worst case).

    With ``groups`` = K > 1 every sample is simulated in K worlds (K x the samples in envs): group 0 the
    nominal model, groups 1..K-1 drawn once per run (seeded) with object mass, friction and actuator gain
    scales uniform in ``[1 - r, 1 + r]`` (:class:`contrack.sim.physics.ModelParams`); a sample's cost is the
    ``aggregate`` (``max``: the worst group, as SPIDER; or ``mean``) of its group costs.
    """

    groups: int = 1  # 1 = off
    mass_scale: float = 0.3
    friction_scale: float = 0.3
    kp_scale: float = 0.2
    kd_scale: float = 0.2
    aggregate: str = field(default="max", metadata={"choices": AGGREGATES})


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
    arm_max_offset: float = DEFAULT_ARM_MAX_OFFSET  # rad, |delta| bound
    finger_max_offset: float = 0.6
    cost: CostWeights = field(default_factory=CostWeights)
    guidance: WindowGuidanceSchedule = field(default_factory=WindowGuidanceSchedule)
    # which plan a window commits: "best" = the best evaluated unguided sample, "mean" = the optimiser's mean
    # after its last iteration (SPIDER's rule); none = the mode's default (object: best, contact: mean)
    commit: str | None = field(default=None, metadata={"choices": COMMIT_RULES})
    robust: RobustConfig = field(default_factory=RobustConfig)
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
    def commit_rule(self) -> str:
        """``commit``, or the guidance mode's default: ``mean`` (SPIDER's) with contact guidance, else ``best``."""
        if self.commit is not None:
            return self.commit
        return "mean" if self.guidance.mode == "contact" and self.guidance.gain > 0 else "best"

    @property
    def method(self) -> str:
        """``spider`` (object guidance), ``spider-contact`` or ``spider-noguide``; ``-best`` / ``-mean`` when the
        commit rule is not the mode's default, ``-robust<K>`` with K physics groups, ``-arm<X>`` with an arm
        offset bound X other than the default 0.15 rad (``--arm-scale``)."""
        if self.guidance.gain <= 0:
            name, default = "spider-noguide", "best"
        elif self.guidance.mode == "contact":
            name, default = "spider-contact", "mean"
        else:
            name, default = "spider", "best"
        if self.commit_rule != default:
            name += f"-{self.commit_rule}"
        if self.robust.groups > 1:
            name += f"-robust{self.robust.groups}"
        if self.arm_max_offset != DEFAULT_ARM_MAX_OFFSET:
            name += f"-arm{self.arm_max_offset:g}"
        return name

    def validate(self) -> None:
        shift = self.replan_steps / self.knot_steps
        if self.knot_steps < 1 or self.replan_steps < 1 or abs(shift - round(shift)) > 1e-9:
            raise ValueError("replan_s must be a positive multiple of knot_dt_s (both >= 1/60 s)")
        if round(shift) > self.num_knots:
            raise ValueError("replan_s must not exceed horizon_s")
        g, r = self.guidance, self.robust
        if g.mode not in GUIDANCE_MODES or (self.commit is not None and self.commit not in COMMIT_RULES):
            raise ValueError(f"guidance.mode must be one of {GUIDANCE_MODES}, commit one of {COMMIT_RULES}")
        if g.gain < 0 or g.free_ratio < 0:
            raise ValueError("guidance.gain and guidance.free_ratio must be >= 0")
        if r.groups < 1 or r.aggregate not in AGGREGATES:
            raise ValueError(f"robust.groups must be >= 1, robust.aggregate one of {AGGREGATES}")
        if not all(0.0 <= x < 1.0 for x in (r.mass_scale, r.friction_scale, r.kp_scale, r.kd_scale)):
            raise ValueError("robust scales must be half-ranges in [0, 1)")
        if self.arm_max_offset <= 0 or self.finger_max_offset <= 0:
            raise ValueError("arm_max_offset and finger_max_offset must be > 0")


ARM_NOISE_PER_OFFSET = 0.2
"""``--arm-scale X``: arm noise = 0.2 X (the defaults' 0.03 rad noise for 0.15 rad offsets)."""


def with_arm_scale(config: SpiderConfig, scale: float) -> SpiderConfig:
    """``config`` with arm offsets bounded by ``scale`` rad around the reference and arm noise
    ``ARM_NOISE_PER_OFFSET * scale`` (``--arm-scale``; 0.01 = ConTrack's residual range)."""
    if not scale > 0:
        raise ValueError(f"arm scale must be > 0 (got {scale})")
    return replace(config, arm_max_offset=float(scale), arm_noise=ARM_NOISE_PER_OFFSET * float(scale))


def _steps(seconds: float) -> int:
    return int(round(seconds * RATE_HZ))
