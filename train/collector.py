"""Rollout collection: the training env stepped by the policy under the reset library.

One :meth:`RolloutCollector.step` (docs/training.md#the-update-loop):

1. sample actions ``N(tanh(mu), std)`` for the normalised observations; step the env;
2. channel rewards (times ``reward_scale``), time-outs bootstrapped with ``gamma * V``; the transition goes
   into the storage;
3. the post-step states go into the reset library; the episode returns, lengths and the update's
   :class:`~contrack.train.episode_stats.EpisodeStats` grow;
4. envs whose episode ended make one reset call: the library folds their episodes in, the threshold
   curriculum gets their success, and they restart at frames and states the library samples;
5. the next observations (the restarted envs' fresh ones) update the normalisers and are normalised.

The collector owns the in-flight episodes (frames, returns so far, lengths, current observations) and the
histogram of reset start frames; :meth:`RolloutCollector.state_dict` is their part of a checkpoint.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from contrack.core.errors import UserError
from contrack.sim.api import TrackingEnvAPI
from contrack.train.config import PPOConfig
from contrack.train.device import to_device
from contrack.train.episode_stats import GROUPS, EpisodeStats
from contrack.train.networks import ActorCritic
from contrack.train.reset_library import ResetLibrary
from contrack.train.rollout_storage import RolloutStorage, bootstrap_timeouts, channel_rewards


class RolloutCollector:
    """Fills :class:`RolloutStorage` from ``env`` with ``policy``; every env starts its first episode from the
    library here.

    Args:
        env: the training env.
        policy: the actor-critic (its observation normalisers are updated every step).
        storage: the rollout buffers.
        library: the reset library (start frames and states; the states reached).
        cfg: PPO settings (discount, time-out bootstrap, advantage channels).
        curriculum: whether ending episodes feed the env's threshold curriculum.
        generator: the torch RNG of the action noise (on the policy's device).
    """

    def __init__(
        self,
        env: TrackingEnvAPI,
        policy: ActorCritic,
        storage: RolloutStorage,
        library: ResetLibrary,
        cfg: PPOConfig,
        curriculum: bool,
        generator: torch.Generator,
    ):
        self.env, self.policy, self.storage, self.library = env, policy, storage, library
        self.cfg, self.curriculum, self.generator = cfg, curriculum, generator
        n, t = env.num_envs, env.num_frames
        self.env_steps = 0
        self.frames = np.zeros(n, dtype=np.int64)  # the next reference frame of each env
        self.returns = {g: np.zeros(n) for g in GROUPS}  # of the episodes in flight
        self.lengths = np.zeros(n, dtype=np.int64)
        self.reset_hist: list[np.ndarray] = []  # per update: resets per start frame (T,)
        self.reset_counts = np.zeros(t, dtype=np.int64)  # this update's, so far
        self.stats = EpisodeStats(n, t)
        starts, states = library.sample(n)
        self._reset(np.arange(n), starts, states)
        self._set_obs(*to_device(list(env.observations()), storage.device))

    # ---------------------------------------------------------------------------------------------
    def collect(self, num_steps: int) -> EpisodeStats:
        """``num_steps`` steps of every env into the storage; the update's statistics."""
        self.stats = EpisodeStats(self.env.num_envs, self.env.num_frames)
        for _ in range(num_steps):
            self.step()
        self.reset_hist.append(self.reset_counts.astype(np.int32))
        self.reset_counts = np.zeros(self.env.num_frames, dtype=np.int64)
        return self.stats

    def step(self) -> None:
        """One step of every env (the module docstring's steps 1 to 5).

        The env's host-side work (library, statistics, resets) runs first; then one batched copy moves the
        step's rewards, flags and next observations onto the learner's device
        (:func:`~contrack.train.device.to_device`), where bootstrapping, the storage and the normalisers
        use them in the order of steps 2 and 5.
        """
        cfg = self.cfg
        sample = self.policy.act(self.obs_n, self.critic_obs_n, self.generator)
        res = self.env.step(sample.actions.cpu().numpy())
        rewards = channel_rewards(res.rewards["rg"], res.rewards["rs"], res.rewards["rp"], cfg.advantage_mode)
        if cfg.reward_scale != 1.0:  # what the critic fits; the episode returns below stay unscaled
            rewards = rewards * cfg.reward_scale
        terminated = np.asarray(res.terminated, dtype=bool)
        timeouts = np.asarray(res.truncated, dtype=bool) & ~terminated
        dones = terminated | timeouts
        any_timeout = bool(timeouts.any())

        frames = np.asarray(res.frame, dtype=np.int64)
        self.library.record(frames, self.env.capture_states())
        for g in GROUPS:
            self.returns[g] += res.rewards[g]
        self.stats.add_step(res)
        self.lengths += 1
        self.frames = np.minimum(frames + 1, self.env.num_frames - 1)

        obs, critic_obs = np.asarray(res.obs), np.asarray(res.critic_obs)
        final_critic = critic_obs  # the post-step observations, before any restart (the 'next' bootstrap)
        if dones.any():
            ids = np.flatnonzero(dones)
            self._end_episodes(ids, frames[ids], terminated[ids])
            new_obs, new_critic = self.env.observations()
            obs, critic_obs = obs.copy(), critic_obs.copy()
            obs[ids], critic_obs[ids] = new_obs[ids], new_critic[ids]

        host = [rewards, timeouts, dones, obs, critic_obs]
        if any_timeout and cfg.timeout_bootstrap == "next":
            host.append(final_critic)
        moved = to_device(host, self.storage.device)
        rewards_t, timeouts_t, dones_t, obs_t, critic_t = moved[:5]
        if any_timeout:
            if cfg.timeout_bootstrap == "next":
                with torch.no_grad():
                    boot = self.policy.values(self.policy.critic_obs_normalizer(moved[5]))
            else:
                boot = sample.values
            rewards_t = bootstrap_timeouts(rewards_t, boot, timeouts_t, cfg.gamma)
        self.storage.add(self.obs_n, self.critic_obs_n, sample, rewards_t, dones_t.bool())
        self._set_obs(obs_t, critic_t)
        self.env_steps += self.env.num_envs

    def _end_episodes(self, ids: np.ndarray, ends: np.ndarray, terminated: np.ndarray) -> None:
        """One reset call for the envs ``ids`` whose episodes just ended (at frames ``ends``)."""
        lib = self.library.end_episodes(ids, ends)
        if self.curriculum:
            self.env.update_curriculum(float((ends >= self.env.num_frames - 1).mean()))
        self.stats.add_episodes(
            self.lengths[ids],
            self.library.episode_start[ids],
            ends,
            {g: r[ids] for g, r in self.returns.items()},
            terminated,
            int(lib["overwritten"]),
        )
        starts, states = self.library.sample(len(ids))
        self._reset(ids, starts, states)

    def _reset(self, ids: np.ndarray, starts: np.ndarray, states: np.ndarray) -> None:
        self.env.reset_envs(ids, starts, states)
        self.library.begin_episodes(ids, starts)
        self.frames[ids] = starts
        for r in self.returns.values():
            r[ids] = 0.0
        self.lengths[ids] = 0
        self.reset_counts += np.bincount(starts, minlength=self.env.num_frames)

    def _set_obs(self, o: torch.Tensor, c: torch.Tensor) -> None:
        """The next raw observations (float32 on the learner's device): normalisers updated, then applied."""
        self.policy.obs_normalizer.update(o)
        self.policy.critic_obs_normalizer.update(c)
        self.obs_raw, self.critic_obs_raw = o, c
        self.obs_n = self.policy.obs_normalizer(o)
        self.critic_obs_n = self.policy.critic_obs_normalizer(c)

    # ---------------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """The checkpoint's ``env_steps``, ``episodes`` (in flight, with the env physics states), ``reset_hist``
        and ``reset_hist_pending``."""
        return {
            "env_steps": self.env_steps,
            "episodes": {
                "env_states": self.env.capture_states(),
                "frames": self.frames.copy(),
                "ep_sums": {k: v.copy() for k, v in self.returns.items()},
                "ep_len": self.lengths.copy(),
                "obs_raw": self.obs_raw.cpu().clone(),
                "critic_obs_raw": self.critic_obs_raw.cpu().clone(),
                "obs_n": self.obs_n.cpu().clone(),
                "critic_obs_n": self.critic_obs_n.cpu().clone(),
            },
            "reset_hist": np.stack(self.reset_hist)
            if self.reset_hist
            else np.zeros((0, self.env.num_frames), np.int32),
            "reset_hist_pending": self.reset_counts.copy(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s keys of a checkpoint, the env's physics states included."""
        ep = state["episodes"]
        n = self.env.num_envs
        if ep["env_states"].shape[0] != n:
            raise UserError(f"checkpoint has {ep['env_states'].shape[0]} envs, this run {n}")
        self.env_steps = int(state["env_steps"])
        self.env.reset_envs(np.arange(n), ep["frames"], ep["env_states"])
        self.frames = np.asarray(ep["frames"]).copy()
        self.returns = {k: np.asarray(v).copy() for k, v in ep["ep_sums"].items()}
        self.lengths = np.asarray(ep["ep_len"]).copy()
        device = self.storage.device
        self.obs_raw, self.critic_obs_raw = (
            ep["obs_raw"].to(device, copy=True),
            ep["critic_obs_raw"].to(device, copy=True),
        )
        self.obs_n, self.critic_obs_n = ep["obs_n"].to(device, copy=True), ep["critic_obs_n"].to(device, copy=True)
        self.reset_hist = [row.copy() for row in np.asarray(state["reset_hist"])]
        self.reset_counts = np.asarray(state["reset_hist_pending"]).copy()
        self.stats = EpisodeStats(n, self.env.num_frames)
