"""The training loop: rollouts under the reset library, PPO updates, the dual controller, logs, checkpoints.

One update (paper Algorithms 1 and 2, release semantics):

1. ``steps_per_env`` env steps: sample actions from N(tanh(mu), std); step; channel rewards (time-outs
   bootstrapped with ``gamma * V``); record post-step states in the reset library; for envs whose episode
   ended: one reset call (library update, dual-controller episode returns, curriculum), then reset them to
   frames and states the library samples; normalise the next observations (statistics updated every step).
2. Per-channel GAE, standardisation, mixing with ``w = sigmoid(lambda)``; PPO epochs.
3. Dual step (J, J*, lambda); log; checkpoint every K updates and every few minutes of wall time.

Checkpoints are also written at the end and when SIGINT or SIGTERM arrives: the update under way is
finished (a second signal abandons it; the last checkpoint on disk stays, writes being atomic), saved,
and :class:`TrainingInterrupted` says how far it got (the CLI exits 130 / 143 with the resume command).

A checkpoint holds everything needed to continue exactly: networks and normalisers, optimiser and learning
rate, lambda and its buffers, the reset library (states, statistics, per-env episode buffers, RNG), the
in-flight episodes (env physics states, frames, returns so far, current observations), the env's own
state (curriculum, RNG), the reset histogram, the evaluation curve and the torch / numpy / python RNGs;
and the clip (absolute path, sha256 of its bytes). The file holds tensors and plain values only and is
read with torch's weights-only loader (:mod:`contrack.train.checkpoint`).
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from contrack.core.atomic import atomic_path, write_text_atomic
from contrack.core.errors import Interrupted, UserError
from contrack.core.versions import physics_versions
from contrack.evaluation.episodes import evaluate_policy
from contrack.evaluation.metrics import METRIC_KEYS
from contrack.evaluation.replay import METHOD as REPLAY_METHOD
from contrack.evaluation.replay import reference_replay
from contrack.sim.api import TrackingEnvAPI
from contrack.train.checkpoint import CHECKPOINT_FORMAT, save_checkpoint
from contrack.train.checkpoint import load_checkpoint as _read_checkpoint
from contrack.train.config import GuidanceConfig, TrainConfig, config_from_dict, config_to_dict, flag_of, with_overrides
from contrack.train.dual import DualController
from contrack.train.envs import make_env
from contrack.train.logger import RunLogger
from contrack.train.networks import ActorCritic
from contrack.train.plots import make_plots
from contrack.train.ppo import PPO
from contrack.train.reset_library import ResetLibrary
from contrack.train.rollout_storage import CHANNELS, RolloutStorage, bootstrap_timeouts, channel_rewards
from contrack.train.run_folder import RESUME_OVERRIDABLE, clip_changed, clip_identity, env_meta, remove_temporaries
from contrack.train.variants import method_name

__all__ = ["CHECKPOINT_FORMAT", "RESUME_OVERRIDABLE", "Trainer", "TrainingInterrupted", "checkpoint_path", "load_checkpoint"]

CHECKPOINT_NAME = "last.pt"
PLOT_EVERY_S = 60.0
EVAL_SEED_OFFSET = 7919
"""Evaluation envs are seeded with the run's seed plus this (their own randomness, apart from training's)."""
"""Plots are redrawn at a checkpoint when this long has passed since the last drawing (always at the end)."""
_CHECKPOINT_KEYS = ("clip", "clip_sha256", "config", "update", "env_steps", "wall_s", "policy", "ppo", "dual", "library",
                    "episodes", "rng")  # fmt: skip


class TrainingInterrupted(Interrupted):
    """Training stopped by SIGINT / SIGTERM; ``saved_update`` is the update of the checkpoint on disk (None: none)."""

    def __init__(self, signum: int, update: int, target: int, saved_update: int | None, checkpoint: Path):
        self.signum, self.update, self.target, self.saved_update = signum, update, target, saved_update
        saved = "no checkpoint was written" if saved_update is None else f"checkpoint {checkpoint} at update {saved_update}"
        super().__init__(f"interrupted by {signal.Signals(signum).name} at update {update} of {target}; {saved}", 128 + signum)

    def with_hint(self, resume: str, restart: str) -> Interrupted:
        """The same stop with the command that continues it (``restart`` when nothing was saved)."""
        how = f"resume with: {resume}" if self.saved_update is not None else f"start it again with: {restart}"
        return Interrupted(f"{self}; {how}", self.exit_code)


class _Abandon(BaseException):
    """Raised by the second stop signal wherever training is."""

    def __init__(self, signum: int):
        self.signum = signum


class _StopSignals:
    """SIGINT / SIGTERM while training (main thread only): the first sets :attr:`signum`, the loop then
    finishes the update, saves and stops; a second raises :class:`_Abandon`. Old handlers come back on exit."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, enabled: bool):
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _StopSignals:
        if self.enabled:
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._old.items():
            signal.signal(s, handler)
        self._old.clear()

    def _handle(self, signum: int, frame: object) -> None:
        if self.signum is not None:
            raise _Abandon(signum)
        self.signum = signum
        try:  # an unbuffered write: a print could re-enter a stream the main thread is writing
            os.write(2, f"{signal.Signals(signum).name}: finishing this update, then saving the checkpoint "
                        "(send it again to stop at once; the last checkpoint stays)\n".encode())  # fmt: skip
        except OSError:
            pass


class GuidanceGainDecay:
    """The virtual-object gain over the training updates, decaying as tracking improves (:class:`contrack.train.config.GuidanceConfig`)."""

    def __init__(self, cfg: GuidanceConfig, total_updates: int):
        self.cfg = cfg
        self.total_updates = int(total_updates)
        self.gain = float(cfg.gain_init)
        self.enabled = cfg.gain_init > 0.0
        self._window: list[float] = []

    def step(self, update: int, episode_end_progress: float) -> float:
        """Record one update's mean training-episode end progress; return the gain for the next update."""
        c = self.cfg
        if np.isfinite(episode_end_progress):
            self._window = (self._window + [float(episode_end_progress)])[-c.check_every :]
        if self.gain > 0.0 and update >= c.wait_updates and update % c.check_every == 0 and len(self._window) == c.check_every:
            if float(np.mean(self._window)) >= c.progress_threshold:
                self.gain *= c.decay
        if self.gain < c.min_gain or update >= (1.0 - c.zero_fraction) * self.total_updates:
            self.gain = 0.0
        return self.gain

    def state_dict(self) -> dict[str, Any]:
        return {"gain": self.gain, "window": list(self._window)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore the gain and window (the schedule's length follows the resumed run's ``--updates``)."""
        self.gain, self._window = float(state["gain"]), list(state["window"])


BEST_CHECKPOINT_NAME = "best.pt"
"""Written at every periodic evaluation that beats the best so far (progress, then contact F1)."""


def checkpoint_path(run_dir: str | Path, which: str = "last") -> Path:
    """``RUN/checkpoints/last.pt`` (resume point) or ``best.pt`` (best periodic evaluation)."""
    if which not in ("last", "best"):
        raise UserError(f"--checkpoint must be 'last' or 'best' (got {which!r})")
    return Path(run_dir) / "checkpoints" / (CHECKPOINT_NAME if which == "last" else BEST_CHECKPOINT_NAME)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint written by :class:`Trainer` (weights-only: no code in the file runs); one-line errors."""
    state = _read_checkpoint(path)
    missing = [k for k in _CHECKPOINT_KEYS if k not in state]
    if missing:
        raise UserError(f"{path}: not a complete training checkpoint (no {', '.join(missing)})")
    return state


def build_policy(cfg: TrainConfig, obs_dim: int, critic_obs_dim: int, action_dim: int) -> ActorCritic:
    p = cfg.ppo
    return ActorCritic(
        obs_dim, critic_obs_dim, action_dim, num_channels=len(CHANNELS[p.advantage_mode]),
        actor_hidden=p.actor_hidden, critic_hidden=p.critic_hidden, init_std=p.init_std, min_std=p.min_std,
        obs_normalization=p.obs_normalization, normalizer_eps=p.normalizer_eps,
    )  # fmt: skip


class Trainer:
    """ConTrack PPO on one clip.

    Args:
        clip: clip path (a label for the toy env); recorded as an absolute path with the sha256 of its bytes.
        cfg: the configuration.
        run_dir: run folder (created); ``None`` runs without files (tests).
        env: an already built training env (default: :func:`contrack.train.envs.make_env`).
        eval_fn: ``policy_fn -> metrics dict`` for periodic evaluation (default: from frame 0 on an
            evaluation env of the same clip).
    """

    def __init__(
        self,
        clip: str,
        cfg: TrainConfig,
        run_dir: str | Path | None = None,
        env: TrackingEnvAPI | None = None,
        eval_fn: Callable[[Callable], dict[str, float]] | None = None,
    ):
        self.clip, self.clip_sha256 = clip_identity(clip)
        self.cfg = cfg.validate()
        self.run_dir = Path(run_dir) if run_dir is not None else None
        seed = cfg.run.seed
        if cfg.run.torch_threads > 0:
            torch.set_num_threads(cfg.run.torch_threads)
        random.seed(seed)
        np.random.seed(seed % 2**32)
        torch.manual_seed(seed)
        if env is None:
            env = make_env(self.clip, cfg.env, cfg.env.num_envs, seed)
        self.env = env
        self.num_envs = env.num_envs
        self.num_frames = env.num_frames
        self.mode = cfg.ppo.advantage_mode
        self.policy = build_policy(cfg, env.obs_dim, env.critic_obs_dim, env.action_dim)
        self.generator = torch.Generator().manual_seed(seed)
        self.ppo = PPO(self.policy, cfg.ppo, self.generator)
        self.storage = RolloutStorage(cfg.ppo.steps_per_env, self.num_envs, env.obs_dim, env.critic_obs_dim,
                                      env.action_dim, len(CHANNELS[self.mode]))  # fmt: skip
        self.dual = DualController(cfg.dual)
        self.library = ResetLibrary(env.reference_states(), self.num_envs, cfg.reset, np.random.default_rng(seed + 1))
        self._eval_fn = eval_fn
        self._eval_env: TrackingEnvAPI | None = None
        self._eval_env_state: dict | None = None

        self.update = 0
        self.env_steps = 0
        self.wall_s = 0.0
        self.frames = np.zeros(self.num_envs, dtype=np.int64)
        self.ep_sums = {g: np.zeros(self.num_envs) for g in ("rg", "rs", "rp")}
        self.ep_len = np.zeros(self.num_envs, dtype=np.int64)
        self.hist: list[np.ndarray] = []
        self.eval_curve: list[dict[str, float]] = []
        self.replay: dict | None = None  # reference-replay metrics of the periodic evaluation
        self.best: dict[str, float] | None = None  # the best periodic evaluation: update, progress, contact_f1
        self.finished = False  # the loop reached its --updates (or --max-minutes): the run is complete
        self.saved_update: int | None = None  # the update of the last checkpoint this trainer wrote
        self._plotted_at = -math.inf
        self._hist_now = np.zeros(self.num_frames, dtype=np.int64)
        self._stats = self._new_stats()
        self.guidance = GuidanceGainDecay(cfg.guidance, cfg.run.updates)
        self._apply_guidance()

        ids = np.arange(self.num_envs)
        starts, states = self.library.sample(self.num_envs)
        self._reset(ids, starts, states)
        obs, critic_obs = self.env.observations()
        self._set_obs(obs, critic_obs)

    # ------------------------------------------------------------------ rollout
    def _new_stats(self) -> dict[str, Any]:
        return {"rew": {g: 0.0 for g in ("rg", "rs", "rp")}, "terms": {}, "info": {}, "steps": 0,
                "ep_len": [], "ep_start": [], "ep_end": [], "ep_rg": [], "ep_rs": [], "ep_rp": [],
                "terminated": 0, "timeouts": 0, "overwritten": 0, "reset_calls": 0}  # fmt: skip

    def _set_obs(self, obs: np.ndarray, critic_obs: np.ndarray) -> None:
        o = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))
        c = torch.from_numpy(np.ascontiguousarray(critic_obs, dtype=np.float32))
        self.policy.obs_normalizer.update(o)
        self.policy.critic_obs_normalizer.update(c)
        self.obs_raw, self.critic_obs_raw = o, c
        self.obs_n = self.policy.obs_normalizer(o)
        self.critic_obs_n = self.policy.critic_obs_normalizer(c)

    def _reset(self, ids: np.ndarray, starts: np.ndarray, states: np.ndarray) -> None:
        self.env.reset_envs(ids, starts, states)
        self.library.begin_episodes(ids, starts)
        self.frames[ids] = starts
        for s in self.ep_sums.values():
            s[ids] = 0.0
        self.ep_len[ids] = 0
        self._hist_now += np.bincount(starts, minlength=self.num_frames)

    def _end_episodes(self, ids: np.ndarray, ends: np.ndarray, terminated: np.ndarray) -> None:
        """One reset call for the envs ``ids`` whose episodes just ended."""
        st = self._stats
        lib = self.library.end_episodes(ids, ends)
        st["overwritten"] += lib["overwritten"]
        st["reset_calls"] += 1
        self.dual.add_episodes(self.ep_sums["rg"][ids])
        success = ends >= self.num_frames - 1
        if self.cfg.env.termination.curriculum and hasattr(self.env, "update_curriculum"):
            self.env.update_curriculum(float(success.mean()))
        st["ep_len"] += self.ep_len[ids].tolist()
        st["ep_start"] += self.library.episode_start[ids].tolist()
        st["ep_end"] += ends.tolist()
        for g in ("rg", "rs", "rp"):
            st[f"ep_{g}"] += self.ep_sums[g][ids].tolist()
        st["terminated"] += int(terminated.sum())
        st["timeouts"] += int((~terminated).sum())
        starts, states = self.library.sample(len(ids))
        self._reset(ids, starts, states)

    def _rollout_step(self) -> None:
        cfg = self.cfg.ppo
        sample = self.policy.act(self.obs_n, self.critic_obs_n, self.generator)
        res = self.env.step(sample.actions.numpy())
        rewards = torch.from_numpy(channel_rewards(res.rewards["rg"], res.rewards["rs"], res.rewards["rp"], self.mode))
        terminated = np.asarray(res.terminated, dtype=bool)
        timeouts = np.asarray(res.truncated, dtype=bool) & ~terminated
        dones = terminated | timeouts
        if timeouts.any():
            if cfg.timeout_bootstrap == "next":
                with torch.no_grad():
                    c = self.policy.critic_obs_normalizer(torch.from_numpy(np.asarray(res.critic_obs, dtype=np.float32)))
                    boot = self.policy.values(c)
            else:
                boot = sample.values
            rewards = bootstrap_timeouts(rewards, boot, torch.from_numpy(timeouts), cfg.gamma)
        self.storage.add(self.obs_n, self.critic_obs_n, sample, rewards, torch.from_numpy(dones))

        frames = np.asarray(res.frame, dtype=np.int64)
        self.library.record(frames, self.env.capture_states())
        for g in ("rg", "rs", "rp"):
            self.ep_sums[g] += res.rewards[g]
            self._stats["rew"][g] += float(np.mean(res.rewards[g]))
        for k, v in res.terms.items():
            self._stats["terms"][k] = self._stats["terms"].get(k, 0.0) + float(np.mean(v))
        for k, v in res.info.items():
            v = np.asarray(v)
            if v.shape == (self.num_envs,) and v.dtype.kind in "fiub":
                self._stats["info"][k] = self._stats["info"].get(k, 0.0) + float(np.mean(v))
        self._stats["steps"] += 1
        self.ep_len += 1
        self.frames = np.minimum(frames + 1, self.num_frames - 1)

        obs, critic_obs = np.asarray(res.obs), np.asarray(res.critic_obs)
        if dones.any():
            ids = np.flatnonzero(dones)
            self._end_episodes(ids, frames[ids], terminated[ids])
            new_obs, new_critic = self.env.observations()
            obs, critic_obs = obs.copy(), critic_obs.copy()
            obs[ids], critic_obs[ids] = new_obs[ids], new_critic[ids]
        self._set_obs(obs, critic_obs)
        self.env_steps += self.num_envs

    # ------------------------------------------------------------------ update
    def train_update(self) -> dict[str, float]:
        """Collect one rollout and run one PPO update; return the log row."""
        t0 = time.perf_counter()
        for _ in range(self.cfg.ppo.steps_per_env):
            self._rollout_step()
        t1 = time.perf_counter()
        with torch.no_grad():
            last_values = self.policy.values(self.critic_obs_n)
        self.storage.compute_advantages(last_values, self.cfg.ppo.gamma, self.cfg.ppo.lam)
        ppo_stats = self.ppo.update(self.storage, self.dual.w_task)
        self.storage.clear()
        dual_stats = self.dual.step()
        t2 = time.perf_counter()
        self.update += 1
        self.wall_s += t2 - t0
        self.hist.append(self._hist_now.astype(np.int32))
        self._hist_now = np.zeros(self.num_frames, dtype=np.int64)
        row = self._row(ppo_stats, dual_stats, t1 - t0, t2 - t1)
        if self.guidance.enabled:
            row["guidance_gain"] = self.guidance.gain
            self.guidance.step(self.update, row["episode_end_progress"])
            self._apply_guidance()
        self._stats = self._new_stats()
        return row

    def _apply_guidance(self) -> None:
        """Give the training env the current virtual-object gain (evaluation envs never get one)."""
        if self.guidance.enabled:
            if not hasattr(self.env, "set_virtual_gain"):
                raise UserError("guidance (--guidance-gain) needs an env with virtual object controllers (the MuJoCo env)")
            self.env.set_virtual_gain(self.guidance.gain)

    def _row(self, ppo_stats: dict, dual_stats: dict, rollout_s: float, update_s: float) -> dict[str, float]:
        st = self._stats
        steps = max(st["steps"], 1)
        t_last = self.num_frames - 1

        def mean(x: list) -> float:
            return float(np.mean(x)) if x else float("nan")

        row: dict[str, float] = {"update": self.update, "env_steps": self.env_steps,
                                 "steps_per_s": self.cfg.ppo.steps_per_env * self.num_envs / max(rollout_s + update_s, 1e-9),
                                 "rollout_s": rollout_s, "update_s": update_s, "wall_s": self.wall_s}  # fmt: skip
        row.update(dual_stats)
        row.update(ppo_stats)
        for g in ("rg", "rs", "rp"):
            row[f"reward_{g}"] = st["rew"][g] / steps
        row.update({
            "episode_count": len(st["ep_len"]), "episode_len": mean(st["ep_len"]),
            "episode_start": mean(st["ep_start"]), "episode_end_progress": mean(st["ep_end"]) / t_last if st["ep_end"] else float("nan"),
            "episode_success": mean([float(e >= t_last) for e in st["ep_end"]]),
            "episode_rg": mean(st["ep_rg"]), "episode_rs": mean(st["ep_rs"]), "episode_rp": mean(st["ep_rp"]),
            "episode_terminated": st["terminated"], "episode_timeouts": st["timeouts"],
            "reset_overwritten": st["overwritten"], "reset_calls": st["reset_calls"],
            "reset_ema_len_mean": float(self.library.ema_len.mean()),
            "reset_u_mean": float(self.library.survival_ratio().mean()),
            "reset_best_len_mean": float(self.library.best_len.mean()),
            "reset_frame_mean": float(np.average(np.arange(self.num_frames), weights=self.hist[-1])) if self.hist[-1].sum() else float("nan"),
        })  # fmt: skip
        for k, v in st["terms"].items():
            row[f"term_{k}"] = v / steps
        for k, v in st["info"].items():
            row[f"info_{k}"] = v / steps
        thresholds = getattr(self.env, "thresholds", None)
        if thresholds is not None:
            row["curriculum_pos_threshold"], row["curriculum_rot_threshold"] = (float(x) for x in thresholds)
        return row

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, episodes: int | None = None, policy_fn: Callable | None = None) -> dict[str, float]:
        """Evaluate the deterministic policy (or ``policy_fn``) from frame 0; the training state is untouched."""
        episodes = episodes or self.cfg.run.eval_episodes
        policy_fn = policy_fn or self.policy.policy_fn()
        if self._eval_fn is not None:
            return self._eval_fn(policy_fn)
        return evaluate_policy(self._evaluation_env(episodes), policy_fn, clip=Path(self.clip).stem,
                               method=method_name(self.cfg))  # fmt: skip

    def _evaluation_env(self, episodes: int) -> TrackingEnvAPI:
        """The evaluation env (``episodes`` copies, built once), in the state it had when built."""
        if self._eval_env is None:
            self._eval_env = make_env(self.clip, self.cfg.env, episodes, self.cfg.run.seed + EVAL_SEED_OFFSET, evaluation=True)
            self._eval_env_state = self._eval_env.state_dict() if hasattr(self._eval_env, "state_dict") else None
        if self._eval_env_state is not None:  # every evaluation sees the same env randomness
            self._eval_env.load_state_dict(self._eval_env_state)
        return self._eval_env

    # ------------------------------------------------------------------ loop
    def train(self, updates: int | None = None, progress: Callable[[dict], None] | None = None) -> list[dict[str, float]]:
        """Train until ``updates`` total updates (default: the config's); return the rows logged.

        With a run folder, checkpoints are written every ``checkpoint_every`` updates, after
        ``checkpoint_minutes`` of wall time since the last one, at the end, and on SIGINT / SIGTERM, which
        then raise :class:`TrainingInterrupted` once the checkpoint is on disk.
        """
        target = self.cfg.run.updates if updates is None else updates
        logger = None
        if self.run_dir is not None:
            remove_temporaries(self.run_dir)
            self.write_config()
            logger = RunLogger(self.run_dir, start_update=self.update)
        rows: list[dict[str, float]] = []
        with _StopSignals(enabled=self.run_dir is not None) as stop:
            try:
                target = self._loop(target, rows, logger, stop, progress)
            except _Abandon as exc:
                raise TrainingInterrupted(exc.signum, self.update, target, self.saved_update, checkpoint_path(self.run_dir)) from None
            finally:
                if logger is not None:
                    logger.close()
        return rows

    def _loop(self, target: int, rows: list, logger: RunLogger | None, stop: _StopSignals, progress: Callable | None) -> int:
        rcfg = self.cfg.run
        now = time.monotonic()
        deadline = now + 60.0 * rcfg.max_minutes if rcfg.max_minutes > 0 else None
        next_save = now + 60.0 * rcfg.checkpoint_minutes if rcfg.checkpoint_minutes > 0 else math.inf
        if rcfg.eval_every > 0 and self.update == 0 and not self.eval_curve:
            self._eval_point()
        self.finished = self.update >= target and target >= rcfg.updates
        while self.update < target and stop.signum is None:
            row = self.train_update()
            out_of_time = deadline is not None and time.monotonic() >= deadline
            if out_of_time:
                target = self.update  # the wall-clock budget is spent: this update is the last
            if rcfg.eval_every > 0 and (self.update % rcfg.eval_every == 0 or self.update == rcfg.updates or out_of_time):
                ev = self._eval_point()
                row.update({f"eval_{k}": (float("nan") if ev[k] is None else ev[k]) for k in METRIC_KEYS})
            rows.append(row)
            if logger is not None:
                logger.log(row)
            end = self.update == target
            self.finished = end and (self.update >= rcfg.updates or out_of_time)
            if self.run_dir is not None and (end or stop.signum is not None or self.update % rcfg.checkpoint_every == 0
                                             or time.monotonic() >= next_save):  # fmt: skip
                self.save(final=end or stop.signum is not None)
                next_save = time.monotonic() + 60.0 * rcfg.checkpoint_minutes if rcfg.checkpoint_minutes > 0 else math.inf
            if progress is not None:
                progress(row)
        if stop.signum is not None and self.update < target:
            if self.saved_update != self.update:  # the signal came before the first update (or its evaluation)
                self.save(final=True)
            raise TrainingInterrupted(stop.signum, self.update, target, self.saved_update, checkpoint_path(self.run_dir))
        return target

    def _eval_point(self) -> dict[str, float]:
        if self.replay is None and self._eval_fn is None:
            # the reference replay (zero residual) on the same evaluation env: the curve's baseline
            run = reference_replay(self._evaluation_env(self.cfg.run.eval_episodes))
            self.replay = run.metrics(clip=Path(self.clip).stem, method=REPLAY_METHOD)
        ev = self.evaluate()
        self.eval_curve.append({"update": self.update, **{k: (float("nan") if v is None else v) for k, v in ev.items()
                                                          if k in METRIC_KEYS or k.endswith("_std")}})
        score = (float(ev.get("progress") or 0.0), float(ev.get("contact_f1") or 0.0))
        if self.best is None or score > (self.best["progress"], self.best["contact_f1"]):
            self.best = {"update": self.update, "progress": score[0], "contact_f1": score[1]}
            if self.run_dir is not None:
                save_checkpoint(self.state_dict(), checkpoint_path(self.run_dir, "best"))
        return ev

    # ------------------------------------------------------------------ persistence
    def write_config(self) -> None:
        assert self.run_dir is not None
        self.run_dir.mkdir(parents=True, exist_ok=True)
        meta = {"clip": self.clip, "clip_sha256": self.clip_sha256, "config": config_to_dict(self.cfg),
                **physics_versions(), "env": env_meta(self.env)}  # fmt: skip
        write_text_atomic(self.run_dir / "config.json", json.dumps(meta, indent=2) + "\n")

    def state_dict(self) -> dict[str, Any]:
        env_extra = self.env.state_dict() if hasattr(self.env, "state_dict") else None
        return {
            "format": CHECKPOINT_FORMAT,
            "clip": self.clip,
            "clip_sha256": self.clip_sha256,
            "config": config_to_dict(self.cfg),
            "finished": self.finished,
            "update": self.update,
            "env_steps": self.env_steps,
            "wall_s": self.wall_s,
            "policy": self.policy.state_dict(),
            "ppo": self.ppo.state_dict(),
            "dual": self.dual.state_dict(),
            "library": self.library.state_dict(),
            "episodes": {
                "env_states": self.env.capture_states(),
                "frames": self.frames.copy(),
                "ep_sums": {k: v.copy() for k, v in self.ep_sums.items()},
                "ep_len": self.ep_len.copy(),
                "obs_raw": self.obs_raw.clone(),
                "critic_obs_raw": self.critic_obs_raw.clone(),
                "obs_n": self.obs_n.clone(),
                "critic_obs_n": self.critic_obs_n.clone(),
            },
            "env_state": env_extra,
            "reset_hist": np.stack(self.hist) if self.hist else np.zeros((0, self.num_frames), np.int32),
            "reset_hist_pending": self._hist_now.copy(),
            "eval_curve": list(self.eval_curve),
            "replay": self.replay,
            "guidance": self.guidance.state_dict(),
            "best": self.best,
            "rng": {
                "generator": self.generator.get_state(),
                "torch": torch.get_rng_state(),
                "numpy": np.random.get_state(),
                "python": random.getstate(),
            },
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore everything :meth:`state_dict` saved (the env must be the same clip and size)."""
        ep = state["episodes"]
        if ep["env_states"].shape[0] != self.num_envs:
            raise UserError(f"checkpoint has {ep['env_states'].shape[0]} envs, this run {self.num_envs}")
        self.update = int(state["update"])
        self.env_steps = int(state["env_steps"])
        self.wall_s = float(state["wall_s"])
        self.policy.load_state_dict(state["policy"])
        self.ppo.load_state_dict(state["ppo"])
        self.dual.load_state_dict(state["dual"])
        self.library.load_state_dict(state["library"])
        self.env.reset_envs(np.arange(self.num_envs), ep["frames"], ep["env_states"])
        if state.get("env_state") is not None and hasattr(self.env, "load_state_dict"):
            self.env.load_state_dict(state["env_state"])
        self.frames = np.asarray(ep["frames"]).copy()
        self.ep_sums = {k: np.asarray(v).copy() for k, v in ep["ep_sums"].items()}
        self.ep_len = np.asarray(ep["ep_len"]).copy()
        self.obs_raw, self.critic_obs_raw = ep["obs_raw"].clone(), ep["critic_obs_raw"].clone()
        self.obs_n, self.critic_obs_n = ep["obs_n"].clone(), ep["critic_obs_n"].clone()
        self.hist = [row.copy() for row in np.asarray(state["reset_hist"])]
        self._hist_now = np.asarray(state["reset_hist_pending"]).copy()
        self.eval_curve = list(state["eval_curve"])
        self.replay = state.get("replay")
        self.best = state.get("best")
        self.finished = bool(state.get("finished", False))
        self.saved_update = self.update
        if state.get("guidance") is not None:
            self.guidance.load_state_dict(state["guidance"])
            self._apply_guidance()
        rng = state["rng"]
        self.generator.set_state(rng["generator"])
        torch.set_rng_state(rng["torch"])
        np.random.set_state(rng["numpy"])
        random.setstate(rng["python"])
        self._stats = self._new_stats()

    def save(self, final: bool = True) -> Path:
        """Write the checkpoint (atomically), the reset histogram, library state, eval curve and plots.

        The plots are redrawn when ``final`` or :data:`PLOT_EVERY_S` after the last drawing.
        """
        assert self.run_dir is not None
        path = checkpoint_path(self.run_dir)
        state = self.state_dict()
        save_checkpoint(state, path)
        self.saved_update = self.update
        if self.cfg.run.keep_checkpoints:
            save_checkpoint(state, path.with_name(f"ckpt_{self.update:06d}.pt"))
        with atomic_path(self.run_dir / "reset_hist.npy") as tmp:
            np.save(tmp, state["reset_hist"])
        lib = self.library
        with atomic_path(self.run_dir / "reset_library.npz") as tmp:
            np.savez(tmp, ema_len=lib.ema_len, best_len=lib.best_len, survival_ratio=lib.survival_ratio(),
                     sampling_probs=lib.sampling_probs(), boundary_candidates=lib.boundary_candidates(),
                     states=lib.states)  # fmt: skip
        if self.eval_curve:
            keys = list(self.eval_curve[0])
            lines = [",".join(keys)] + [",".join(_csv_num(r.get(k)) for k in keys) for r in self.eval_curve]
            write_text_atomic(self.run_dir / "eval_curve.csv", "\n".join(lines) + "\n")
        if self.replay is not None:
            write_text_atomic(self.run_dir / "replay.json", json.dumps(self.replay, indent=2) + "\n")
        if not self.cfg.run.plots or not (final or time.monotonic() - self._plotted_at >= PLOT_EVERY_S):
            return path
        self._plotted_at = time.monotonic()
        replay = None if self.replay is None else self.replay.get("progress")
        make_plots(self.run_dir, alpha=self.cfg.dual.alpha if self.cfg.dual.mode == "adaptive" else None,
                   replay_progress=replay)  # fmt: skip
        return path

    @classmethod
    def resume(
        cls,
        run_dir: str | Path,
        overrides: dict[tuple[str, ...], Any] | None = None,
        env: TrackingEnvAPI | None = None,
        eval_fn: Callable | None = None,
    ) -> Trainer:
        """A trainer restored from ``run_dir``'s last checkpoint, with its stored config.

        ``overrides`` (field path -> value) may change the run options only (``RESUME_OVERRIDABLE``,
        e.g. ``("run", "updates")`` to extend training); anything else would break the exact continuation.
        """
        path = checkpoint_path(run_dir)
        state = load_checkpoint(path)
        problem = clip_changed(state["clip"], state["clip_sha256"])
        if problem is not None:
            raise UserError(f"{run_dir}: {problem}; a run continues only on the clip it started on "
                            "(start a new run: --overwrite or another --out)")  # fmt: skip
        try:
            cfg = config_from_dict(TrainConfig, state["config"])
        except (UserError, TypeError, ValueError, AttributeError) as exc:
            raise UserError(f"{path}: config: {exc}") from None
        if overrides:
            overrides = {p: v for p, v in overrides.items() if _get(cfg, p) != v}
            bad = [p for p in overrides if p[0] != "run" or p[1] not in RESUME_OVERRIDABLE]
            if bad:
                names = ", ".join(flag_of(p) for p in bad)
                raise UserError(f"{run_dir}: {names} cannot change on --resume (the run continues with its stored config)")
            cfg = with_overrides(cfg, overrides)
        trainer = cls(state["clip"], cfg, run_dir, env=env, eval_fn=eval_fn)
        try:
            trainer.load_state_dict(state)
        except (KeyError, IndexError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            raise UserError(f"{path}: the checkpoint does not fit its run ({type(exc).__name__}: {str(exc)[:160]})") from None
        return trainer


def _get(cfg: Any, path: tuple[str, ...]) -> Any:
    for name in path:
        cfg = getattr(cfg, name)
    return cfg


def _csv_num(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    return f"{v:.7g}" if isinstance(v, float) else str(v)
