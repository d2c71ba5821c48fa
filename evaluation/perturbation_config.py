"""Settings of the perturbed evaluation (:mod:`contrack.evaluation.perturbation`), light to import (no MuJoCo),
so ``contrack eval``'s ``--set perturb.*`` can be built without loading the simulator."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from contrack.sim.config import EnvConfig


@dataclass(frozen=True)
class PerturbationConfig:
    """Settings of the perturbed evaluation (module docstring); ``--set perturb.<field>=VALUE``.

    Scale fields are half-ranges ``r`` of a uniform factor in ``[1 - r, 1 + r]`` (0 = nominal).
    """

    episodes: int = 8  # perturbed episodes, each its own draw
    seed: int = 0
    mass_scale: float = 0.3  # object mass and inertia
    friction_scale: float = 0.3  # every contact's sliding friction
    kp_scale: float = 0.2  # actuator stiffness
    kd_scale: float = 0.2  # actuator damping
    qpos_noise_std: float = 0.005  # actor observation noise, pose part (rad / m / quaternion units)
    qvel_noise_std: float = 0.05  # actor observation noise, velocity part (rad/s, m/s)
    action_delay_steps: int = 1  # commands reach the robot this many 1/60 s steps late
    object_pos_noise_m: float = 0.005  # radius of the horizontal disc of initial object offsets
    object_yaw_noise_deg: float = 5.0  # initial object turn about the vertical, uniform in +-

    def __post_init__(self) -> None:
        scales = (self.mass_scale, self.friction_scale, self.kp_scale, self.kd_scale)
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1 (got {self.episodes})")
        if not all(0.0 <= r < 1.0 for r in scales):
            raise ValueError(f"mass / friction / kp / kd scales must be half-ranges in [0, 1) (got {scales})")
        others = (self.qpos_noise_std, self.qvel_noise_std, self.object_pos_noise_m, self.object_yaw_noise_deg)
        if self.action_delay_steps < 0 or min(others) < 0:
            raise ValueError("noises, offsets and action_delay_steps must be >= 0")

    @classmethod
    def nominal(cls, episodes: int = 1, seed: int = 0) -> PerturbationConfig:
        """Every half-range, noise, delay and offset 0: ``episodes`` copies of the nominal evaluation."""
        zero = {f.name: 0 for f in dataclasses.fields(cls) if f.name not in ("episodes", "seed")}
        return cls(episodes=episodes, seed=seed, **zero)

    def env_config(self, base: EnvConfig) -> EnvConfig:
        """``base`` with ``episodes`` envs, seeded with ``seed``, and this observation noise."""
        obs = dataclasses.replace(base.obs, qpos_noise_std=self.qpos_noise_std, qvel_noise_std=self.qvel_noise_std)
        return dataclasses.replace(base, num_envs=self.episodes, seed=self.seed, obs=obs)


@dataclass(frozen=True)
class EvalTree:
    """``contrack eval``'s configuration tree: ``--set perturb.<field>=VALUE`` (with ``--perturb``)."""

    perturb: PerturbationConfig = field(default_factory=PerturbationConfig)


__all__ = ["EvalTree", "PerturbationConfig"]
