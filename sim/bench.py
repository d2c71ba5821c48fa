"""``contrack bench sim``: environment throughput against raw ``mujoco.rollout`` stepping of the same model.

Protocol (:func:`bench_sim`), on one clip with N environments:

1. N start frames spread over ``[0, T - 1 - steps]``; every env starts from the reference state there.
   Termination is switched off for the bench (thresholds = inf), so every env steps every time and no
   reset happens inside the timed window: both sides do the same physics.
2. **env**: ``steps`` calls of :meth:`TrackingEnv.step` with zero residual actions (the reference
   targets), timed as a whole; the env's own timers split it into physics (the rollout call),
   rewards + observations, and other (action handling, bookkeeping, Python).
3. **raw**: one ``mujoco.rollout`` call (same persistent thread pool, same model, same start states, the
   same controls the env applied, each held for ``decimation`` physics steps: ``steps * decimation``
   physics steps) from the same states. With ``env.sim.physics = warp`` the raw side is the Warp backend
   itself stepping the same controls (:meth:`~contrack.sim.warp_physics.WarpBackend.raw_steps`: the same
   graph launches, no scoring, no per-step host transfer), and a third side, **c_raw**, times the C
   ``mujoco.rollout`` of the same work (``nthread`` threads) in the same repetitions:
   ``warp_env_vs_c_raw`` / ``warp_raw_vs_c_raw`` compare the backends (on Warp's CPU device that is CPU
   Warp, slow by nature; docs/warp_physics.md#speed).
4. Both are repeated ``reps`` times, interleaved, so machine load affects both alike; the best
   repetition of each is reported (also the medians), and ``ratio`` = best env steps/s over best raw
   env-step equivalents/s (``raw_steps_per_s`` = raw physics steps/s / decimation). On a shared machine
   ``ratio_paired_median`` (the median over back-to-back env/raw pairs) is the steadier figure, and
   ``ratio_cpu`` (the same ratio from process CPU time, best of each; with ``--threads 1`` it does not
   depend on what else the machine runs) the steadiest.

:func:`bench_sim_scaling` (``--scaling``) repeats the protocol at 1, 2, 4, ... N physics threads (N: the
cores this process may use, :func:`contrack.core.cores.usable_cores`, or ``--threads``) and reports each
count's steps/s and speed-up over one thread.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from contrack.core.versions import physics_versions
from contrack.datasets.clip import Clip
from contrack.sim.config import EnvConfig, TerminationConfig
from contrack.sim.env import TrackingEnv
from contrack.sim.physics import MujocoRolloutBackend
from contrack.sim.warp_physics import WarpBackend


def bench_sim(
    clip: Clip | str | Path, num_envs: int = 64, steps: int = 100, reps: int = 10, config: EnvConfig | None = None
) -> dict:
    """Run the protocol of the module docstring; returns the JSON-ready result."""
    base = config or EnvConfig()
    cfg = dataclasses.replace(
        base,
        num_envs=num_envs,
        termination=TerminationConfig(pos_threshold=np.inf, rot_threshold=np.inf, curriculum=False),
    )
    env = TrackingEnv(clip, cfg)
    backend = env.backend
    if not isinstance(backend, MujocoRolloutBackend | WarpBackend):
        raise TypeError(f"bench sim: no raw baseline for {type(backend).__name__}")
    c_raw = (
        MujocoRolloutBackend(env.model, num_envs, cfg.sim.decimation, cfg.sim.nthread, cfg.sim.chunk_size)
        if isinstance(backend, WarpBackend)
        else None
    )
    t_last = env.num_frames - 1
    steps = int(max(1, min(steps, t_last)))
    starts = np.linspace(0, max(t_last - steps, 0), num_envs).astype(np.int64)
    ids = np.arange(num_envs)
    actions = np.zeros((num_envs, env.action_dim))
    decim = env.config.sim.decimation
    init = env.reference_states()[starts]
    ctrl = env.controls(np.stack([env.q_ref[np.minimum(starts + k, t_last)] for k in range(steps)], 1))
    raw_ctrl = np.ascontiguousarray(np.repeat(ctrl, decim, axis=1))

    env_t, raw_t, c_raw_t, splits, max_diff = [], [], [], [], 0.0
    env_cpu, raw_cpu = [], []
    for _ in range(max(1, reps)):
        env.reset_envs(ids, starts, init)
        env.timing.update(physics=0.0, rewards_obs=0.0, steps=0)
        t0, c0 = time.perf_counter(), time.process_time()
        for _k in range(steps):
            env.step(actions)
        wall = time.perf_counter() - t0
        env_cpu.append(time.process_time() - c0)
        env_t.append(wall)
        phys, rew = env.timing["physics"], env.timing["rewards_obs"]
        splits.append({"physics": phys / wall, "rewards_obs": rew / wall, "other": max(0.0, 1 - (phys + rew) / wall)})
        env_final = env.capture_states()

        t0, c0 = time.perf_counter(), time.process_time()
        if isinstance(backend, WarpBackend):
            raw_final = backend.raw_steps(init, ctrl)
        else:
            raw_final = backend.raw_rollout(init, raw_ctrl)
        raw_t.append(time.perf_counter() - t0)
        raw_cpu.append(time.process_time() - c0)
        max_diff = max(max_diff, float(np.abs(raw_final[:, 1:] - env_final[:, 1:]).max()))
        if c_raw is not None:
            t0 = time.perf_counter()
            c_raw.raw_rollout(init, raw_ctrl)
            c_raw_t.append(time.perf_counter() - t0)
    env.close()
    extra: dict = {}
    if c_raw is not None and isinstance(backend, WarpBackend):
        c_raw.close()
        best_c = num_envs * steps / min(c_raw_t)
        extra = {
            "warp_device": backend.device,
            "warp_graph": backend.config.graph,
            "c_raw_steps_per_s": round(best_c, 1),
            "c_nthread": c_raw.nthread,
            "warp_env_vs_c_raw": round(num_envs * steps / min(env_t) / best_c, 4),
            "warp_raw_vs_c_raw": round(num_envs * steps / min(raw_t) / best_c, 4),
        }

    n_steps = num_envs * steps
    best_env, best_raw = n_steps / min(env_t), n_steps / min(raw_t)
    paired = [r / e for e, r in zip(env_t, raw_t)]  # env/raw throughput of back-to-back repetitions
    split = splits[int(np.argmin(env_t))]
    return {
        "clip": Path(clip.source_path if isinstance(clip, Clip) and clip.source_path else str(clip)).stem,
        "envs": num_envs,
        "steps": steps,
        "reps": reps,
        "physics_steps": n_steps * decim,
        "env_steps_per_s": round(best_env, 1),
        "raw_steps_per_s": round(best_raw, 1),
        "ratio": round(best_env / best_raw, 4),
        "env_steps_per_s_median": round(n_steps / float(np.median(env_t)), 1),
        "raw_steps_per_s_median": round(n_steps / float(np.median(raw_t)), 1),
        "ratio_paired_median": round(float(np.median(paired)), 4),
        "ratio_cpu": round(min(raw_cpu) / max(min(env_cpu), 1e-12), 4),
        "raw_physics_steps_per_s": round(best_raw * decim, 1),
        "split": {k: round(v, 4) for k, v in split.items()},
        "physics": cfg.sim.physics,
        "nthread": backend.nthread,
        "max_state_diff_env_vs_raw": max_diff,
        **extra,
        **physics_versions(),
    }


def scaling_threads(max_threads: int) -> list[int]:
    """1, 2, 4, ... below ``max_threads``, then ``max_threads`` itself: the thread counts of a scaling run."""
    out, k = [], 1
    while k < max_threads:
        out.append(k)
        k *= 2
    return [*out, max(1, max_threads)]


def bench_sim_scaling(
    clip: Clip | str | Path,
    max_threads: int,
    num_envs: int = 64,
    steps: int = 100,
    reps: int = 10,
    config: EnvConfig | None = None,
) -> dict:
    """:func:`bench_sim` at 1, 2, 4, ... ``max_threads`` physics threads: env and raw steps/s per count and
    the speed-up over one thread (the best repetition of each count)."""
    base = config or EnvConfig()
    rows = []
    for n in scaling_threads(max_threads):
        cfg = dataclasses.replace(base, sim=dataclasses.replace(base.sim, nthread=n))
        r = bench_sim(clip, num_envs=num_envs, steps=steps, reps=reps, config=cfg)
        rows.append(
            {k: r[k] for k in ("nthread", "env_steps_per_s", "raw_steps_per_s", "ratio", "ratio_paired_median")}
        )
    one_env, one_raw = rows[0]["env_steps_per_s"], rows[0]["raw_steps_per_s"]
    for row in rows:
        row["env_speedup"] = round(row["env_steps_per_s"] / max(one_env, 1e-9), 3)
        row["raw_speedup"] = round(row["raw_steps_per_s"] / max(one_raw, 1e-9), 3)
    return {"scaling": rows, "max_threads": max_threads}
