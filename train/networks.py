"""Actor and two-head critic (docs/training.md#networks).

* Actor: MLP [256, 256, 128] with ELU, a linear output of ``action_dim``, **tanh on the mean**; a
  state-independent learnable per-dimension standard deviation (the std itself, init 1.0; or its log with
  ``std_type="log"``). Actions are
  sampled from N(tanh(mu), std) and the env clips them to [-1, 1]; the log-probability uses the unclipped
  sample; the deterministic policy is tanh(mu).
* Critic: one shared ELU trunk [256, 256, 128] and one linear value head per reward channel (two for the
  release's (rg + rp, rs + rp), three for the paper's (rg, rs, rp)).
* Observation normalisers for actor and critic inputs live in the module (buffers), so a saved policy
  carries them. The algorithm normalises once when acting and stores normalised observations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from contrack.train.config import TrainConfig
from contrack.train.normalizer import RunningNormalizer
from contrack.train.rollout_storage import CHANNELS


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int | None = None) -> nn.Sequential:
    """``Linear -> ELU`` per hidden size, then an optional linear output layer."""
    layers: list[nn.Module] = []
    last = in_dim
    for h in hidden:
        layers += [nn.Linear(last, int(h)), nn.ELU()]
        last = int(h)
    if out_dim is not None:
        layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


@dataclass
class ActionSample:
    """What :meth:`ActorCritic.act` returns for a batch of n observations."""

    actions: torch.Tensor  # (n, A) sampled, unclipped
    log_prob: torch.Tensor  # (n,)
    mean: torch.Tensor  # (n, A) tanh(mu)
    std: torch.Tensor  # (n, A)
    values: torch.Tensor  # (n, C)


class ActorCritic(nn.Module):
    """Gaussian actor with a tanh mean and a shared-trunk multi-head critic.

    Args:
        obs_dim, critic_obs_dim, action_dim: sizes from the env.
        num_channels: value heads (reward channels).
        actor_hidden, critic_hidden: hidden sizes.
        init_std: initial per-dimension std; ``min_std``: numerical floor when it is used.
        std_type: ``"scalar"``, the parameter is the std (release), or ``"log"``, its logarithm.
        init_output_scale: factor on the actor output layer's initial weights and bias (1 = PyTorch's init).
        obs_normalization, normalizer_eps: observation normalisers.
    """

    def __init__(
        self,
        obs_dim: int,
        critic_obs_dim: int,
        action_dim: int,
        num_channels: int = 2,
        actor_hidden: Sequence[int] = (256, 256, 128),
        critic_hidden: Sequence[int] = (256, 256, 128),
        init_std: float = 1.0,
        min_std: float = 1e-6,
        std_type: str = "scalar",
        init_output_scale: float = 1.0,
        obs_normalization: bool = True,
        normalizer_eps: float = 0.01,
    ):
        super().__init__()
        self.action_dim = action_dim
        self.num_channels = num_channels
        self.min_std = float(min_std)
        self.actor = mlp(obs_dim, actor_hidden, action_dim)
        if init_output_scale != 1.0:
            with torch.no_grad():
                out = self.actor[-1]
                assert isinstance(out, nn.Linear)
                out.weight.mul_(init_output_scale)
                out.bias.mul_(init_output_scale)
        if std_type not in ("scalar", "log"):
            raise ValueError(f"unknown std_type {std_type!r} (expected scalar or log)")
        self.log_std = std_type == "log"
        first = math.log(init_std) if self.log_std else float(init_std)
        self.std = nn.Parameter(torch.full((action_dim,), first))
        self.critic_trunk = mlp(critic_obs_dim, critic_hidden)
        self.value_heads = nn.Linear(int(critic_hidden[-1]) if critic_hidden else critic_obs_dim, num_channels)
        self.obs_normalizer = RunningNormalizer(obs_dim, normalizer_eps, obs_normalization)
        self.critic_obs_normalizer = RunningNormalizer(critic_obs_dim, normalizer_eps, obs_normalization)

    # ---- pieces on normalised inputs ----
    def action_mean(self, obs_n: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.actor(obs_n))

    def action_std(self) -> torch.Tensor:
        return (self.std.exp() if self.log_std else self.std).clamp_min(self.min_std)

    def values(self, critic_obs_n: torch.Tensor) -> torch.Tensor:
        """(n, C) channel values."""
        return self.value_heads(self.critic_trunk(critic_obs_n))

    def distribution(self, obs_n: torch.Tensor) -> torch.distributions.Normal:
        mean = self.action_mean(obs_n)
        return torch.distributions.Normal(mean, self.action_std().expand_as(mean), validate_args=False)

    @torch.no_grad()
    def act(self, obs_n: torch.Tensor, critic_obs_n: torch.Tensor, generator: torch.Generator) -> ActionSample:
        """Sample actions for normalised observations (no gradients); ``generator`` is on the module's device."""
        mean = self.action_mean(obs_n)
        std = self.action_std().expand_as(mean)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        actions = mean + std * noise
        dist = torch.distributions.Normal(mean, std, validate_args=False)
        return ActionSample(actions, dist.log_prob(actions).sum(-1), mean, std, self.values(critic_obs_n))

    # ---- deterministic policy on raw observations ----
    @torch.no_grad()
    def act_inference(self, obs: torch.Tensor) -> torch.Tensor:
        """tanh(mu) of raw (unnormalised) observations."""
        return self.action_mean(self.obs_normalizer(obs))

    def policy_fn(self):
        """A numpy ``obs (n, obs_dim) -> action (n, A)`` callable: the deterministic policy (on the module's
        device: one copy there and one back per call)."""
        device = self.std.device

        def fn(obs: np.ndarray) -> np.ndarray:
            x = torch.as_tensor(np.asarray(obs, dtype=np.float32)).to(device)
            squeeze = x.ndim == 1
            out = self.act_inference(x[None] if squeeze else x).cpu().numpy()
            return out[0] if squeeze else out

        return fn


def build_policy(cfg: TrainConfig, obs_dim: int, critic_obs_dim: int, action_dim: int) -> ActorCritic:
    """The actor-critic of a training configuration (one critic head per advantage channel)."""
    p = cfg.ppo
    return ActorCritic(
        obs_dim,
        critic_obs_dim,
        action_dim,
        num_channels=len(CHANNELS[p.advantage_mode]),
        actor_hidden=p.actor_hidden,
        critic_hidden=p.critic_hidden,
        init_std=p.init_std,
        min_std=p.min_std,
        std_type=p.std_type,
        init_output_scale=p.init_output_scale,
        obs_normalization=p.obs_normalization,
        normalizer_eps=p.normalizer_eps,
    )
