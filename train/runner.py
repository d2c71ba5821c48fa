"""The training loop: ConTrack PPO on one clip (paper Algorithms 1 and 2, release semantics).

One update, :meth:`Trainer.train_update`, read top to bottom:

1. collect ``steps_per_env`` env steps of every env under the reset library
   (:class:`~contrack.train.collector.RolloutCollector`);
2. feed the completed episodes' task returns to the dual controller; per-channel GAE; PPO epochs with the
   task weight ``w = sigmoid(lambda)``; the dual step (J, J*, lambda);
3. the log row (:mod:`~contrack.train.episode_stats`), the guidance gain of the next update.

:meth:`Trainer.train` repeats it, evaluating every ``eval_every`` updates
(:class:`~contrack.train.evaluator.PeriodicEvaluator`, best checkpoint included), logging
(:class:`~contrack.train.logger.RunLogger`) and checkpointing every K updates, every few minutes, at the
end and on SIGINT / SIGTERM (:class:`~contrack.train.checkpointing.Checkpointer`,
:mod:`~contrack.train.interrupt`).

A checkpoint (:meth:`Trainer.state_dict`) holds everything needed to continue exactly: networks and
normalisers, optimiser and learning rate, lambda and its buffers, the reset library, the in-flight
episodes (env physics states, frames, returns so far, observations), the env's own state (curriculum,
RNG), the reset histogram, the evaluation curve, the guidance gain and the RNGs; and the clip and the plan
when there is one (absolute path, sha256 of its bytes).
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from contrack.core.cores import usable_cores
from contrack.core.errors import UserError
from contrack.evaluation.episodes import PolicyFn
from contrack.evaluation.metrics import METRIC_KEYS
from contrack.sim.api import TrackingEnvAPI
from contrack.train.checkpoint import CHECKPOINT_FORMAT
from contrack.train.checkpointing import (
    Checkpointer,
    checkpoint_path,
    load_checkpoint,
    restore_rng,
    resume_config,
    rng_state,
)
from contrack.train.collector import RolloutCollector
from contrack.train.config import TrainConfig, config_to_dict
from contrack.train.device import device_name, resolve_device
from contrack.train.dual import DualController
from contrack.train.envs import make_env
from contrack.train.evaluator import EvalFn, PeriodicEvaluator
from contrack.train.guidance import GuidanceGainDecay
from contrack.train.interrupt import Abandoned, StopSignals, TrainingInterrupted
from contrack.train.learner_threads import LearnerThreads
from contrack.train.logger import RunLogger
from contrack.train.networks import build_policy
from contrack.train.plan import Plan, load_plan, run_plan
from contrack.train.ppo import PPO
from contrack.train.reset_library import ResetLibrary
from contrack.train.rollout_storage import CHANNELS, RolloutStorage
from contrack.train.run_folder import clip_identity, remove_temporaries, write_run_config

__all__ = ["Trainer"]


class Trainer:
    """ConTrack PPO on one clip.

    Args:
        clip: clip path (a label for the toy env); recorded as an absolute path with the sha256 of its bytes.
        cfg: the configuration.
        run_dir: run folder (created); ``None`` runs without files (tests).
        env: an already built training env (default: :func:`contrack.train.envs.make_env`).
        eval_fn: ``policy_fn -> metrics dict`` for periodic evaluation (default: from frame 0 on an
            evaluation env of the same clip).
        plan: a trajectory file of the clip whose joint targets are the base of the residual
            (:mod:`contrack.train.plan`, ``--plan``), or an already loaded :class:`~contrack.train.plan.Plan`;
            recorded as an absolute path with the sha256 of its bytes.
    """

    def __init__(
        self,
        clip: str,
        cfg: TrainConfig,
        run_dir: str | Path | None = None,
        env: TrackingEnvAPI | None = None,
        eval_fn: EvalFn | None = None,
        plan: str | Path | Plan | None = None,
    ):
        self.clip, self.clip_sha256 = clip_identity(clip)
        self.plan = plan if isinstance(plan, Plan) or plan is None else load_plan(plan, self.clip)
        self.cfg = cfg.validate()
        self.run_dir = Path(run_dir) if run_dir is not None else None
        seed, p = cfg.run.seed, cfg.ppo
        if cfg.run.torch_threads > 0:
            torch.set_num_threads(cfg.run.torch_threads)
        self.device = resolve_device(cfg.run.device)
        random.seed(seed)
        np.random.seed(seed % 2**32)
        torch.manual_seed(seed)
        self.env = env if env is not None else make_env(self.clip, cfg.env, cfg.env.num_envs, seed, plan=self.plan)
        e = self.env
        self.policy = build_policy(cfg, e.obs_dim, e.critic_obs_dim, e.action_dim).to(self.device)
        # minibatch orders: a CPU generator; the action noise: the same one on the CPU (the CPU learner's
        # numbers), a generator of the device otherwise
        self.generator = torch.Generator().manual_seed(seed)
        on_cpu = self.device.type == "cpu"
        self.noise_generator = self.generator if on_cpu else torch.Generator(self.device).manual_seed(seed)
        # the epochs' torch threads (0: the faster of one and every usable core, timed); CPU learner only
        threads = LearnerThreads(cfg.run.learner_threads, usable_cores()) if on_cpu else None
        self.ppo = PPO(self.policy, p, self.generator, threads=threads)
        self.storage = RolloutStorage(
            p.steps_per_env,
            e.num_envs,
            e.obs_dim,
            e.critic_obs_dim,
            e.action_dim,
            len(CHANNELS[p.advantage_mode]),
            device=self.device,
        )
        self.dual = DualController(cfg.dual)
        self.library = ResetLibrary(e.reference_states(), e.num_envs, cfg.reset, np.random.default_rng(seed + 1))
        self.evaluator = PeriodicEvaluator(self.clip, self.cfg, eval_fn, self.plan)
        alpha = cfg.dual.alpha if cfg.dual.mode == "adaptive" else None
        self.checkpointer = Checkpointer(self.run_dir, cfg.run, alpha) if self.run_dir is not None else None
        self.update = 0
        self.wall_s = 0.0
        self.finished = False  # the loop reached its --updates (or --max-minutes): the run is complete
        self.saved_update: int | None = None  # the update of the last checkpoint this trainer wrote
        self.guidance = GuidanceGainDecay(cfg.guidance, cfg.run.updates)
        self.guidance.apply(self.env)
        self.collector = RolloutCollector(
            e, self.policy, self.storage, self.library, p, cfg.env.termination.curriculum, self.noise_generator
        )

    @property
    def env_steps(self) -> int:
        return self.collector.env_steps

    # ------------------------------------------------------------------ one update
    def train_update(self) -> dict[str, float]:
        """Collect one rollout and run one PPO update; return the log row."""
        p = self.cfg.ppo
        t0 = time.perf_counter()
        stats = self.collector.collect(p.steps_per_env)
        t1 = time.perf_counter()
        self.dual.add_episodes(np.asarray(stats.returns["rg"]))  # J: task returns of the completed episodes
        with torch.no_grad():
            last_values = self.policy.values(self.collector.critic_obs_n)
        self.storage.compute_advantages(last_values, p.gamma, p.lam)
        ppo_stats = self.ppo.update(self.storage, self.dual.w_task)
        self.storage.clear()
        dual_stats = self.dual.step()
        t2 = time.perf_counter()
        self.update += 1
        self.wall_s += t2 - t0

        row: dict[str, float] = {
            "update": self.update,
            "env_steps": self.env_steps,
            "steps_per_s": p.steps_per_env * self.env.num_envs / max(t2 - t0, 1e-9),
            "rollout_s": t1 - t0,
            "update_s": t2 - t1,
            "wall_s": self.wall_s,
        }
        row.update(dual_stats)
        row.update(ppo_stats)
        row.update(stats.row(self.library, self.collector.reset_hist[-1], self.env.thresholds))
        if self.guidance.enabled:
            row["guidance_gain"] = self.guidance.gain
            self.guidance.step(self.update, row["episode_end_progress"])
            self.guidance.apply(self.env)
        return row

    # ------------------------------------------------------------------ the loop
    def train(
        self, updates: int | None = None, progress: Callable[[dict], None] | None = None
    ) -> list[dict[str, float]]:
        """Train until ``updates`` total updates (default: the config's); return the rows logged.

        With a run folder, checkpoints are written every ``checkpoint_every`` updates, after
        ``checkpoint_minutes`` of wall time since the last one, at the end, and on SIGINT / SIGTERM, which
        then raise :class:`~contrack.train.interrupt.TrainingInterrupted` once the checkpoint is on disk.
        """
        target = self.cfg.run.updates if updates is None else updates
        logger = None
        if self.run_dir is not None:
            remove_temporaries(self.run_dir)
            plan = None if self.plan is None else (self.plan.path, self.plan.sha256)
            write_run_config(
                self.run_dir, self.clip, self.clip_sha256, self.cfg, self.env, device_name(self.device), plan
            )
            logger = RunLogger(self.run_dir, start_update=self.update)
        rows: list[dict[str, float]] = []
        with StopSignals(enabled=self.run_dir is not None) as stop:
            try:
                self._loop(target, rows, logger, stop, progress)
            except Abandoned as exc:
                raise TrainingInterrupted(
                    exc.signum, self.update, target, self.saved_update, self._last_path()
                ) from None
            finally:
                if logger is not None:
                    logger.close()
        return rows

    def _loop(
        self, target: int, rows: list, logger: RunLogger | None, stop: StopSignals, progress: Callable | None
    ) -> None:
        rcfg = self.cfg.run
        deadline = time.monotonic() + 60.0 * rcfg.max_minutes if rcfg.max_minutes > 0 else None
        if self.checkpointer is not None:
            self.checkpointer.start()
        if rcfg.eval_every > 0 and self.update == 0 and not self.evaluator.curve:
            self._evaluate_point()
        self.finished = self.update >= target and target >= rcfg.updates
        while self.update < target and stop.signum is None:
            row = self.train_update()
            out_of_time = deadline is not None and time.monotonic() >= deadline
            if out_of_time:
                target = self.update  # the wall-clock budget is spent: this update is the last
            if rcfg.eval_every > 0 and (
                self.update % rcfg.eval_every == 0 or self.update == rcfg.updates or out_of_time
            ):
                ev = self._evaluate_point()
                row.update({f"eval_{k}": (float("nan") if ev[k] is None else ev[k]) for k in METRIC_KEYS})
            rows.append(row)
            if logger is not None:
                logger.log(row)
            end = self.update == target
            self.finished = end and (self.update >= rcfg.updates or out_of_time)
            stopping = end or stop.signum is not None
            if self.checkpointer is not None and (stopping or self.checkpointer.due(self.update)):
                self.save(final=stopping)
            if progress is not None:
                progress(row)
        if stop.signum is not None and self.update < target:
            if self.saved_update != self.update:  # the signal came before the first update (or its evaluation)
                self.save(final=True)
            raise TrainingInterrupted(stop.signum, self.update, target, self.saved_update, self._last_path())

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, episodes: int | None = None, policy_fn: PolicyFn | None = None) -> dict[str, Any]:
        """Evaluate the deterministic policy (or ``policy_fn``) from frame 0; the training state is untouched."""
        return self.evaluator.evaluate(policy_fn or self.policy.policy_fn(), episodes)

    def _evaluate_point(self) -> dict[str, Any]:
        """A point of the evaluation curve; the best checkpoint when it beats the best so far."""
        ev, improved = self.evaluator.point(self.update, self.policy.policy_fn())
        if improved and self.checkpointer is not None:
            self.checkpointer.write_best(self.state_dict())
        return ev

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """The whole training state (see the module docstring); tensors, arrays and plain values."""
        return {
            "format": CHECKPOINT_FORMAT,
            "clip": self.clip,
            "clip_sha256": self.clip_sha256,
            "plan": None if self.plan is None else self.plan.path,
            "plan_sha256": None if self.plan is None else self.plan.sha256,
            "config": config_to_dict(self.cfg),
            "finished": self.finished,
            "update": self.update,
            "wall_s": self.wall_s,
            "policy": self.policy.state_dict(),
            "ppo": self.ppo.state_dict(),
            "dual": self.dual.state_dict(),
            "library": self.library.state_dict(),
            **self.collector.state_dict(),  # env_steps, episodes, reset_hist, reset_hist_pending
            "env_state": self.env.state_dict(),
            **self.evaluator.state_dict(),  # eval_curve, replay, best
            "guidance": self.guidance.state_dict(),
            "rng": self._rng_state(),
        }

    def _rng_state(self) -> dict[str, Any]:
        state = rng_state(self.generator)
        if self.noise_generator is not self.generator:
            state["device_generator"] = self.noise_generator.get_state()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore everything :meth:`state_dict` saved (the env must be the same clip and size)."""
        self.collector.load_state_dict(state)  # first: it checks the number of envs, and resets the env
        self.env.load_state_dict(state["env_state"])
        self.update = int(state["update"])
        self.wall_s = float(state["wall_s"])
        self.policy.load_state_dict(state["policy"])
        self.ppo.load_state_dict(state["ppo"])
        self.dual.load_state_dict(state["dual"])
        self.library.load_state_dict(state["library"])
        self.evaluator.load_state_dict(state)
        self.finished = bool(state.get("finished", False))
        self.saved_update = self.update
        self.guidance.load_state_dict(state["guidance"])
        self.guidance.apply(self.env)
        restore_rng(state["rng"], self.generator)
        if self.noise_generator is not self.generator and "device_generator" in state["rng"]:
            # the action noise of a run that was on a device; one that moves there from the CPU keeps the
            # device generator's fresh seeded stream
            self.noise_generator.set_state(state["rng"]["device_generator"])

    def save(self, final: bool = True) -> Path:
        """Write the checkpoint (atomically) and the run files beside it (plots when ``final`` or a while after
        the last drawing)."""
        assert self.checkpointer is not None, "a trainer without a run folder saves nothing"
        state = self.state_dict()
        path = self.checkpointer.write(state)
        self.saved_update = self.update
        self.checkpointer.write_run_files(state, self.library, self.evaluator.curve, self.evaluator.replay, final)
        return path

    def _last_path(self) -> Path:
        assert self.run_dir is not None, "stop signals are handled with a run folder only"
        return checkpoint_path(self.run_dir)

    @classmethod
    def resume(
        cls,
        run_dir: str | Path,
        overrides: dict[tuple[str, ...], Any] | None = None,
        env: TrackingEnvAPI | None = None,
        eval_fn: EvalFn | None = None,
    ) -> Trainer:
        """A trainer restored from ``run_dir``'s last checkpoint, with its stored config.

        ``overrides`` (field path -> value) may change the run options only (``RESUME_OVERRIDABLE``,
        e.g. ``("run", "updates")`` to extend training); anything else would break the exact continuation.
        """
        path = checkpoint_path(run_dir)
        state = load_checkpoint(path)
        plan = run_plan(run_dir, state.get("plan"), state.get("plan_sha256"), state["clip"])
        cfg = resume_config(run_dir, state, overrides)
        trainer = cls(state["clip"], cfg, run_dir, env=env, eval_fn=eval_fn, plan=plan)
        try:
            trainer.load_state_dict(state)
        except (KeyError, IndexError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            raise UserError(
                f"{path}: the checkpoint does not fit its run ({type(exc).__name__}: {str(exc)[:160]})"
            ) from None
        return trainer
