"""The trainer's env factory: contact ablations zero exactly their reward term; the MuJoCo env drives the trainer."""

from __future__ import annotations

import numpy as np
import pytest

from contrack.train.config import TrainConfig, TrainEnvConfig, with_overrides
from contrack.train.envs import make_env


def _contact_terms(env) -> dict[str, float]:
    sums = {"contact_reward": 0.0, "contact_distance_reward": 0.0}
    for _ in range(5):
        res = env.step(np.zeros((env.num_envs, env.action_dim)))
        for k in sums:
            sums[k] += float(np.abs(res.terms[k]).sum())
    return sums


def test_toy_contact_ablations():
    toy = TrainEnvConfig(kind="toy")
    full = _contact_terms(make_env("toy", toy, 2, 0))
    assert full["contact_reward"] > 0 and full["contact_distance_reward"] > 0
    no_c = _contact_terms(make_env("toy", with_overrides(toy, {("rewards", "contact_reward"): 0.0}), 2, 0))
    assert no_c["contact_reward"] == 0 and no_c["contact_distance_reward"] == full["contact_distance_reward"]
    no_d = _contact_terms(make_env("toy", with_overrides(toy, {("rewards", "contact_distance_reward"): 0.0}), 2, 0))
    assert no_d["contact_distance_reward"] == 0 and no_d["contact_reward"] == full["contact_reward"]


@pytest.fixture(scope="module")
def cuboid(release_clips):
    clips = [c for c in release_clips if "Cuboid_01" in c.name]
    if not clips:
        pytest.skip("dexterhand-Cuboid_01 not available")
    return str(clips[0])


def test_mujoco_contact_ablations_and_curriculum(cuboid):
    full = make_env(cuboid, TrainEnvConfig(), 2, 0)
    assert full.config.termination.curriculum and full.config.rewards.contact_reward == 100.0
    sums = _contact_terms(full)
    assert sums["contact_reward"] > 0
    ablated = with_overrides(
        TrainEnvConfig(), {("rewards", "contact_reward"): 0.0, ("rewards", "contact_distance_reward"): 0.0}
    )
    env = make_env(cuboid, ablated, 2, 0)
    assert env.config.rewards.contact_reward == 0.0 and env.config.rewards.contact_distance_reward == 0.0
    assert env.config.rewards.tracking_obj_pos == full.config.rewards.tracking_obj_pos
    assert _contact_terms(env) == {"contact_reward": 0.0, "contact_distance_reward": 0.0}
    ev = make_env(cuboid, TrainEnvConfig(), 1, 0, evaluation=True)
    assert not ev.config.termination.curriculum and ev.thresholds == (0.10, 1.00)


@pytest.mark.slow
def test_mujoco_trainer_smoke_and_exact_resume(cuboid, tmp_path):
    """Two updates on the real env, checkpoint, one more: equal to three uninterrupted updates."""
    from contrack.train.runner import Trainer

    cfg = with_overrides(
        TrainConfig(),
        {
            ("env", "num_envs"): 8,
            ("ppo", "actor_hidden"): (32, 32),
            ("ppo", "critic_hidden"): (32, 32),
            ("ppo", "steps_per_env"): 8,
            ("run", "updates"): 3,
            ("run", "checkpoint_every"): 2,
            ("run", "plots"): False,
        },
    )
    a = Trainer(cuboid, cfg, tmp_path / "a")
    rows = a.train()
    assert rows[-1]["env_steps"] == 3 * 8 * 8
    b = Trainer(cuboid, cfg, tmp_path / "b")
    b.train(updates=2)
    b = Trainer.resume(tmp_path / "b")
    b.train()
    sa, sb = a.state_dict(), b.state_dict()
    for k in sa["policy"]:
        assert (sa["policy"][k] == sb["policy"][k]).all(), k
    np.testing.assert_array_equal(sa["episodes"]["env_states"], sb["episodes"]["env_states"])
    np.testing.assert_array_equal(sa["library"]["states"], sb["library"]["states"])
    assert sa["dual"] == sb["dual"]
