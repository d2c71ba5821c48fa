"""The contract between the batched tracking environments and the code that drives them.

The trainer (:mod:`contrack.train`), the episode runner (:mod:`contrack.evaluation.episodes`) and the
sampling baseline's evaluation call only what is declared here, so another env (the point-mass env of
``--env toy``, another physics backend) drops in without touching them:

* :class:`TrackingEnvAPI`: what every env kind provides (sizes, resets, residual and absolute-target
  steps, state capture, observations, the evaluation mode and threshold curriculum, env-level state for
  checkpoints). :class:`contrack.sim.env.TrackingEnv` (MuJoCo) and
  :class:`contrack.sim.point_mass_env.PointMassTrackingEnv` implement it.
* :class:`GuidedEnvAPI`: :class:`TrackingEnvAPI` plus virtual guidance (a PD wrench pulling each object
  toward its reference pose, :mod:`contrack.sim.virtual_object`, and the virtual contact guidance pulling
  its reference contact points toward the robot links, :mod:`contrack.sim.contact_guidance`); the MuJoCo
  env has it. Drivers that guide test ``isinstance(env, GuidedEnvAPI)`` (the protocols are
  ``runtime_checkable``).
* :class:`PerturbableEnvAPI`: :class:`TrackingEnvAPI` plus per-env physics parameters (object mass,
  friction, actuator gain scales, :class:`contrack.sim.physics.ModelParams`) and displaced object starts:
  the perturbed evaluation and the sampler's robustification groups need it; the MuJoCo env has it.
* :data:`STEP_INFO`: the one declared layout of a step's ``info`` (key -> shape, dtype, the value of an
  env that was not stepped); :data:`EPISODE_INFO` the keys every env provides.

Code that needs the MuJoCo scene itself (rendering, the real-robot export, the sampling baseline's
planner, trajectory re-simulation: model, state layout, clip) takes the concrete
:class:`~contrack.sim.env.TrackingEnv`, which :func:`contrack.sim.factory.make_replay_env` builds.

Episode flow (release semantics): a reset puts env ``i`` into a full physics state at start frame ``k``;
each :meth:`TrackingEnvAPI.step` applies ``q_tar = q_ref[frame] + clip(a, -1, 1) * action_scale``
(:meth:`TrackingEnvAPI.step_targets` takes ``q_tar`` itself) for the env's physics sub-steps, scores the
post-step state against the reference at the same ``frame``, then advances ``frame`` by one. An env whose
episode ended (``terminated`` or ``truncated``) stays ended until the driver calls
:meth:`TrackingEnvAPI.reset_envs`; the driver chooses the start frames and states (the reset library
does, in training).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from contrack.sim.physics import ModelParams


@dataclass(frozen=True)
class InfoField:
    """One key of a step's ``info``.

    Attributes:
        dims: the shape after the env axis N: ``"O"`` objects, ``"H"`` hands, ``"L"`` link groups
            (10 per hand) or a size.
        dtype: the dtype :class:`~contrack.sim.env.TrackingEnv` gives (another env: the same kind,
            float or bool).
        fill: the value an env that was not stepped (frozen: its episode had ended) shows.
        doc: what the value is.
    """

    dims: tuple[str | int, ...]
    dtype: type[np.generic]
    fill: float | bool
    doc: str

    def shape(self, num_envs: int, sizes: dict[str, int]) -> tuple[int, ...]:
        """The full shape for ``num_envs`` envs and the sizes of ``O``, ``H``, ``L``."""
        return (num_envs, *(sizes[d] if isinstance(d, str) else d for d in self.dims))


_F, _B = np.float64, np.bool_
STEP_INFO: dict[str, InfoField] = {
    "obj_pos_err": InfoField((), _F, 0.0, "object position error |p - p_ref| (m), mean over objects"),
    "obj_rot_err": InfoField((), _F, 0.0, "object rotation error (rad), mean over objects"),
    "obj_pos_err_o": InfoField(("O",), _F, 0.0, "object position error per object (m)"),
    "obj_rot_err_o": InfoField(("O",), _F, 0.0, "object rotation error per object (rad)"),
    "obj_pos_err_max": InfoField((), _F, 0.0, "object position error, max over objects (m): termination"),
    "obj_rot_err_max": InfoField((), _F, 0.0, "object rotation error, max over objects (rad): termination"),
    "arm_err": InfoField((), _F, 0.0, "mean |q - q_ref| over the arm joints (rad)"),
    "finger_err": InfoField((), _F, 0.0, "mean |q - q_ref| over the finger joints (rad)"),
    "contact_sim": InfoField(("O", "H", "L"), _B, False, "simulated link-group contact"),
    "contact_ref": InfoField(("O", "H", "L"), _B, False, "reference link-group contact"),
    "contact_points_sim": InfoField(("O", "H", "L", 3), _F, 0.0, "simulated contact point y_sim (object frame, m)"),
    "contact_points_ref": InfoField(("O", "H", "L", 3), _F, 0.0, "reference contact point y_ref (object frame, m)"),
    "contact_pt_err": InfoField(("O", "H", "L"), _F, 0.0, "|y_sim - y_ref| (m)"),
    "unstable": InfoField(
        (), _B, False, "physics diverged: terminated, zero rewards, state replaced by the reference state of its frame"
    ),
    "frozen": InfoField((), _B, True, "not stepped: the episode had already ended (flags repeated, zero rewards)"),
}
"""The step ``info`` of :class:`~contrack.sim.env.TrackingEnv`, in this order."""

EPISODE_INFO = (
    "obj_pos_err",
    "obj_rot_err",
    "obj_pos_err_o",
    "obj_rot_err_o",
    "arm_err",
    "finger_err",
    "contact_sim",
    "contact_ref",
    "contact_points_sim",
    "contact_points_ref",
    "contact_pt_err",
)
"""The :data:`STEP_INFO` keys every env provides: what the episode runner and the metrics read."""


@dataclass
class StepResult:
    """What one batched step returns. Shapes use N environments.

    ``info`` holds the keys of :data:`STEP_INFO` (every env at least :data:`EPISODE_INFO`), with the
    shapes and dtypes declared there.
    """

    obs: np.ndarray  # (N, obs_dim) float32: actor observation after the step
    critic_obs: np.ndarray  # (N, critic_obs_dim) float32
    rewards: dict[str, np.ndarray]  # "rg", "rs", "rp": (N,) float32 group sums, every term already x 1/60
    terms: dict[str, np.ndarray]  # each named reward term (N,), weighted and x 1/60 (sums to the groups)
    terminated: np.ndarray  # (N,) bool: an object broke the position / rotation threshold
    truncated: np.ndarray  # (N,) bool: time-out, the step whose target was the last frame (bootstrap)
    frame: np.ndarray  # (N,) int: the reference frame this step was scored against
    info: dict[str, np.ndarray] = field(default_factory=dict)  # STEP_INFO


@runtime_checkable
class TrackingEnvAPI(Protocol):
    """N environments tracking one clip: what every env kind provides (see the module docstring)."""

    @property
    def num_envs(self) -> int: ...

    @property
    def num_frames(self) -> int:
        """T, the clip length at the action rate (60 Hz)."""
        ...

    @property
    def obs_dim(self) -> int: ...

    @property
    def critic_obs_dim(self) -> int: ...

    @property
    def action_dim(self) -> int:
        """19 per robot hand (MuJoCo env)."""
        ...

    @property
    def state_dim(self) -> int:
        """The length of one captured physics state."""
        ...

    @property
    def q_ref(self) -> np.ndarray:
        """(T, action_dim) the reference joint positions: the targets of a zero residual action."""
        ...

    @property
    def action_scale(self) -> np.ndarray:
        """(action_dim,) the residual scale: ``q_tar = q_ref[frame] + clip(a, -1, 1) * action_scale``."""
        ...

    @property
    def hands(self) -> tuple[str, ...]:
        """``"right"`` / ``"left"`` per robot hand in action order; empty for an env without robot hands."""
        ...

    @property
    def eval_mode(self) -> bool:
        """Whether the evaluation thresholds are in force (see :meth:`set_eval_mode`)."""
        ...

    @property
    def unstable_count(self) -> int:
        """Physics instabilities met so far (0 for an env whose physics cannot diverge)."""
        ...

    @property
    def thresholds(self) -> tuple[float, float]:
        """The current pose-break thresholds (m, rad)."""
        ...

    def reference_states(self) -> np.ndarray:
        """(T, state_dim): the reference as physics states, finite-difference velocities (reset library init)."""
        ...

    def reset_envs(self, env_ids: np.ndarray, start_frames: np.ndarray, states: np.ndarray | None = None) -> np.ndarray:
        """Put ``env_ids`` into ``states`` (default: the reference states) at ``start_frames``; return their obs."""
        ...

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every env by one action step (1/60 s). ``actions`` (N, action_dim), clipped to [-1, 1]."""
        ...

    def step_targets(self, q_target: np.ndarray) -> StepResult:
        """Like :meth:`step` with absolute joint position targets ``q_target`` (N, action_dim) instead of residuals."""
        ...

    def capture_states(self, env_ids: np.ndarray | None = None) -> np.ndarray:
        """(n, state_dim): the full physics state of each env (what ``reset_envs`` restores exactly)."""
        ...

    def observations(self) -> tuple[np.ndarray, np.ndarray]:
        """Current (obs, critic_obs) of every env."""
        ...

    def update_curriculum(self, success: np.ndarray | float) -> None:
        """Success (bool per ending episode, or their rate) of the episodes that just ended: the threshold
        curriculum (a no-op when the env's curriculum is off or in evaluation mode)."""
        ...

    def set_eval_mode(self, on: bool = True) -> None:
        """While on: evaluation thresholds (0.10 m / 1.00 rad), the curriculum is ignored."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """Env-level state for checkpoints (curriculum, RNG, counters)."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...

    def close(self) -> None:
        """Release the env's resources (thread pools); the env is not used afterwards."""
        ...


@runtime_checkable
class GuidedEnvAPI(TrackingEnvAPI, Protocol):
    """:class:`TrackingEnvAPI` with virtual object guidance (the MuJoCo env): the SPIDER-like sampler and the
    DexMachina-like trainer preset guide with it; the episode runner switches it off."""

    def set_virtual_gain(self, gains: np.ndarray | float, damping: np.ndarray | float | None = None) -> None:
        """Per-env virtual object controller gains k_p (1/s^2, per unit mass / inertia) and optional k_d (1/s);
        0 = off (exactly the env without it). See :mod:`contrack.sim.virtual_object`."""
        ...

    @property
    def virtual_gain(self) -> np.ndarray:
        """(N,) the current gains k_p (1/s^2)."""
        ...

    @property
    def virtual_wrench(self) -> np.ndarray:
        """(N, O, 6) the virtual wrench each env received in the last step (world frame, at the COM)."""
        ...

    def virtual_assistance(self) -> np.ndarray:
        """(N, O) the last step's virtual wrench in units of each object's weight (1 = carries it)."""
        ...

    def set_contact_gain(self, gains: np.ndarray | float, free: np.ndarray | float | None = None) -> None:
        """Per-env stiffness of the virtual contact guidance (1/s^2 per unit mass) of the sites whose reference
        link is in contact, and of the other sites (``free``, default the same); 0 = off. Its wrench adds to
        the object-pose one (:attr:`virtual_wrench`). See :mod:`contrack.sim.contact_guidance`."""
        ...

    @property
    def contact_gain(self) -> np.ndarray:
        """(N,) the current contact-guidance stiffness of attached sites (1/s^2)."""
        ...


@runtime_checkable
class PerturbableEnvAPI(TrackingEnvAPI, Protocol):
    """:class:`TrackingEnvAPI` with per-env physics parameters and displaced starts (the MuJoCo env): the
    perturbed evaluation (:mod:`contrack.evaluation.perturbation`) and the sampler's robustification groups."""

    def set_physics_params(self, env_ids: np.ndarray, params: ModelParams) -> None:
        """Object mass, friction and actuator gain scales of ``env_ids`` (one row of ``params`` per env; all 1 =
        the nominal model, the default); they hold through resets and state restores."""
        ...

    @property
    def physics_params(self) -> ModelParams:
        """The physics parameter scales of every env."""
        ...

    def reseed(self, seed: int) -> None:
        """Restart the env's random stream (observation noise and delay draws) from ``seed``, as if built with it."""
        ...

    def displace_objects(self, states: np.ndarray, translation: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """Copies of ``states`` (n, state_dim) with the objects moved rigidly: turned by ``yaw`` (n,) rad about
        the vertical through their centre of mass, then shifted by ``translation`` (n, 3) m."""
        ...
