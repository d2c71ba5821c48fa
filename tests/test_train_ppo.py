"""Per-channel GAE with a time-out bootstrap and a termination (hand-computed), mixing, PPO pieces."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from contrack.train.config import PPOConfig
from contrack.train.networks import ActorCritic
from contrack.train.normalizer import RunningNormalizer
from contrack.train.ppo import PPO, gaussian_kl
from contrack.train.rollout_storage import (
    RolloutStorage,
    bootstrap_timeouts,
    channel_rewards,
    gae,
    mix_advantages,
    standardize,
)

GAMMA, LAM = 0.9, 0.5


def test_channel_rewards():
    rg, rs, rp = np.array([1.0, 2.0]), np.array([0.5, 0.25]), np.array([-0.1, -0.2])
    np.testing.assert_allclose(channel_rewards(rg, rs, rp), [[0.9, 0.4], [1.8, 0.05]], rtol=1e-6)
    np.testing.assert_allclose(
        channel_rewards(rg, rs, rp, "three_channel"), [[1, 0.5, -0.1], [2, 0.25, -0.2]], rtol=1e-6
    )


def test_gae_hand_computed_with_termination_and_timeout():
    # S = 3 steps, N = 2 envs, C = 2 channels.
    # env 0: terminated at t = 1.   env 1: timed out at t = 0 (bootstrap + gamma * V(s_0)).
    rewards = torch.tensor(
        [
            [[1.0, 0.0], [1.0, 2.0]],
            [[2.0, 1.0], [0.0, 0.0]],
            [[3.0, 0.0], [1.0, 1.0]],
        ]
    )
    values = torch.tensor(
        [
            [[0.5, 0.0], [2.0, 1.0]],
            [[1.0, 0.5], [0.0, 0.0]],
            [[1.5, 0.0], [1.0, 2.0]],
        ]
    )
    terminated = torch.tensor([[False, False], [True, False], [False, False]])
    timeouts = torch.tensor([[False, True], [False, False], [False, False]])
    last_values = torch.tensor([[2.0, 1.0], [0.5, 0.0]])
    boot = torch.stack([bootstrap_timeouts(rewards[t], values[t], timeouts[t], GAMMA) for t in range(3)])
    assert boot[0, 1].tolist() == pytest.approx([1.0 + 0.9 * 2.0, 2.0 + 0.9 * 1.0])
    adv, ret = gae(boot, values, terminated | timeouts, last_values, GAMMA, LAM)

    # channel g, env 0: t2: 3 + .9*2 - 1.5 = 3.3; t1 (done): 2 - 1 = 1; t0: 1 + .9*1 - .5 = 1.4, + .45*1 = 1.85
    # channel s, env 0: t2: 0 + .9*1 - 0 = 0.9; t1 (done): 1 - .5 = 0.5; t0: 0 + .9*.5 - 0 = .45, + .45*.5 = 0.675
    # channel g, env 1: t2: 1 + .9*.5 - 1 = 0.45; t1: 0 + .9*1 - 0 = 0.9, + .45*.45 = 1.1025;
    #                   t0 (timeout): 2.8 - 2 = 0.8
    # channel s, env 1: t2: 1 + 0 - 2 = -1; t1: 0 + .9*2 - 0 = 1.8, + .45*(-1) = 1.35; t0 (timeout): 2.9 - 1 = 1.9
    expected = torch.tensor(
        [
            [[1.85, 0.675], [0.8, 1.9]],
            [[1.0, 0.5], [1.1025, 1.35]],
            [[3.3, 0.9], [0.45, -1.0]],
        ]
    )
    torch.testing.assert_close(adv, expected)
    torch.testing.assert_close(ret, expected + values)


def test_standardize_per_channel_and_mix():
    adv = torch.tensor([[[1.0, 10.0, 0.0]], [[3.0, 30.0, 2.0]], [[5.0, 20.0, 4.0]]])  # (S=3, N=1, C=3)
    z = standardize(adv)
    flat = z.reshape(-1, 3)
    torch.testing.assert_close(flat.mean(0), torch.zeros(3), atol=1e-6, rtol=0)
    torch.testing.assert_close(flat.std(0), torch.ones(3), atol=1e-6, rtol=0)
    g = (adv[..., 0] - 3.0) / 2.0
    s = (adv[..., 1] - 20.0) / 10.0
    p = (adv[..., 2] - 2.0) / 2.0
    torch.testing.assert_close(mix_advantages(z, 0.3), 0.3 * g + 0.7 * s, atol=1e-6, rtol=0)
    torch.testing.assert_close(mix_advantages(z, 0.3, "three_channel"), 0.3 * g + 0.7 * s + p, atol=1e-6, rtol=0)
    torch.testing.assert_close(mix_advantages(z, 1.0), g, atol=1e-6, rtol=0)


def test_gaussian_kl_matches_torch():
    mu0, s0 = torch.randn(5, 4), torch.rand(5, 4) + 0.2
    mu1, s1 = torch.randn(5, 4), torch.rand(5, 4) + 0.2
    ref = torch.distributions.kl_divergence(
        torch.distributions.Normal(mu0, s0), torch.distributions.Normal(mu1, s1)
    ).sum(-1)
    torch.testing.assert_close(gaussian_kl(mu0, s0, mu1, s1), ref)


def test_adaptive_lr_rule():
    policy = ActorCritic(3, 3, 2, actor_hidden=(8,), critic_hidden=(8,))
    ppo = PPO(policy, PPOConfig(), torch.Generator().manual_seed(0))
    assert ppo.learning_rate == 5e-4
    ppo._adapt_lr(0.03)  # > 2 x 0.01
    assert ppo.learning_rate == pytest.approx(5e-4 / 1.5)
    ppo._adapt_lr(0.01)  # within [0.005, 0.02]: unchanged
    assert ppo.learning_rate == pytest.approx(5e-4 / 1.5)
    ppo._adapt_lr(0.001)  # < 0.01 / 2
    assert ppo.learning_rate == pytest.approx(5e-4)
    for _ in range(40):
        ppo._adapt_lr(1.0)
    assert ppo.learning_rate == 1e-5
    for _ in range(40):
        ppo._adapt_lr(1e-4)
    assert ppo.learning_rate == 1e-2
    assert all(g["lr"] == 1e-2 for g in ppo.optimizer.param_groups)


def test_networks_shapes_tanh_mean_and_std():
    policy = ActorCritic(6, 7, 3, num_channels=2)
    assert [m.out_features for m in policy.actor if isinstance(m, torch.nn.Linear)] == [256, 256, 128, 3]
    assert [m.out_features for m in policy.critic_trunk if isinstance(m, torch.nn.Linear)] == [256, 256, 128]
    assert policy.value_heads.out_features == 2
    torch.testing.assert_close(policy.std.detach(), torch.ones(3))
    sample = policy.act(torch.randn(4, 6) * 100, torch.randn(4, 7), torch.Generator().manual_seed(0))
    assert sample.mean.abs().max() <= 1.0 and sample.values.shape == (4, 2)
    dist = torch.distributions.Normal(sample.mean, sample.std)
    torch.testing.assert_close(sample.log_prob, dist.log_prob(sample.actions).sum(-1))


def test_running_normalizer_matches_numpy():
    rng = np.random.default_rng(0)
    norm = RunningNormalizer(3, eps=0.01)
    batches = [rng.normal(2.0, 3.0, size=(n, 3)) for n in (5, 17, 1, 40)]
    for b in batches:
        norm.update(torch.as_tensor(b))
    allx = np.concatenate(batches)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0))
    np.testing.assert_allclose(norm.var.numpy(), allx.var(0))
    x = rng.normal(size=(2, 3))
    np.testing.assert_allclose(norm(torch.as_tensor(x)).numpy(), (x - allx.mean(0)) / (allx.std(0) + 0.01), rtol=1e-5)


# ---- recipe options (docs/training.md#ppo-settings) ------------------------------------------------------


def _filled_storage(policy: ActorCritic, steps: int = 4, envs: int = 8, seed: int = 0) -> RolloutStorage:
    """A rollout of ``policy`` on random observations with random rewards, advantages computed."""
    g = torch.Generator().manual_seed(seed)
    storage = RolloutStorage(steps, envs, 3, 3, policy.action_dim, 2)
    for _ in range(steps):
        obs = torch.randn(envs, 3, generator=g)
        sample = policy.act(obs, obs, g)
        storage.add(obs, obs, sample, torch.randn(envs, 2, generator=g), torch.zeros(envs, dtype=torch.bool))
    storage.compute_advantages(torch.zeros(envs, 2), 0.99, 0.95)
    return storage


def _ppo_run(**cfg) -> dict[str, float]:
    torch.manual_seed(0)
    policy = ActorCritic(3, 3, 5, actor_hidden=(8,), critic_hidden=(8,))
    storage = _filled_storage(policy)
    ppo = PPO(policy, PPOConfig(num_epochs=1, num_minibatches=2, **cfg), torch.Generator().manual_seed(1))
    return ppo.update(storage, 0.5)


def test_kl_reduction_mean_is_the_sum_over_the_action_dims():
    # minibatch 1: KL 0 for both (lr unchanged, the same step); minibatch 2: the same KL, summed or averaged
    total, mean = _ppo_run(kl_reduction="sum"), _ppo_run(kl_reduction="mean")
    assert total["kl"] > 0 and total["kl"] == pytest.approx(5 * mean["kl"], rel=1e-6)


def test_learning_rate_mean_is_the_mean_over_the_minibatch_steps():
    # minibatch 1: KL 0 (the rollout's own parameters), the rate stays 0.5; minibatch 2: KL > 2 x 1e-9, the
    # schedule divides it by 1.5 before that step. The update's last rate is 1/3, the steps' mean 5/12.
    adaptive = _ppo_run(learning_rate=0.5, desired_kl=1e-9)
    assert adaptive["learning_rate"] == pytest.approx(0.5 / 1.5)
    assert adaptive["learning_rate_mean"] == pytest.approx((0.5 + 0.5 / 1.5) / 2)
    fixed = _ppo_run(learning_rate=0.5, desired_kl=1e-9, schedule="fixed")
    assert fixed["learning_rate"] == fixed["learning_rate_mean"] == 0.5


def test_log_std_starts_at_the_init_std_and_steps_multiplicatively():
    policy = ActorCritic(3, 3, 4, init_std=0.5, std_type="log")
    torch.testing.assert_close(policy.std.detach(), torch.full((4,), float(np.log(0.5))))
    torch.testing.assert_close(policy.action_std().detach(), torch.full((4,), 0.5))
    with torch.no_grad():
        policy.std.add_(np.log(2.0))
    torch.testing.assert_close(policy.action_std().detach(), torch.full((4,), 1.0))


def test_init_output_scale_shrinks_the_first_policy_toward_zero():
    torch.manual_seed(0)
    ref = ActorCritic(3, 3, 4)
    torch.manual_seed(0)
    small = ActorCritic(3, 3, 4, init_output_scale=0.01)
    torch.testing.assert_close(small.actor[-1].weight, 0.01 * ref.actor[-1].weight)
    obs = torch.randn(16, 3)
    assert small.action_mean(obs).abs().max() < 0.02 * max(ref.action_mean(obs).abs().max().item(), 1.0)


def test_critic_learning_rate_stays_outside_the_schedule():
    policy = ActorCritic(3, 3, 2, actor_hidden=(8,), critic_hidden=(8,))
    ppo = PPO(policy, PPOConfig(critic_learning_rate=1e-3), torch.Generator().manual_seed(0))
    actor_group, critic_group = ppo.optimizer.param_groups
    n_critic = sum(1 for _ in policy.critic_trunk.parameters()) + sum(1 for _ in policy.value_heads.parameters())
    assert len(critic_group["params"]) == n_critic
    assert len(actor_group["params"]) + n_critic == len(list(policy.parameters()))
    for _ in range(40):
        ppo._adapt_lr(1.0)
    assert actor_group["lr"] == 1e-5 and critic_group["lr"] == 1e-3


def test_flat_adam_is_torch_adam_bit_for_bit():
    from contrack.train.flat_adam import FlatAdam

    def model_and_data():
        torch.manual_seed(3)
        return ActorCritic(5, 5, 2, actor_hidden=(8,), critic_hidden=(8,)), torch.randn(16, 5)

    def loss_of(m, x):
        return m.distribution(x).log_prob(torch.zeros(16, 2)).sum(-1).mean() + m.values(x).square().mean()

    ref, x = model_and_data()
    flat_model, _ = model_and_data()
    ref_opt = torch.optim.Adam(ref.parameters(), lr=1e-2)
    flat_opt = FlatAdam(flat_model.parameters(), lr=1e-2)
    for step in range(5):
        for m, opt in ((ref, ref_opt), (flat_model, flat_opt)):
            opt.zero_grad()
            loss_of(m, x).backward()
            torch.nn.utils.clip_grad_norm_(list(m.parameters()), 0.5)
            opt.step()
        if step == 2:  # the per-tensor layout: a torch Adam state loads into a FlatAdam and back
            sd = flat_opt.state_dict()
            torch_sd = ref_opt.state_dict()
            assert sd["state"].keys() == torch_sd["state"].keys()
            for i, s in torch_sd["state"].items():
                assert all(torch.equal(s[k], sd["state"][i][k]) for k in ("step", "exp_avg", "exp_avg_sq"))
            flat_opt.load_state_dict(torch_sd)
    for a, b in zip(ref.parameters(), flat_model.parameters()):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match="parameters"):
        flat_opt.load_state_dict({"state": {}, "param_groups": [{"params": [0]}]})
