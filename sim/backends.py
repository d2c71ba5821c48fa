"""The physics backends by name (``env.sim.physics``): the one place that builds a :class:`PhysicsBackend`.

* ``mujoco``: C MuJoCo, :class:`contrack.sim.physics.MujocoRolloutBackend` (``mujoco.rollout`` thread pool,
  float64, host numpy arrays);
* ``warp``: MuJoCo Warp, :class:`contrack.sim.warp_physics.WarpBackend` (one Warp ``Data`` of ``nworld =
  envs`` on a GPU or Warp's CPU device, float32 on the device, host numpy outputs; the ``gpu`` extra).

The env (:class:`contrack.sim.env.TrackingEnv`) and the benchmarks build theirs with :func:`make_backend`.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from contrack.sim.config import PHYSICS_BACKENDS, SimConfig
from contrack.sim.physics import MujocoRolloutBackend, PhysicsBackend
from contrack.sim.warp_physics import WarpBackend


def _mujoco(model: mujoco.MjModel, num_envs: int, sim: SimConfig, object_bodies: np.ndarray | None) -> PhysicsBackend:
    return MujocoRolloutBackend(
        model, num_envs, sim.decimation, sim.nthread, sim.chunk_size, object_bodies=object_bodies
    )


def _warp(model: mujoco.MjModel, num_envs: int, sim: SimConfig, object_bodies: np.ndarray | None) -> PhysicsBackend:
    return WarpBackend(model, num_envs, sim.decimation, sim.warp, object_bodies=object_bodies)


BACKENDS: dict[str, Callable[[mujoco.MjModel, int, SimConfig, np.ndarray | None], PhysicsBackend]] = {
    "mujoco": _mujoco,
    "warp": _warp,
}
"""``env.sim.physics`` -> a builder ``(model, num_envs, sim settings, object body ids) -> backend``."""
if tuple(BACKENDS) != PHYSICS_BACKENDS:
    raise ValueError("sim.backends.BACKENDS must list the backends of sim.config.PHYSICS_BACKENDS")


def make_backend(
    model: mujoco.MjModel, num_envs: int, sim: SimConfig, object_bodies: np.ndarray | None = None
) -> PhysicsBackend:
    """The ``sim.physics`` backend of ``model`` with ``num_envs`` states (``sim.decimation`` sub-steps a step);
    ``object_bodies``: the object body ids, whose masses per-env parameters scale (the C backend)."""
    try:
        build = BACKENDS[sim.physics]
    except KeyError:
        raise ValueError(f"env.sim.physics={sim.physics!r} (expected one of {', '.join(BACKENDS)})") from None
    return build(model, num_envs, sim, object_bodies)
