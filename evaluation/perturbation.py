"""Perturbed evaluation (``contrack eval RUN|TRAJ --perturb``): seeded episodes in randomised worlds.

The nominal protocol (docs/evaluation.md#protocol) runs one deterministic episode in exactly the simulator a
trajectory was optimised in, so an open-loop plan that only works there scores like a closed-loop policy.
:func:`evaluate_perturbed` instead runs ``episodes`` episodes, each with its own draw
(docs/evaluation.md#perturbed-evaluation; every half-range a field of :class:`PerturbationConfig`):

* **physics** per episode (:class:`contrack.sim.physics.ModelParams`, the env's per-env model copies):
  object mass (and inertia) x U(0.7, 1.3), friction of every contact x U(0.7, 1.3), actuator stiffness
  ``kp`` x U(0.8, 1.2) and damping ``kd`` x U(0.8, 1.2);
* **initial object pose**: every free object turned about the vertical through its centre of mass by
  U(-5, 5) deg and shifted horizontally by a point uniform in a 5 mm disc (horizontal only, so an object
  resting on the table still rests on it rather than starting inside it or falling onto it);
* **observation noise**: zero-mean Gaussian noise on the actor's pose (std 0.005: rad, m and quaternion
  components) and velocity parts (std 0.05), :class:`contrack.sim.config.ObsConfig`'s ``qpos_noise_std`` /
  ``qvel_noise_std`` (they replace the run's own values);
* **action delay**: every command, the whole joint target, reaches the robot one step (1/60 s) late: a
  policy's feed-forward base (the reference, or a run's plan) with its residual, a trajectory's row; the
  first step applies its own feed-forward part (:func:`contrack.evaluation.episodes.run_episodes`'s
  ``action_delay``).

Closed-loop policies and open-loop trajectories get the same physics and initial-state draws and the same
delay (a trajectory's targets and a policy's targets shift by one step alike); observation noise does not
touch a trajectory, which observes nothing. Episode ``i``'s physics and pose draws come from
``default_rng([seed, i])``, so they do not depend on the number of episodes; the observation noise comes from
the env's RNG, reseeded with ``seed`` at the start of every evaluation, so the same seed gives the same
numbers whatever the env ran before. The metrics are the usual ones, mean and std over the episodes
(:func:`contrack.evaluation.metrics.aggregate`), plus the configuration (``perturbation``) and every episode's
draw (``perturbations``). A configuration whose half-ranges, noises, delay and offsets are all zero reproduces
the nominal evaluation exactly.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contrack.datasets.clip import Clip
from contrack.datasets.trajectory import Trajectory
from contrack.evaluation.episodes import PolicyFn, run_episodes
from contrack.evaluation.perturbation_config import EvalTree, PerturbationConfig
from contrack.evaluation.replay import METHOD as REPLAY
from contrack.evaluation.trajectory_eval import check_trajectory, load_trajectory
from contrack.sim.api import PerturbableEnvAPI
from contrack.sim.config import EnvConfig
from contrack.sim.env import TrackingEnv
from contrack.sim.factory import make_env
from contrack.sim.physics import ModelParams

PROTOCOL = 2
"""Version of the perturbed protocol, recorded with every result (``protocol``) so a stored result of another
version is evaluated again rather than reused: 2 delays a policy's whole joint target, as a trajectory's
(1 delayed only a policy's residual)."""


@dataclass(frozen=True)
class PerturbationDraws:
    """Every episode's draw: physics scales, initial object offset (m) and turn (rad)."""

    params: ModelParams
    translation: np.ndarray  # (n, 3)
    yaw: np.ndarray  # (n,)

    def as_json(self) -> list[dict[str, Any]]:
        """One object per episode."""
        rows = []
        for i in range(len(self.yaw)):
            row: dict[str, Any] = {name: float(getattr(self.params, name)[i]) for name in ModelParams.FIELDS}
            row["object_offset_m"] = [float(x) for x in self.translation[i]]
            row["object_yaw_rad"] = float(self.yaw[i])
            rows.append(row)
        return rows


def draw_perturbations(config: PerturbationConfig, episodes: int | None = None) -> PerturbationDraws:
    """The draws of episodes ``0 .. episodes - 1`` (default ``config.episodes``); episode ``i`` from
    ``default_rng([seed, i])``, in the order mass, friction, kp, kd, offset radius, offset angle, yaw."""
    n = config.episodes if episodes is None else int(episodes)
    table, translation, yaw = np.ones((n, len(ModelParams.FIELDS))), np.zeros((n, 3)), np.zeros(n)
    halves = (config.mass_scale, config.friction_scale, config.kp_scale, config.kd_scale)
    for i in range(n):
        rng = np.random.default_rng([config.seed, i])
        u = rng.uniform(-1.0, 1.0, size=len(halves))
        table[i] = 1.0 + np.asarray(halves) * u
        radius = config.object_pos_noise_m * np.sqrt(rng.uniform())
        angle = rng.uniform(0.0, 2.0 * np.pi)
        translation[i, :2] = radius * np.cos(angle), radius * np.sin(angle)
        yaw[i] = np.deg2rad(config.object_yaw_noise_deg) * rng.uniform(-1.0, 1.0)
    return PerturbationDraws(ModelParams(*table.T), translation, yaw)


def evaluate_perturbed(
    env: PerturbableEnvAPI,
    config: PerturbationConfig,
    policy_fn: PolicyFn | None = None,
    q_target: np.ndarray | None = None,
    clip: str = "",
    method: str = "",
) -> dict[str, Any]:
    """One perturbed episode per env of ``env`` from frame 0 (module docstring); the metrics JSON object.

    Args:
        env: an env of ``config.episodes`` envs built with :meth:`PerturbationConfig.env_config` (its
            observation noise and seed); its physics parameters are set here and restored afterwards.
        config: the perturbation.
        policy_fn: a closed-loop policy (obs -> residual actions), or
        q_target: an open-loop trajectory's absolute joint targets (T, H, 19) or (T, 19 H).
        clip, method: labels of the result.
    """
    if env.num_envs != config.episodes:
        raise ValueError(f"evaluate_perturbed: the env has {env.num_envs} envs for {config.episodes} episodes")
    draws = draw_perturbations(config)
    ids = np.arange(env.num_envs)
    before = env.physics_params
    env.reseed(config.seed)  # the observation noise: the same numbers whatever the env ran before
    env.set_physics_params(ids, draws.params)
    try:
        start = np.tile(env.reference_states()[0], (env.num_envs, 1))
        if config.object_pos_noise_m > 0 or config.object_yaw_noise_deg > 0:
            start = env.displace_objects(start, draws.translation, draws.yaw)
        run = run_episodes(env, policy_fn, q_target, start_state=start, action_delay=config.action_delay_steps)
    finally:
        env.set_physics_params(ids, before)
    return {
        **run.metrics(clip=clip, method=method),
        "unstable": run.unstable,
        "protocol": PROTOCOL,
        "perturbation": dataclasses.asdict(config),
        "perturbations": draws.as_json(),
    }


def perturbed_env(clip: Clip | str | Path, config: PerturbationConfig, nthread: int = 0) -> TrackingEnv:
    """A MuJoCo env of ``config.episodes`` envs of ``clip`` with the default env settings (as the sampler
    optimises in and the reference replay runs in), seeded and with the observation noise of ``config``."""
    base = EnvConfig()
    env = make_env(
        clip, config.env_config(dataclasses.replace(base, sim=dataclasses.replace(base.sim, nthread=nthread)))
    )
    assert isinstance(env, TrackingEnv)  # the mujoco kind
    return env


def evaluate_trajectory_perturbed(
    path_or_traj: str | Path | Trajectory,
    config: PerturbationConfig,
    clip: Clip | str | Path | None = None,
    nthread: int = 0,
    method: str | None = None,
) -> dict[str, Any]:
    """:func:`evaluate_perturbed` of a trajectory file (open loop), in ``config.episodes`` envs of the clip it
    names (:func:`perturbed_env`); the keys of
    :func:`contrack.evaluation.trajectory_eval.evaluate_trajectory` plus the perturbation's."""
    traj, clip_src = load_trajectory(path_or_traj, clip)
    env = perturbed_env(clip_src, config, nthread)
    try:
        check_trajectory(traj, env, str(path_or_traj) if not isinstance(path_or_traj, Trajectory) else "<trajectory>")
        return evaluate_perturbed(
            env, config, q_target=traj.q_target, clip=traj.clip_name, method=method or traj.method
        )
    finally:
        env.close()


def evaluate_replay_perturbed(clip: str | Path, config: PerturbationConfig, nthread: int = 0) -> dict[str, Any]:
    """:func:`evaluate_perturbed` of the reference replay (zero residual, :mod:`contrack.evaluation.replay`)
    of ``clip``, method ``replay``."""
    env = perturbed_env(clip, config, nthread)
    try:
        zero = np.zeros((env.num_envs, env.action_dim), dtype=np.float32)
        return evaluate_perturbed(env, config, policy_fn=lambda obs: zero, clip=Path(clip).stem, method=REPLAY)
    finally:
        env.close()


__all__ = [
    "PROTOCOL",
    "EvalTree",
    "PerturbationConfig",
    "PerturbationDraws",
    "draw_perturbations",
    "evaluate_perturbed",
    "evaluate_replay_perturbed",
    "evaluate_trajectory_perturbed",
    "perturbed_env",
]
