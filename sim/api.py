"""The contract between the batched tracking environment and the things that drive it.

The trainer (:mod:`contrack.train`), the sampling baseline (:mod:`contrack.baselines`) and evaluation
(:mod:`contrack.evaluation`) only use what is declared here, so the MuJoCo CPU implementation in
:mod:`contrack.sim` can be swapped for another physics backend without touching them.

Episode flow (release semantics, docs/simulation.md#episode-flow): a reset puts env ``i`` into a full physics
state at start frame ``k``; each :meth:`TrackingEnvAPI.step` applies ``q_tar = q_ref[frame] + clip(a) *
scale`` for two physics steps, scores the post-step state against the reference at the same ``frame``,
then advances ``frame`` by one. An env whose episode ended (``terminated`` or ``truncated``) stays ended
until the driver calls :meth:`TrackingEnvAPI.reset_envs`; the driver chooses the start frames and states
(the reset library does, in training).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass
class StepResult:
    """What one batched step returns. Shapes use N environments."""

    obs: np.ndarray  # (N, obs_dim) float32: actor observation after the step
    critic_obs: np.ndarray  # (N, critic_obs_dim) float32
    rewards: dict[str, np.ndarray]  # "rg", "rs", "rp": (N,) float32 group sums, every term already x 1/60
    terms: dict[str, np.ndarray]  # each named reward term (N,), weighted and x 1/60 (sums to the groups)
    terminated: np.ndarray  # (N,) bool: an object broke the position / rotation threshold
    truncated: np.ndarray  # (N,) bool: time-out, the step whose target was the last frame (bootstrap)
    frame: np.ndarray  # (N,) int: the reference frame this step was scored against
    info: dict[str, np.ndarray] = field(default_factory=dict)  # e.g. obj_pos_err (N,), obj_rot_err (N,), unstable (N,)
    # info keys of contrack.sim.env.TrackingEnv (O objects, H hands, L = 10 link groups):
    #   obj_pos_err, obj_rot_err (N,) mean over objects; obj_pos_err_o, obj_rot_err_o (N, O);
    #   obj_pos_err_max, obj_rot_err_max (N,); arm_err, finger_err (N,) mean |q - q_ref| (rad);
    #   contact_sim, contact_ref (N, O, H, L) bool; contact_points_sim, contact_points_ref (N, O, H, L, 3)
    #   object frame; contact_pt_err (N, O, H, L) |y_sim - y_ref|; unstable (N,) bool (physics diverged:
    #   terminated, zero rewards, state replaced by the reference state of its frame); frozen (N,) bool
    #   (an env that had already ended and was not reset: not stepped, flags repeated, zero rewards).


class TrackingEnvAPI(Protocol):
    num_envs: int
    num_frames: int  # T at the action rate (60 Hz)
    obs_dim: int
    critic_obs_dim: int
    action_dim: int  # 19 * H
    state_dim: int  # length of one captured physics state

    def reference_states(self) -> np.ndarray:
        """(T, state_dim): the reference as physics states, finite-difference velocities (reset library init)."""
        ...

    def reset_envs(self, env_ids: np.ndarray, start_frames: np.ndarray, states: np.ndarray | None = None) -> np.ndarray:
        """Put ``env_ids`` into ``states`` (default: the reference states) at ``start_frames``; return their obs."""
        ...

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every env by one action step (1/60 s). ``actions`` (N, action_dim), clipped to [-1, 1]."""
        ...

    def capture_states(self, env_ids: np.ndarray | None = None) -> np.ndarray:
        """(n, state_dim): the full physics state of each env (what ``reset_envs`` restores exactly)."""
        ...

    def observations(self) -> tuple[np.ndarray, np.ndarray]:
        """Current (obs, critic_obs) of every env."""
        ...


class CurriculumEnvAPI(Protocol):
    """Optional capabilities an env may add to :class:`TrackingEnvAPI` (``contrack.sim.env.TrackingEnv`` has
    them all); drivers check with ``hasattr``."""

    thresholds: tuple[float, float]  # current pose-break thresholds (m, rad)

    def update_curriculum(self, success: np.ndarray | float) -> None:
        """Success (bool per ending episode, or their rate) of the episodes that just ended: threshold curriculum."""
        ...

    def set_eval_mode(self, on: bool = True) -> None:
        """While on: evaluation thresholds (0.10 m / 1.00 rad), the curriculum is ignored."""
        ...

    def state_dict(self) -> dict:
        """Env-level state for checkpoints (curriculum, RNG, counters)."""
        ...

    def load_state_dict(self, state: dict) -> None: ...


class GuidedEnvAPI(Protocol):
    """Optional capabilities for open-loop targets and virtual object guidance (``contrack.sim.env.TrackingEnv``
    has them): the SPIDER-like sampler, trajectory evaluation and the DexMachina-like preset use them."""

    def step_targets(self, q_target: np.ndarray) -> StepResult:
        """Like ``step`` with absolute joint position targets ``q_target`` (N, action_dim) instead of residuals."""
        ...

    def set_virtual_gain(self, gains: np.ndarray | float, damping: np.ndarray | float | None = None) -> None:
        """Per-env virtual object controller gains k_p (1/s^2, per unit mass / inertia) and optional k_d (1/s);
        0 = off (exactly the env without it). See ``contrack.sim.virtual_object``."""
        ...

    @property
    def virtual_wrench(self) -> np.ndarray:
        """(N, O, 6) the virtual wrench each env received in the last step (world frame, at the COM)."""
        ...
