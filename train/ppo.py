"""PPO update with a mixed multi-channel advantage and the adaptive-KL learning rate (docs/training.md#ppo-settings).

Per minibatch: the KL between the rollout-time Gaussian and the current one sets the learning rate
(``KL > 2 * desired`` -> ``lr / 1.5`` (floor 1e-5), ``KL < desired / 2`` -> ``lr * 1.5`` (cap 1e-2); the KL
summed over the action dimensions, or their mean with ``kl_reduction="mean"``), then one Adam step on

    loss = clipped surrogate(A_mix) + c_v * mean_heads(clipped value loss) - c_e * entropy

with a global gradient-norm clip. With ``critic_learning_rate > 0`` the critic (trunk and value heads) is
its own Adam parameter group with that fixed rate and the schedule moves the actor's only. The rollout
itself (acting, rewards, bootstrapping) is the runner's.
"""

from __future__ import annotations

import time
from typing import Any

import torch

from contrack.train.config import PPOConfig
from contrack.train.flat_adam import FlatAdam
from contrack.train.learner_threads import LearnerThreads
from contrack.train.networks import ActorCritic
from contrack.train.rollout_storage import CHANNELS, RolloutStorage, mix_advantages


def gaussian_kl(mu0: torch.Tensor, std0: torch.Tensor, mu1: torch.Tensor, std1: torch.Tensor) -> torch.Tensor:
    """KL(N0 || N1) summed over the last dim, for diagonal Gaussians; shape (...)."""
    return (torch.log(std1 / std0) + (std0.square() + (mu0 - mu1).square()) / (2.0 * std1.square()) - 0.5).sum(-1)


class PPO:
    """The update step. ``policy`` is the :class:`ActorCritic`, already on its device (its parameters become
    views of the optimiser's flat buffer); ``generator`` (CPU) draws minibatch orders; ``threads`` chooses
    the torch threads of the epochs (None: leave the process's setting, e.g. on a GPU)."""

    def __init__(
        self, policy: ActorCritic, cfg: PPOConfig, generator: torch.Generator, threads: LearnerThreads | None = None
    ):
        self.policy = policy
        self.threads = threads
        self.cfg = cfg
        self.generator = generator
        self.learning_rate = float(cfg.learning_rate)
        self._params = list(policy.parameters())
        self.optimizer: FlatAdam | torch.optim.Adam
        if cfg.critic_learning_rate > 0.0:  # two parameter groups: the critic's rate stays fixed
            critic: list[torch.nn.Parameter] = [*policy.critic_trunk.parameters(), *policy.value_heads.parameters()]
            ids = {id(p) for p in critic}
            actor = [p for p in self._params if id(p) not in ids]
            groups: list[dict[str, Any]] = [
                {"params": actor},
                {"params": critic, "lr": float(cfg.critic_learning_rate)},
            ]
            self.optimizer = torch.optim.Adam(groups, lr=self.learning_rate)
        else:
            # Adam over one flat buffer: the per-element arithmetic of Adam over the tensors, few kernel calls
            self.optimizer = FlatAdam(self._params, lr=self.learning_rate)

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
        """Run the epochs over ``storage`` (advantages already computed); return mean diagnostics.

        The one host synchronisation per minibatch is the KL the learning rate adapts to; the loss
        diagnostics stay on the device and are read once at the end (the same float32 values, summed in
        the same order as reading each one).
        """
        outer = torch.get_num_threads()
        if self.threads is not None and self.threads.needs_check():
            self.threads.checked(self.same_numbers(storage, w_task, self.threads.candidates))
        n = self.threads.next() if self.threads is not None else outer
        if n != outer:
            torch.set_num_threads(n)
        try:
            t0 = time.perf_counter()
            kls, diagnostics, rates = self._epochs(storage, w_task)
            if self.threads is not None:
                self.threads.record(n, time.perf_counter() - t0)
        finally:
            torch.set_num_threads(outer)
        return self._stats(storage, kls, diagnostics, rates)

    def _epochs(self, storage: RolloutStorage, w_task: float) -> tuple[list[float], list[torch.Tensor], list[float]]:
        """The minibatch steps; per step the KL, the stacked loss diagnostics and the learning rate it used
        (the adaptive schedule moves the rate every minibatch, so the update's last rate, ``learning_rate``,
        can sit at the floor while most steps ran far above it: docs/training.md#budget)."""
        c = self.cfg
        mixed = mix_advantages(storage.advantages, w_task, c.advantage_mode)
        kls: list[float] = []
        rates: list[float] = []
        diagnostics: list[torch.Tensor] = []  # per minibatch: policy loss, value loss, entropy, clip fraction
        for mb in storage.minibatches(mixed, c.num_minibatches, self.generator, c.num_epochs):
            loss, (surrogate, value_loss, entropy, ratio), kl = self._loss(mb)
            if c.schedule == "adaptive":
                self._adapt_lr(kl)
            self.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self._params, c.max_grad_norm, foreach=True)
            self.optimizer.step()
            rates.append(self.learning_rate)

            with torch.no_grad():
                clip_frac = ((ratio - 1.0).abs() > c.clip_param).float().mean()
                diagnostics.append(torch.stack([surrogate, value_loss, entropy, clip_frac]))
            kls.append(kl)
        return kls, diagnostics, rates

    def _loss(self, mb: dict[str, torch.Tensor]) -> tuple[torch.Tensor, tuple[torch.Tensor, ...], float]:
        """One minibatch's loss, its parts (surrogate, value loss, entropy, ratio) and the KL (host float)."""
        c = self.cfg
        dist = self.policy.distribution(mb["obs"])
        log_prob = dist.log_prob(mb["actions"]).sum(-1)
        entropy = dist.entropy().sum(-1).mean()
        values = self.policy.values(mb["critic_obs"])

        with torch.no_grad():
            kl = gaussian_kl(mb["means"], mb["stds"], dist.mean, dist.stddev).mean().item()
            if c.kl_reduction == "mean":
                kl /= dist.mean.shape[-1]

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
        return loss, (surrogate, value_loss, entropy, ratio), kl

    def same_numbers(self, storage: RolloutStorage, w_task: float, counts: list[int]) -> bool:
        """Whether one minibatch of ``storage`` gives the same gradients and clipped gradient norm, bit for
        bit, on each of ``counts`` torch threads (the math library may split a product's sum differently at
        another thread count for some shapes). Changes no parameter, learning rate or generator."""
        c = self.cfg
        mixed = mix_advantages(storage.advantages, w_task, c.advantage_mode)
        mb = next(storage.minibatches(mixed, c.num_minibatches, torch.Generator().manual_seed(0), 1))
        results: list[list[torch.Tensor]] = []
        outer = torch.get_num_threads()
        try:
            for n in counts:
                torch.set_num_threads(n)
                loss = self._loss(mb)[0]
                self.optimizer.zero_grad()
                loss.backward()
                norm = torch.nn.utils.clip_grad_norm_(self._params, c.max_grad_norm, foreach=True)
                results.append([norm, *(p.grad.clone() for p in self._params if p.grad is not None)])
        finally:
            torch.set_num_threads(outer)
            self.optimizer.zero_grad()
        first = results[0]
        return all(len(r) == len(first) and all(map(torch.equal, first, r)) for r in results[1:])

    def _stats(
        self, storage: RolloutStorage, kls: list[float], diagnostics: list[torch.Tensor], rates: list[float]
    ) -> dict[str, float]:
        """Mean diagnostics over the minibatch steps, the last and the mean learning rate, the action std,
        explained variances."""
        c = self.cfg
        sums = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "kl": 0.0, "clip_frac": 0.0}
        rows = torch.stack(diagnostics).tolist() if diagnostics else []
        for (p_loss, v_loss, ent, frac), kl in zip(rows, kls):
            sums["policy_loss"] += p_loss
            sums["value_loss"] += v_loss
            sums["entropy"] += ent
            sums["kl"] += kl
            sums["clip_frac"] += frac
        n = len(kls)
        stats = {k: v / max(n, 1) for k, v in sums.items()}
        stats["learning_rate"] = self.learning_rate
        stats["learning_rate_mean"] = sum(rates) / len(rates) if rates else self.learning_rate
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
