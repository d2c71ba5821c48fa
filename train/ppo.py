"""PPO update with a mixed multi-channel advantage and the adaptive-KL learning rate (docs/training.md#ppo-settings).

Per minibatch: the KL between the rollout-time Gaussian and the current one sets the learning rate
(``KL > 2 * desired`` -> ``lr / 1.5`` (floor 1e-5), ``KL < desired / 2`` -> ``lr * 1.5`` (cap 1e-2); the KL
summed over the action dimensions, or their mean with ``kl_reduction="mean"``), then one Adam step on

    loss = clipped surrogate(A_mix) + c_v * mean_heads(clipped value loss) - c_e * entropy

with a global gradient-norm clip. With ``critic_learning_rate > 0`` the critic (trunk and value heads) is
its own Adam parameter group with that fixed rate and the schedule moves the actor's only (the KL measures
the policy, so it need not slow the value fit). The rollout itself (acting, rewards, bootstrapping) is the
runner's.
"""

from __future__ import annotations

from typing import Any

import torch

from contrack.train.config import PPOConfig
from contrack.train.networks import ActorCritic
from contrack.train.rollout_storage import CHANNELS, RolloutStorage, mix_advantages


def gaussian_kl(mu0: torch.Tensor, std0: torch.Tensor, mu1: torch.Tensor, std1: torch.Tensor) -> torch.Tensor:
    """KL(N0 || N1) summed over the last dim, for diagonal Gaussians; shape (...)."""
    return (torch.log(std1 / std0) + (std0.square() + (mu0 - mu1).square()) / (2.0 * std1.square()) - 0.5).sum(-1)


class PPO:
    """The update step. ``policy`` is the :class:`ActorCritic`; ``generator`` draws minibatch orders."""

    def __init__(self, policy: ActorCritic, cfg: PPOConfig, generator: torch.Generator):
        self.policy = policy
        self.cfg = cfg
        self.generator = generator
        self.learning_rate = float(cfg.learning_rate)
        if cfg.critic_learning_rate > 0.0:
            critic: list[torch.nn.Parameter] = [*policy.critic_trunk.parameters(), *policy.value_heads.parameters()]
            ids = {id(p) for p in critic}
            actor = [p for p in policy.parameters() if id(p) not in ids]
            groups: list[dict[str, Any]] = [
                {"params": actor},
                {"params": critic, "lr": float(cfg.critic_learning_rate)},
            ]
            self.optimizer = torch.optim.Adam(groups, lr=self.learning_rate)
        else:
            self.optimizer = torch.optim.Adam(policy.parameters(), lr=self.learning_rate)

    def _set_lr(self, lr: float) -> None:
        """The scheduled learning rate: every parameter's, or the actor's when the critic has its own."""
        self.learning_rate = lr
        self.optimizer.param_groups[0]["lr"] = lr
        if self.cfg.critic_learning_rate <= 0.0:
            for group in self.optimizer.param_groups[1:]:
                group["lr"] = lr

    def _adapt_lr(self, kl: float) -> None:
        c = self.cfg
        if kl > 2.0 * c.desired_kl:
            self._set_lr(max(c.lr_min, self.learning_rate / c.lr_factor))
        elif 0.0 < kl < 0.5 * c.desired_kl:
            self._set_lr(min(c.lr_max, self.learning_rate * c.lr_factor))

    def update(self, storage: RolloutStorage, w_task: float) -> dict[str, float]:
        """Run the epochs over ``storage`` (advantages already computed); return mean diagnostics."""
        c = self.cfg
        mixed = mix_advantages(storage.advantages, w_task, c.advantage_mode)
        sums = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "kl": 0.0, "clip_frac": 0.0}
        n = 0
        for _ in range(c.num_epochs):
            for mb in storage.minibatches(mixed, c.num_minibatches, self.generator):
                dist = self.policy.distribution(mb["obs"])
                log_prob = dist.log_prob(mb["actions"]).sum(-1)
                entropy = dist.entropy().sum(-1).mean()
                values = self.policy.values(mb["critic_obs"])

                with torch.no_grad():
                    kl = gaussian_kl(mb["means"], mb["stds"], dist.mean, dist.stddev).mean().item()
                    if c.kl_reduction == "mean":
                        kl /= dist.mean.shape[-1]
                if c.schedule == "adaptive":
                    self._adapt_lr(kl)

                ratio = torch.exp(log_prob - mb["log_probs"])
                adv = mb["advantages"]
                surrogate = torch.max(-adv * ratio, -adv * ratio.clamp(1.0 - c.clip_param, 1.0 + c.clip_param)).mean()

                returns = mb["returns"]
                if c.clipped_value_loss:
                    clipped = mb["values"] + (values - mb["values"]).clamp(-c.clip_param, c.clip_param)
                    value_loss = torch.max((values - returns).square(), (clipped - returns).square()).mean()
                else:
                    value_loss = (values - returns).square().mean()

                loss = surrogate + c.value_loss_coef * value_loss - c.entropy_coef * entropy
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.policy.parameters(), c.max_grad_norm)
                self.optimizer.step()

                sums["policy_loss"] += surrogate.item()
                sums["value_loss"] += value_loss.item()
                sums["entropy"] += entropy.item()
                sums["kl"] += kl
                sums["clip_frac"] += ((ratio - 1.0).abs() > c.clip_param).float().mean().item()
                n += 1
        stats = {k: v / max(n, 1) for k, v in sums.items()}
        stats["learning_rate"] = self.learning_rate
        stats["action_std"] = float(self.policy.action_std().mean().item())
        for i, name in enumerate(CHANNELS[c.advantage_mode]):
            stats[f"explained_var_{name}"] = explained_variance(storage.values[..., i], storage.returns[..., i])
        return stats

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "learning_rate": self.learning_rate}

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        self._set_lr(float(state["learning_rate"]))


def explained_variance(values: torch.Tensor, returns: torch.Tensor) -> float:
    """1 - Var(returns - values) / Var(returns) (nan when the returns are constant)."""
    var = returns.var().item()
    return float("nan") if var == 0 else float(1.0 - (returns - values).var().item() / var)


__all__ = ["PPO", "gaussian_kl", "explained_variance"]
