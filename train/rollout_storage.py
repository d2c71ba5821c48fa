"""Rollout storage and per-channel advantages (docs/training.md#two-channel-critic).

One update collects ``S`` steps of ``N`` envs. Rewards are kept per channel ``C``:

* ``two_channel`` (release): ``(rg + rp, rs + rp)``;
* ``three_channel`` (paper): ``(rg, rs, rp)``.

Time-outs bootstrap each channel with ``+ gamma * V_c`` (:func:`bootstrap_timeouts`); GAE then runs per
channel with time-outs treated as episode ends (:func:`gae`); returns are ``A + V``; each channel's
advantage is standardised over the whole rollout (:func:`standardize`) and the channels are mixed with the
task weight (:func:`mix_advantages`). The mixed advantage is not standardised again.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch

CHANNELS = {"two_channel": ("g", "s"), "three_channel": ("g", "s", "p"), "single": ("sum",)}


def channel_rewards(rg: np.ndarray, rs: np.ndarray, rp: np.ndarray, mode: str = "two_channel") -> np.ndarray:
    """(N, C) float32 channel rewards from the three groups."""
    if mode == "two_channel":
        out = np.stack([rg + rp, rs + rp], axis=-1)
    elif mode == "three_channel":
        out = np.stack([rg, rs, rp], axis=-1)
    elif mode == "single":  # fixed reward weights: one return of rg + rs + rp (the baselines' presets)
        out = (rg + rs + rp)[..., None]
    else:
        raise ValueError(f"unknown advantage mode {mode!r}")
    return out.astype(np.float32)


def bootstrap_timeouts(
    rewards: torch.Tensor, values: torch.Tensor, timeouts: torch.Tensor, gamma: float
) -> torch.Tensor:
    """``rewards + gamma * values`` where ``timeouts`` (per env); shapes (N, C), (N, C), (N,)."""
    return rewards + gamma * values * timeouts.to(rewards.dtype).unsqueeze(-1)


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation per channel.

    Args:
        rewards, values: (S, N, C) (rewards already time-out bootstrapped).
        dones: (S, N) bool, the episode ended at this step (terminated or timed out).
        last_values: (N, C) value of the observation after the last step.

    Returns:
        ``(advantages, returns)``, both (S, N, C); ``returns = advantages + values``.
    """
    steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    next_adv = torch.zeros_like(last_values)
    next_values = last_values
    for t in reversed(range(steps)):
        not_done = (~dones[t]).to(rewards.dtype).unsqueeze(-1)
        delta = rewards[t] + gamma * next_values * not_done - values[t]
        next_adv = delta + gamma * lam * not_done * next_adv
        advantages[t] = next_adv
        next_values = values[t]
    return advantages, advantages + values


def standardize(advantages: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Standardise each channel (last dim) over all other dims: ``(A - mean) / (std + eps)``."""
    flat = advantages.reshape(-1, advantages.shape[-1])
    mean = flat.mean(0)
    std = flat.std(0) if flat.shape[0] > 1 else torch.zeros_like(mean)
    return (advantages - mean) / (std + eps)


def mix_advantages(advantages: torch.Tensor, w_task: float, mode: str = "two_channel") -> torch.Tensor:
    """``w A_g + (1 - w) A_s`` (+ ``A_p`` in the three-channel form; the one advantage when single);
    (..., C) -> (...)."""
    if mode == "single":
        return advantages[..., 0]
    out = w_task * advantages[..., 0] + (1.0 - w_task) * advantages[..., 1]
    if mode == "three_channel":
        out = out + advantages[..., 2]
    return out


class RolloutStorage:
    """Fixed-size buffers for one update's rollout (normalised observations, as the policy saw them), on the
    learner's ``device``.

    :meth:`minibatches` packs the fields a PPO step reads into one ``(S * N, width)`` tensor once per update
    and gathers each minibatch with one ``index_select`` (a view per field): the same values as indexing
    every buffer, with one copy instead of nine per minibatch.
    """

    def __init__(
        self,
        num_steps: int,
        num_envs: int,
        obs_dim: int,
        critic_obs_dim: int,
        action_dim: int,
        num_channels: int,
        device: torch.device | str = "cpu",
    ):
        s, n = num_steps, num_envs
        self.num_steps, self.num_envs, self.num_channels = s, n, num_channels
        self.device = torch.device(device)
        d = self.device
        self.obs = torch.zeros(s, n, obs_dim, device=d)
        self.critic_obs = torch.zeros(s, n, critic_obs_dim, device=d)
        self.actions = torch.zeros(s, n, action_dim, device=d)
        self.log_probs = torch.zeros(s, n, device=d)
        self.means = torch.zeros(s, n, action_dim, device=d)
        self.stds = torch.zeros(s, n, action_dim, device=d)
        self.values = torch.zeros(s, n, num_channels, device=d)
        self.rewards = torch.zeros(s, n, num_channels, device=d)
        self.dones = torch.zeros(s, n, dtype=torch.bool, device=d)
        self.advantages = torch.zeros(s, n, num_channels, device=d)  # standardised per channel
        self.returns = torch.zeros(s, n, num_channels, device=d)
        self.step = 0

    def add(self, obs, critic_obs, sample, rewards: torch.Tensor, dones: torch.Tensor) -> None:
        """Store one step; ``sample`` is an :class:`~contrack.train.networks.ActionSample`."""
        if self.step >= self.num_steps:
            raise RuntimeError("rollout storage is full; call clear() first")
        t = self.step
        self.obs[t] = obs
        self.critic_obs[t] = critic_obs
        self.actions[t] = sample.actions
        self.log_probs[t] = sample.log_prob
        self.means[t] = sample.mean
        self.stds[t] = sample.std
        self.values[t] = sample.values
        self.rewards[t] = rewards
        self.dones[t] = dones
        self.step += 1

    def clear(self) -> None:
        self.step = 0

    def compute_advantages(self, last_values: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
        """Per-channel GAE, returns, standardisation; returns the raw (unstandardised) advantages."""
        raw, self.returns = gae(self.rewards, self.values, self.dones, last_values, gamma, lam)
        self.advantages = standardize(raw)
        return raw

    def minibatches(
        self, mixed_advantages: torch.Tensor, num_minibatches: int, generator: torch.Generator, epochs: int = 1
    ) -> Iterator[dict[str, torch.Tensor]]:
        """``epochs`` epochs of shuffled minibatches over all ``S * N`` transitions (one permutation per epoch,
        drawn from the CPU ``generator`` when the epoch starts)."""
        total = self.num_steps * self.num_envs
        size = total // num_minibatches
        fields = {
            "obs": self.obs,
            "critic_obs": self.critic_obs,
            "actions": self.actions,
            "log_probs": self.log_probs,
            "means": self.means,
            "stds": self.stds,
            "values": self.values,
            "returns": self.returns,
            "advantages": mixed_advantages,
        }
        flat = [v.reshape(total, -1) for v in fields.values()]
        packed = torch.cat(flat, dim=1)
        columns: dict[str, slice | int] = {}  # (S, N, D) fields -> a slice of columns, (S, N) fields -> one column
        start = 0
        for name, v in zip(fields, flat):
            width = v.shape[1]
            columns[name] = slice(start, start + width) if fields[name].dim() == 3 else start
            start += width
        for _ in range(epochs):
            perm = torch.randperm(total, generator=generator).to(self.device)
            for i in range(num_minibatches):
                rows = packed.index_select(0, perm[i * size : (i + 1) * size])
                yield {k: rows[:, c] for k, c in columns.items()}
