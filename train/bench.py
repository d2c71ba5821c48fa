"""``contrack bench train CLIP``: end-to-end training throughput and where its wall time goes.

Protocol (:func:`bench_train`): a :class:`~contrack.train.runner.Trainer` without a run folder on the clip
(every train setting applies: ``--device``, ``--envs``, ``--env-threads``, ``--set ...``; the physics
backend is ``env.sim.physics`` where the build has more than one). ``warmup`` updates run untimed (first
touches, allocator, thread pools; then the updates the learner's thread probe needs,
:mod:`~contrack.train.learner_threads`), then ``updates`` updates are timed as a whole, split into

* ``physics``: the backend's stepping inside the env (the env's own timer);
* ``rewards_obs``: rewards, terminations and observations (the env's timer);
* ``acting``: the rest of the rollout: the policy's forward passes and sampling, host/device copies,
  storage, reset library, episode statistics, resets;
* ``learning``: advantages, the PPO epochs, the dual step;
* ``other``: the log row between updates.

Each as seconds and as a share of the timed wall time. ``env_steps_per_s`` = timed env steps / wall
time; ``paper_budget_hours`` = :data:`PAPER_ENV_STEPS` (5000 updates x 16 steps x 8000 envs, the paper's
protocol) at that rate. The baseline in the same run is the env alone: ``env_only_steps_per_s`` = env steps
/ (physics + rewards_obs), the rate the learner and acting bring down to ``env_steps_per_s``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from contrack.core import config_tree
from contrack.core.errors import UserError
from contrack.core.versions import physics_versions
from contrack.sim.env import TrackingEnv
from contrack.sim.physics import MujocoRolloutBackend
from contrack.train.config import TrainConfig, preset_config
from contrack.train.device import device_name
from contrack.train.runner import Trainer

PAPER_ENV_STEPS = 5000 * 16 * 8000
"""Env steps of one clip under the paper's protocol: 5000 updates x 16 steps x 8000 envs."""

PHYSICS_PATH = ("env", "sim", "physics")
"""The config setting that chooses the physics backend (``--physics``), in builds that have one."""


def has_physics_setting() -> bool:
    """Whether this build's config has the physics backend setting (``env.sim.physics``)."""
    return config_tree.dotted(PHYSICS_PATH) in config_tree.leaf_index(TrainConfig)


def physics_overrides(physics: str) -> dict[tuple[str, ...], Any]:
    """The config override of ``--physics NAME``; :class:`UserError` for a backend this build does not have.

    With ``env.sim.physics`` in the config tree the choice goes there (and its own checks apply); a build
    without the setting has the C MuJoCo backend only.
    """
    if has_physics_setting():
        return {PHYSICS_PATH: physics}
    if physics != "mujoco":
        raise UserError(f"--physics {physics}: not available in this build (physics backends: mujoco)")
    return {}


def _physics_device(env: TrackingEnv) -> str:
    backend = env.backend
    if isinstance(backend, MujocoRolloutBackend):
        return f"cpu ({backend.nthread} threads, C MuJoCo)"
    return type(backend).__name__


def bench_train(
    clip: str | Path, overrides: dict[tuple[str, ...], Any], updates: int = 3, warmup: int = 1
) -> dict[str, Any]:
    """Run the protocol of the module docstring with the train settings ``overrides``; the JSON-ready result."""
    if updates < 1 or warmup < 0:
        raise UserError(f"--updates must be >= 1 and --warmup >= 0 (got {updates}, {warmup})")
    cfg = preset_config(
        {
            **overrides,
            ("run", "updates"): warmup + updates,
            ("run", "eval_every"): 0,
            ("run", "progress_bar"): False,
            ("run", "plots"): False,
        }
    ).validate()
    if cfg.env.kind != "mujoco":
        raise UserError("--env: bench train times the MuJoCo env (expected --env mujoco)")
    trainer = Trainer(str(clip), cfg)
    env = trainer.env
    assert isinstance(env, TrackingEnv)  # kind mujoco (checked above) builds the MuJoCo tracking env
    for _ in range(warmup):
        trainer.train_update()
    while trainer.ppo.threads is not None and trainer.ppo.threads.probing():  # the learner's thread probe
        trainer.train_update()
    env.timing.update(physics=0.0, rewards_obs=0.0, steps=0)
    t0 = time.perf_counter()
    rows = [trainer.train_update() for _ in range(updates)]
    wall = time.perf_counter() - t0
    env.close()

    rollout = sum(r["rollout_s"] for r in rows)
    learning = sum(r["update_s"] for r in rows)
    physics, rewards_obs = env.timing["physics"], env.timing["rewards_obs"]
    seconds = {
        "physics": physics,
        "rewards_obs": rewards_obs,
        "acting": max(0.0, rollout - physics - rewards_obs),
        "learning": learning,
        "other": max(0.0, wall - rollout - learning),
    }
    env_steps = updates * cfg.ppo.steps_per_env * cfg.env.num_envs
    rate = env_steps / wall
    return {
        "clip": Path(clip).stem,
        "envs": cfg.env.num_envs,
        "steps_per_env": cfg.ppo.steps_per_env,
        "num_minibatches": cfg.ppo.num_minibatches,
        "updates": updates,
        "warmup": warmup,
        "env_steps": env_steps,
        "wall_s": round(wall, 6),  # a short run lasts tens of ms: enough digits to recompute the rate
        "env_steps_per_s": round(rate, 1),
        "env_only_steps_per_s": round(env_steps / max(physics + rewards_obs, 1e-9), 1),
        "split": {k: {"s": round(v, 4), "share": round(v / wall, 4)} for k, v in seconds.items()},
        "device": {"learner": device_name(trainer.device), "physics": _physics_device(env)},
        "physics": str(config_tree.get(cfg, PHYSICS_PATH)) if has_physics_setting() else "mujoco",
        "paper_budget_hours": round(PAPER_ENV_STEPS / rate / 3600.0, 2),
        "torch_threads": cfg.run.torch_threads,
        "learner_threads": trainer.ppo.threads.describe() if trainer.ppo.threads is not None else "device",
        "load_avg_1min": round(os.getloadavg()[0], 2),
        **physics_versions(),
    }
