"""The learner's torch threads: the choice rule on hand-made timings, and that the count never moves a number."""

from __future__ import annotations

import pytest
import torch

from contrack.experiments.dataset_runs import run_config
from contrack.train.config import PPOConfig, TrainConfig
from contrack.train.learner_threads import LearnerThreads
from contrack.train.networks import ActorCritic
from contrack.train.ppo import PPO
from contrack.train.rollout_storage import RolloutStorage


def test_fixed_count_is_always_used():
    threads = LearnerThreads(setting=3, cores=8)
    assert threads.fixed and not threads.probing()
    for _ in range(5):
        n = threads.next()
        assert n == 3
        threads.record(n, 1.0)
    assert threads.describe() == "3"


def test_one_core_machine_has_nothing_to_choose():
    threads = LearnerThreads(setting=0, cores=1)
    assert threads.candidates == [1] and threads.next() == 1


def test_auto_probes_each_count_twice_then_keeps_the_faster_and_looks_again():
    threads = LearnerThreads(setting=0, cores=2, reprobe_every=10)
    assert threads.needs_check()
    threads.checked(same_numbers=True)
    seconds = {2: 0.4, 1: 0.6}  # a quiet machine: two threads are faster
    order = []
    for _ in range(10):
        n = threads.next()
        order.append(n)
        threads.record(n, seconds[n])
    assert order == [2, 2, 2, 1, 1, 1, 2, 2, 2, 2]  # a warm-up and two timed updates per count
    assert threads.best() == 2
    # update 10: the one count that is not the best is timed again
    assert threads.next() == 1
    # the machine got busy: two threads now wait on each other; the re-probes move the choice to one thread
    seconds = {2: 2.5, 1: 0.55}
    for _ in range(25):  # updates 10..34: 20 and 30 are re-probes of two threads
        n = threads.next()
        threads.record(n, seconds[n])
    assert threads.best() == 1 and threads.next() == 1
    assert threads.describe().startswith("auto 2|1: 2 (")


def test_counts_that_change_the_numbers_leave_one_thread():
    threads = LearnerThreads(setting=0, cores=4)
    threads.checked(same_numbers=False)
    assert not threads.needs_check() and threads.candidates == [1]
    assert [threads.next() for _ in range(3)] == [1, 1, 1]
    assert "change the numbers" in threads.describe()


def test_bad_settings_are_refused():
    with pytest.raises(ValueError):
        LearnerThreads(setting=-1, cores=2)
    with pytest.raises(ValueError):
        LearnerThreads(setting=0, cores=0)


def _filled_storage(seed: int, policy: ActorCritic, envs: int = 64) -> RolloutStorage:
    """A rollout in the trainer's shapes (16 steps x ``envs``, two channels): random observations, the
    policy's own Gaussian actions, random values, returns and advantages."""
    g = torch.Generator().manual_seed(seed)
    s, obs, cobs = 16, policy.actor[0].in_features, policy.critic_trunk[0].in_features
    st = RolloutStorage(s, envs, obs, cobs, policy.actor[-1].out_features, 2)
    st.obs.copy_(torch.randn(s, envs, obs, generator=g))
    st.critic_obs.copy_(torch.randn(s, envs, cobs, generator=g))
    with torch.no_grad():
        dist = policy.distribution(st.obs)
        st.means.copy_(dist.mean)
        st.stds.copy_(dist.stddev)
        st.actions.copy_(dist.mean + dist.stddev * torch.randn(st.actions.shape, generator=g))
        st.log_probs.copy_(dist.log_prob(st.actions).sum(-1))
    st.values.copy_(torch.randn(s, envs, 2, generator=g))
    st.returns.copy_(torch.randn(s, envs, 2, generator=g))
    st.advantages.copy_(torch.randn(s, envs, 2, generator=g))
    return st


def _train(setting: int, obs: int, cobs: int, act: int) -> tuple[torch.Tensor, list[dict], LearnerThreads]:
    torch.manual_seed(0)
    policy = ActorCritic(obs, cobs, act, init_std=0.5)
    threads = LearnerThreads(setting, cores=2)
    ppo = PPO(policy, PPOConfig(), torch.Generator().manual_seed(0), threads=threads)
    stats = [ppo.update(_filled_storage(k, policy), 0.5) for k in range(4)]
    return torch.cat([p.detach().reshape(-1) for p in policy.parameters()]), stats, threads


@pytest.mark.parametrize("act", [19, 38])  # one hand, two hands
def test_robot_networks_give_the_same_updates_on_one_and_two_threads(act):
    obs, cobs = 228, 240  # the observation sizes of a one-hand clip's actor and critic
    one = _train(1, obs, cobs, act)
    two = _train(2, obs, cobs, act)
    auto = _train(0, obs, cobs, act)
    assert torch.isfinite(one[0]).all()
    assert torch.equal(one[0], two[0]) and one[1] == two[1]
    assert torch.equal(one[0], auto[0]) and one[1] == auto[1]
    assert auto[2].candidates == [2, 1] and auto[2].used[2] > 0 and auto[2].used[1] > 0


def test_a_shape_whose_numbers_move_with_threads_keeps_one_thread():
    policy = ActorCritic(40, 44, 6, init_std=0.5)
    ppo = PPO(policy, PPOConfig(), torch.Generator().manual_seed(0))
    storage = _filled_storage(0, policy)
    # MKL sums a 6-row product's inner dimension differently on two threads (seen with torch 2.13's MKL);
    # should a future MKL agree, the check passes and so does the thread choice below
    same = ppo.same_numbers(storage, 0.5, [2, 1])
    one = _train(1, 40, 44, 6)
    auto = _train(0, 40, 44, 6)
    assert torch.equal(one[0], auto[0]) and one[1] == auto[1]  # the timed choice never moves a number
    assert (auto[2].candidates == [1]) == (not same)


def test_batch_workers_give_their_thread_budget_to_the_learner():
    cfg = run_config(TrainConfig(), seed=3, threads=1)
    assert cfg.run.learner_threads == 1 and cfg.run.torch_threads == 1 and cfg.env.sim.nthread == 1
    assert TrainConfig().run.learner_threads == 0  # a single training: timed choice over the usable cores
