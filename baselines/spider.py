"""SPIDER-like physics-based sampling retargeting (no learning) on the batched tracking environment.

The design, and what SPIDER's released code does: docs/baselines.md#spider-like-sampler.
:func:`run_spider` turns a clip's kinematic reference into joint targets that track the object **in
physics**, by receding-horizon sampling:

**Controls.** Joint position-target offsets ``delta`` (19 per hand, rad) around the retargeted reference,
``q_target[f] = clip(q_ref[f] + delta[f], ctrlrange)``, stepped as **absolute** targets
(:meth:`contrack.sim.env.TrackingEnv.step_targets`), so a trajectory replays exactly in evaluation whatever
its distance from the reference. The offsets are bounded by ``arm_max_offset`` / ``finger_max_offset``
(defaults 0.15 / 0.6 rad: SPIDER moves the wrist freely, and on a fixed-base arm a 0.01 rad residual
cannot). Every target is rounded to float32 before it is simulated (the trajectory file stores float32), so
what was optimised, what was committed and what the file replays are bit-identical.

**Plan.** Horizon 1.6 s (96 steps at 60 Hz) with 4 knots 0.4 s apart, at window times 0.4, 0.8, 1.2, 1.6 s;
the offset at the window start (the *anchor*) is the previous plan's value there (0 at the clip start),
and offsets are linear between anchor and knots (SPIDER interpolates its knots linearly too). Every
replanning step (0.4 s = 24 steps) commits the first 24 steps, then shifts: the new anchor is knot 1, knots
2..4 become knots 1..3, and the new last knot is 0 (the reference; SPIDER appends the reference controls).
At the clip end the horizon is cut to the remaining frames.

**Samples.** One env per sample (N samples = N envs), all restored from the same captured state at the
window's frame (:meth:`~contrack.sim.env.TrackingEnv.reset_envs` with the committed state), stepped in C
in parallel. Noise and update rule: :mod:`contrack.baselines.sampling` (per-knot logspace 0.5 -> 1.0,
iteration factor ``0.1 ** (i / K)``, top-10 % z-scored softmax at temperature 0.1). Budget per window:
``num_samples`` = 128 samples x at most ``max_iterations`` = 16 iterations, stopping early once 3 unguided
iterations in a row improved on their mean by < 1 % (SPIDER: 1024 x 32 on a GPU).
Per-dimension noise: ``arm_noise`` 0.03 rad on the 7 arm joints (SPIDER: 0.03 on the wrist pose),
``finger_noise`` 0.15 rad on the 12 finger joints (SPIDER's ``joint_noise_scale``).

**Cost** of a sample (lower is better; mean over the horizon steps, :class:`CostWeights`)::

    c_t = 1.0 * mean_o |p_o - p_o*| + 0.3 * mean_o angle(q_o, q_o*)        (object pose, m / rad)
        + 0.3 * mean |q_arm - q_arm*| + 0.03 * mean |q_finger - q_finger*|  (joint tracking, rad)
        + 0.05 * mean_o assistance_o                                         (guided iterations only)

with each step scored against its reference frame as the environment does (SPIDER's object weights
1.0 / 0.3; arm and finger weights are ours, SPIDER's base-pose 1.0 / 0.3 and finger 0.003 act on a floating
wrist). A sample whose object breaks the evaluation thresholds (0.10 m / 1.00 rad) at step s is frozen
there and charged ``fail`` = 1.0 per remaining step, more than any surviving step can cost, so surviving
longer always wins. SPIDER's 1e-4 velocity term is left out. With ``robust.groups`` K > 1 every sample runs
in K physics worlds (:func:`robust_group_params`: the nominal one and K - 1 drawn once per run) and scores
their worst (``robust.aggregate``; SPIDER's minimum reward over its randomised groups).

**Virtual contact guidance (curriculum).** With ``guidance.mode`` ``object`` (the default) the
environment's virtual object controller (:mod:`contrack.sim.virtual_object`) pulls each object toward its
reference pose during the first iterations of every replanning window; with ``contact`` (SPIDER's) the
reference contact points on the object are pulled toward the matching robot links instead
(:mod:`contrack.sim.contact_guidance`). Either gain is annealed to zero over the iterations
(:class:`WindowGuidanceSchedule`)::

    K_g = min(K - 1, max(1, round(guided_fraction * K)))          guided iterations (0 with --no-guidance)
    gain_i = g0 * final_ratio ** (i / (K_g - 1))   for i < K_g      (g0 when K_g = 1)
    gain_i = 0                                      for i >= K_g

defaults ``g0 = 100`` 1/s^2 (a 10 rad/s critically damped spring per unit mass: alone it would let the
object sag 9.81 / 100 = 10 cm, the break threshold, so guidance helps the hand but cannot replace it),
``final_ratio = 0.1``, ``guided_fraction = 0.5``: with K = 16 iterations 100, 72, 52, 37, 27, 19, 14, 10,
then 8 unguided iterations at 0 (K = 8: 100, 46, 22, 10, 0, 0, 0, 0). While guided, a sample also pays
``assist`` = 0.05 per unit of help the controller gave (``VirtualObjectController.assistance``, in object
weights), so plans whose hand carries the object score better. Guided iterations explore with the object
held near its track; only unguided iterations (gain 0) may stop early and compete for the committed plan,
and their first one re-evaluates the window's warm start, so guidance can never make a window worse than
not moving the plan. The committed steps are always simulated with gain 0, and the final trajectory is
re-simulated from the reference frame-0 state with gain 0 (it must equal the committed rollout bit for bit:
:attr:`SpiderResult.resim_exact`); the result is physically feasible without guidance.

**Commit rule** (:attr:`SpiderConfig.commit_rule`): ``best`` (the default with object guidance) commits the
best evaluated unguided sample, as above; ``mean`` (the default with contact guidance) commits the
optimiser's mean after its last iteration and warm-starts the next window from it, as SPIDER's
``make_optimize_fn`` / ``run_mjwp.py`` do (docs/baselines.md#commit-rule).

Result: a trajectory file (:mod:`contrack.datasets.trajectory`) naming its clip, method
:attr:`SpiderConfig.method` (``spider``, ``spider-contact``, ``spider-noguide`` without guidance), the
executed ``q_target`` at 60 Hz and the simulated joint positions and object poses, the parameters in
``params``; ``contrack eval TRAJ`` re-simulates it (:mod:`contrack.evaluation.trajectory_eval`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contrack.baselines.config import RATE_HZ, CostWeights, RobustConfig, SpiderConfig, WindowGuidanceSchedule
from contrack.baselines.sampling import optimize
from contrack.core.versions import physics_versions
from contrack.datasets.clip import read_clip
from contrack.datasets.trajectory import Trajectory, write_trajectory
from contrack.evaluation.metrics import EpisodeRecord, first_break
from contrack.evaluation.replay import METHOD as REPLAY_METHOD
from contrack.evaluation.replay import reference_replay
from contrack.evaluation.trajectory_eval import resimulate, resimulation_metrics
from contrack.robot.spec import N_ARM, N_ARM_HAND
from contrack.sim.config import EnvConfig
from contrack.sim.env import TrackingEnv
from contrack.sim.factory import make_replay_env
from contrack.sim.physics import ModelParams


@dataclass
class WindowLog:
    """One replanning window."""

    frame: int
    horizon: int
    committed: int
    iterations: int
    stopped_early: bool
    gains: list[float]
    nominal_costs: list[float]  # cost of the mean (sample 0) per iteration
    best_costs: list[float]
    committed_cost: float | None  # the committed plan's horizon cost (gain 0); None: the mean, not evaluated
    warm_start_cost: float  # the warm start's horizon cost (gain 0)
    wall_s: float


@dataclass
class SpiderResult:
    """What :func:`run_spider` produced (the trajectory is also written when ``out`` was given)."""

    trajectory: Trajectory
    metrics: dict  # evaluation metrics (docs/evaluation.md#metrics) of the trajectory (gain 0 re-simulation)
    replay: dict  # evaluation metrics of the reference replay (zero offsets), same env
    cost: float  # episode_cost of the trajectory (gain 0 re-simulation from frame 0)
    replay_cost: float  # episode_cost of the reference replay
    windows: list[WindowLog]
    wall_s: float
    resim_exact: bool  # the gain-0 re-simulation from frame 0 reproduced the committed rollout bit for bit
    path: Path | None = None


def episode_cost(record: EpisodeRecord, weights: CostWeights | None = None) -> float:
    """The planning cost (gain 0) of a whole recorded episode from frame 0: mean per-step cost over the clip.

    Steps up to and including the first frame breaking 0.10 m / 1.00 rad pay the tracking cost, later
    frames pay ``fail`` each (as a frozen sample does in planning).
    """
    w = weights or CostWeights()
    c = (
        w.obj_pos * record.obj_pos_err.mean(axis=1)
        + w.obj_rot * record.obj_rot_err.mean(axis=1)
        + w.arm * record.arm_err
        + w.finger * record.finger_err
    )
    brk = first_break(record.obj_pos_err, record.obj_rot_err)
    last = len(c) - 1 if brk is None else brk
    total = float(c[: last + 1].sum()) + w.fail * (record.num_frames - 1 - last)
    return total / record.num_frames


def interpolation_matrix(num_steps: int, num_knots: int, knot_steps: int) -> np.ndarray:
    """(S, 1 + K) weights of ``[anchor, knot_1..knot_K]`` at window steps 0..S-1 (knot k at step k * knot_steps)."""
    s = np.arange(num_steps, dtype=np.float64)
    t_knots = np.arange(num_knots + 1, dtype=np.float64) * knot_steps  # anchor at 0
    m = np.zeros((num_steps, num_knots + 1))
    seg = np.minimum((s // knot_steps).astype(np.int64), num_knots - 1)
    w = (s - t_knots[seg]) / knot_steps
    rows = np.arange(num_steps)
    m[rows, seg] = 1.0 - w
    m[rows, seg + 1] += w
    return m


ROBUST_STREAM = 0x5EED_0B
"""Second seed word of the robustification groups' draws (any episode index of an evaluation is smaller)."""


def robust_group_params(config: SpiderConfig) -> ModelParams:
    """(K,) the physics scales of the ``robust.groups`` K worlds: group 0 nominal, groups 1..K-1 drawn once
    from ``default_rng([seed, ROBUST_STREAM])`` uniform in ``[1 - r, 1 + r]`` per scale (:class:`RobustConfig`);
    a stream apart from the perturbed evaluation's (``default_rng([seed, episode])``), so the sampler never
    optimises in the worlds it is evaluated in."""
    r = config.robust
    draws = ModelParams.uniform(
        r.groups - 1,
        np.random.default_rng([config.seed, ROBUST_STREAM]),
        mass=r.mass_scale,
        friction=r.friction_scale,
        kp=r.kp_scale,
        kd=r.kd_scale,
    )
    return ModelParams(*(np.concatenate([[1.0], getattr(draws, f)]) for f in ModelParams.FIELDS))


class SpiderPlanner:
    """The receding-horizon sampler on one clip (see the module docstring). :func:`run_spider` drives it.

    Args:
        clip_path: the clip file.
        config: settings.
        env_config: base :class:`~contrack.sim.config.EnvConfig` (scene / physics); ``num_envs`` and threads
            are replaced.
    """

    def __init__(self, clip_path: str | Path, config: SpiderConfig | None = None, env_config: EnvConfig | None = None):
        self.config = cfg = config or SpiderConfig()
        cfg.validate()
        self.clip_path = Path(clip_path)
        base = env_config or EnvConfig()
        sim = dataclasses.replace(base.sim, nthread=cfg.threads)
        self.groups = groups = cfg.robust.groups
        n = cfg.sampling.num_samples
        self.env = TrackingEnv(self.clip_path, dataclasses.replace(base, num_envs=n * groups, seed=cfg.seed, sim=sim))
        self.group_params = robust_group_params(cfg)
        if groups > 1:  # group g simulates every sample in world g (envs g N .. (g + 1) N - 1)
            self.env.set_physics_params(np.arange(n * groups), self.group_params.rows(np.repeat(np.arange(groups), n)))
        self.env.set_eval_mode(True)  # samples break (freeze) at the evaluation thresholds 0.10 m / 1.00 rad
        # committing and the final re-simulation: one env, same scene, no termination, gain 0
        self.exec_env = make_replay_env(self.env.clip, nthread=1, scene=self.env.scene, config=base)
        env = self.env
        self.num_frames = env.num_frames
        self.dim = env.action_dim
        self.q_ref = env.reference.qpos.reshape(self.num_frames, -1)  # (T, D) float64
        act = env.scene.ids.actuator_id.reshape(-1)
        rng_ = env.model.actuator_ctrlrange[act]
        limited = env.model.actuator_ctrllimited[act].astype(bool)
        self.ctrl_lo = np.where(limited, rng_[:, 0], -np.inf)
        self.ctrl_hi = np.where(limited, rng_[:, 1], np.inf)
        is_arm = np.tile(np.arange(N_ARM_HAND) < N_ARM, env.num_hands)
        self.sigma = np.where(is_arm, cfg.arm_noise, cfg.finger_noise)
        bound = np.where(is_arm, cfg.arm_max_offset, cfg.finger_max_offset)
        self.bounds = (-bound, bound)
        self.rng = np.random.default_rng(cfg.seed)
        self.all_ids = np.arange(env.num_envs)
        self.evaluated_steps = 0  # env steps simulated for samples

    def close(self) -> None:
        self.env.close()
        self.exec_env.close()

    # ---- targets and costs ------------------------------------------------------------------------
    def targets(self, frame: int, anchor: np.ndarray, knots: np.ndarray, num_steps: int) -> np.ndarray:
        """(n, S, D) float32-exact joint targets of plans ``knots`` (n, K, D) from ``frame`` with ``anchor`` (D,)."""
        m = interpolation_matrix(num_steps, self.config.num_knots, self.config.knot_steps)
        offsets = m[None, :, :1] * anchor[None, None, :] + np.einsum("sk,nkd->nsd", m[:, 1:], knots)
        q = self.q_ref[frame : frame + num_steps][None] + offsets
        np.clip(q, self.ctrl_lo, self.ctrl_hi, out=q)
        return q.astype(np.float32).astype(np.float64)

    def set_guidance(self, gain: float) -> None:
        """Guidance of the sample env at ``gain``: the object-pose or the contact channel (``guidance.mode``)."""
        g = self.config.guidance
        if g.mode == "contact":
            self.env.set_contact_gain(gain, g.free_ratio * gain)
        else:
            self.env.set_virtual_gain(gain)

    def rollout_costs(self, state: np.ndarray, frame: int, q: np.ndarray, gain: float) -> np.ndarray:
        """(N,) mean per-step cost of the target sequences ``q`` (N, S, D) from ``state`` at ``frame``; with
        ``robust.groups`` K > 1 each sequence runs in the K physics groups and scores their ``aggregate``."""
        env, w = self.env, self.config.cost
        n_samples = len(q)
        if self.groups > 1:
            q = np.tile(q, (self.groups, 1, 1))
        n, num_steps = q.shape[:2]
        self.set_guidance(gain)
        env.reset_envs(self.all_ids, np.full(n, frame, dtype=np.int64), np.broadcast_to(state, (n, len(state))))
        alive = np.ones(n, dtype=bool)
        total = np.zeros(n)
        for s in range(num_steps):
            res = env.step_targets(q[:, s])
            info = res.info
            c = (
                w.obj_pos * info["obj_pos_err_o"].mean(axis=1)
                + w.obj_rot * info["obj_rot_err_o"].mean(axis=1)
                + w.arm * info["arm_err"]
                + w.finger * info["finger_err"]
            )
            if gain > 0 and w.assist > 0:
                c = c + w.assist * env.virtual_assistance().mean(axis=1)
            self.evaluated_steps += int(alive.sum())
            total += np.where(alive, c, w.fail)
            alive &= ~(res.terminated | res.truncated)
            if not alive.any():
                total += w.fail * (num_steps - 1 - s)
                break
        self.set_guidance(0.0)
        costs = total / num_steps
        if self.groups == 1:
            return costs
        per_group = costs.reshape(self.groups, n_samples)
        return per_group.max(axis=0) if self.config.robust.aggregate == "max" else per_group.mean(axis=0)

    # ---- one window -------------------------------------------------------------------------------
    def plan_window(
        self, state: np.ndarray, frame: int, anchor: np.ndarray, warm: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, WindowLog]:
        """Optimise the window starting at ``frame``.

        Returns the committed plan's knots (K, D), its exact joint targets for the committed steps (C, D)
        (float32-representable, as simulated) and the window's log.
        """
        cfg = self.config
        t0 = time.perf_counter()
        num_steps = min(cfg.horizon_steps, self.num_frames - frame)
        k_iter = cfg.sampling.max_iterations
        gains = cfg.guidance.gains(k_iter)
        k_g = cfg.guidance.num_guided(k_iter)
        seen: dict[str, Any] = {"cost": np.inf, "q": None, "warm": float("nan")}

        def cost_fn(samples: np.ndarray, i: int) -> np.ndarray:
            q = self.targets(frame, anchor, samples, num_steps)
            c = self.rollout_costs(state, frame, q, float(gains[i]))
            if i >= k_g:  # unguided: keep the exact targets of the best sample (the optimiser keeps its knots)
                j = int(np.argmin(c))
                if c[j] < seen["cost"]:
                    seen["cost"], seen["q"] = float(c[j]), q[j].copy()
                if i == k_g:
                    seen["warm"] = float(c[1])  # sample 1 of the first unguided iteration is the warm start
            return c

        res = optimize(
            cost_fn,
            warm,
            self.sigma,
            cfg.sampling,
            self.rng,
            bounds=self.bounds,
            can_stop=lambda i: i >= k_g,
            track_best=lambda i: i >= k_g,
            inject={k_g: warm},
        )
        if cfg.commit_rule == "mean":  # SPIDER: the optimiser's mean after its last (unguided) update
            plan, q_plan, committed_cost = res.mean, self.targets(frame, anchor, res.mean[None], num_steps)[0], None
        else:  # the best evaluated unguided sample (its exact simulated targets)
            if seen["q"] is None or seen["cost"] != res.best_cost:  # pragma: no cover - defensive
                raise RuntimeError("spider: the best plan's targets were not recorded")
            plan, q_plan, committed_cost = res.best, seen["q"], res.best_cost
        log = WindowLog(
            frame=frame,
            horizon=num_steps,
            committed=min(cfg.replan_steps, self.num_frames - frame),
            iterations=res.iterations,
            stopped_early=res.stopped_early,
            gains=[float(gains[lg.iteration]) for lg in res.logs],
            nominal_costs=[lg.nominal_cost for lg in res.logs],
            best_costs=[lg.best_cost for lg in res.logs],
            committed_cost=committed_cost,
            warm_start_cost=float(seen["warm"]),
            wall_s=time.perf_counter() - t0,
        )
        return plan, q_plan[: log.committed], log

    def commit(self, state: np.ndarray, frame: int, q: np.ndarray) -> np.ndarray:
        """Simulate ``q`` (S, D) from ``state`` at ``frame`` with gain 0 in the exec env; the final state."""
        env = self.exec_env
        env.set_virtual_gain(0.0)
        env.set_contact_gain(0.0)
        env.reset_envs(np.array([0]), np.array([frame]), state[None])
        for s in range(len(q)):
            res = env.step_targets(q[s][None])
            if bool(res.terminated[0] or res.truncated[0]):  # instability, or the clip's last frame
                break
        return env.capture_states(np.array([0]))[0]


def run_spider(
    clip_path: str | Path,
    config: SpiderConfig | None = None,
    out: str | Path | None = None,
    progress: bool = True,
    env_config: EnvConfig | None = None,
) -> SpiderResult:
    """Run the SPIDER-like sampler on ``clip_path`` (see the module docstring); write the trajectory to ``out``."""
    t_start = time.perf_counter()
    cfg = config or SpiderConfig()
    planner = SpiderPlanner(clip_path, cfg, env_config)
    try:
        t_len, dim = planner.num_frames, planner.dim
        n_knots, shift = cfg.num_knots, cfg.replan_steps // cfg.knot_steps
        q_exec = np.zeros((t_len, dim))
        state = planner.env.reference_states()[0]
        frame = 0
        anchor = np.zeros(dim)
        knots = np.zeros((n_knots, dim))
        windows: list[WindowLog] = []
        n_windows = math.ceil(t_len / cfg.replan_steps)
        bar = _progress(n_windows, progress, planner.clip_path.stem)
        try:
            while frame < t_len:
                plan, q_win, log = planner.plan_window(state, frame, anchor, knots)
                n_commit = log.committed
                q_exec[frame : frame + n_commit] = q_win
                state = planner.commit(state, frame, q_win)
                windows.append(log)
                # shift: the anchor is the plan's offset at the next window start, the tail comes from the reference
                anchor = plan[shift - 1].copy()
                knots = np.concatenate([plan[shift:], np.zeros((shift, dim))], axis=0)
                frame += n_commit
                if bar is not None:
                    bar.set_postfix(frame=frame, **_cost_postfix(log), iters=log.iterations)
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        # gain-0 re-simulation of the whole executed trajectory from the reference frame-0 state
        resim = resimulate(planner.exec_env, q_exec)
        resim_exact = bool(np.array_equal(resim.final_state, state))
        replay = reference_replay(planner.exec_env)  # same env, zero offsets (the reference), gain 0
        clip_name = planner.clip_path.stem
        metrics = resimulation_metrics(resim, clip_name, cfg.method)
        replay_metrics = replay.metrics(clip_name, REPLAY_METHOD)
        cost, replay_cost = episode_cost(resim.record, cfg.cost), episode_cost(replay.records[0], cfg.cost)
        clip = read_clip(planner.clip_path)
        wall = time.perf_counter() - t_start
        h = planner.env.num_hands
        params = {
            "config": dataclasses.asdict(cfg),
            "method": cfg.method,
            "physics": planner.env.config.sim.physics,
            **physics_versions(),
            "guidance_gains": cfg.guidance.gains(cfg.sampling.max_iterations).tolist(),
            "guidance_mode": cfg.guidance.mode,
            "commit_rule": cfg.commit_rule,
            "robust_groups": planner.group_params.table().tolist(),
            "windows": [dataclasses.asdict(w) for w in windows],
            "wall_s": wall,
            "evaluated_env_steps": planner.evaluated_steps,
            "resim_exact": resim_exact,
            "metrics": metrics,
            "replay_metrics": replay_metrics,
            "cost": cost,
            "replay_cost": replay_cost,
        }
        traj = Trajectory(
            q_target=q_exec.reshape(t_len, h, N_ARM_HAND).astype(np.float32),
            rate_hz=RATE_HZ,
            clip=str(clip_path),
            method=cfg.method,
            is_rhand=clip.is_rhand,
            base_translation=clip.base_translation,
            qpos=resim.qpos,
            object_pos=resim.object_pos,
            object_quat_xyzw=resim.object_quat_xyzw,
            params=params,
        )
        path = write_trajectory(traj, out) if out is not None else None
    finally:
        planner.close()
    return SpiderResult(
        trajectory=traj,
        metrics=metrics,
        replay=replay_metrics,
        cost=cost,
        replay_cost=replay_cost,
        windows=windows,
        wall_s=wall,
        resim_exact=resim_exact,
        path=path,
    )


def _cost_postfix(log: WindowLog) -> dict[str, str]:
    """The progress bar's cost of a window: the committed plan's horizon cost where it was evaluated (commit
    best), else the mean's cost at the last iteration (commit mean: SPIDER never evaluates what it commits)."""
    if log.committed_cost is not None:
        return {"cost": f"{log.committed_cost:.4f}"}
    return {"mean_cost": f"{log.nominal_costs[-1]:.4f}"} if log.nominal_costs else {}


def _progress(total: int, enabled: bool, desc: str):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    return tqdm(total=total, desc=f"spider {desc}", unit="window", leave=False, dynamic_ncols=True)


__all__ = [
    "CostWeights",
    "RobustConfig",
    "SpiderConfig",
    "SpiderPlanner",
    "SpiderResult",
    "WindowGuidanceSchedule",
    "WindowLog",
    "episode_cost",
    "interpolation_matrix",
    "robust_group_params",
    "run_spider",
]
