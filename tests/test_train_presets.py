"""Baseline presets of the trainer: ManipTrans-like (fixed weights) and DexMachina-like (decaying guidance)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from contrack.core.errors import UserError
from contrack.datasets.clip import write_clip
from contrack.datasets.toy import make_toy_clip
from contrack.train.config import GuidanceConfig, TrainConfig, preset_config, with_overrides
from contrack.train.rollout_storage import channel_rewards, mix_advantages
from contrack.train.runner import GuidanceGainDecay, Trainer
from contrack.train.variants import method_name


def test_presets_and_explicit_flags():
    cfg = preset_config({("run", "preset"): "maniptrans"})
    assert (cfg.ppo.advantage_mode, cfg.dual.mode, cfg.reset.reset_mode) == ("single", "fixed", "uniform")
    assert method_name(cfg) == "maniptrans"
    cfg = preset_config({("run", "preset"): "dexmachina", ("guidance", "gain_init"): 100.0})
    assert cfg.guidance.gain_init == 100.0 and cfg.reset.reset_mode == "start"  # the explicit flag wins
    assert method_name(preset_config({})) == "contrack"
    with pytest.raises(UserError, match="unknown preset"):
        preset_config({("run", "preset"): "nope"})


def test_single_channel_is_the_fixed_weight_sum():
    rg, rs, rp = np.array([1.0, 2.0]), np.array([0.5, 0.25]), np.array([-0.1, -0.2])
    r = channel_rewards(rg, rs, rp, "single")
    np.testing.assert_allclose(r[:, 0], rg + rs + rp, rtol=1e-6)
    adv = torch.tensor([[0.3], [-0.7]])
    np.testing.assert_allclose(mix_advantages(adv, 0.1, "single").numpy(), [0.3, -0.7])  # w has no effect


def test_guidance_schedule():
    g = GuidanceGainDecay(
        GuidanceConfig(
            gain_init=400.0,
            decay=0.5,
            check_every=2,
            wait_updates=2,
            progress_threshold=0.8,
            min_gain=60.0,
            zero_fraction=0.25,
        ),
        total_updates=20,
    )
    gains = [g.step(u, p) for u, p in enumerate([0.9, 0.9, 0.9, 0.5, 0.95, 0.95, 0.95, 0.9, 0.9, 0.9], start=1)]
    # decays at updates 2 and 6 and 8 (window mean >= 0.8 on a check); 4 is blocked by the 0.5 in its window
    assert gains[:8] == [400.0, 200.0, 200.0, 200.0, 200.0, 100.0, 100.0, 0.0]  # 100 * 0.5 = 50 < 60 snaps to 0
    g = GuidanceGainDecay(GuidanceConfig(gain_init=400.0, zero_fraction=0.25), total_updates=8)
    assert [g.step(u, 0.0) for u in range(1, 9)][-3:] == [0.0, 0.0, 0.0]  # the last 25 % without guidance


def test_dexmachina_preset_trains_with_guidance_on_the_mujoco_env(tmp_path):
    clip = write_clip(make_toy_clip(seconds=1.0), tmp_path / "toy.h5")
    cfg = preset_config({("run", "preset"): "dexmachina"})
    cfg = with_overrides(
        cfg,
        {
            ("env", "num_envs"): 4,
            ("ppo", "steps_per_env"): 4,
            ("ppo", "num_epochs"): 1,
            ("ppo", "num_minibatches"): 1,
            ("run", "updates"): 2,
            ("run", "progress_bar"): False,
            ("run", "plots"): False,
        },
    )
    trainer = Trainer(str(clip), cfg, None)
    assert float(trainer.env._vgain.max()) == 400.0  # the training env got the virtual-object gain
    rows = trainer.train()
    assert [r["guidance_gain"] for r in rows] == [400.0, 400.0]
    evaluation = trainer.evaluate()
    assert evaluation["method"] == "dexmachina"
    assert float(trainer._eval_env._vgain.max()) == 0.0  # evaluation without guidance


def test_guidance_needs_an_env_with_virtual_objects():
    cfg = with_overrides(
        TrainConfig(),
        {
            ("env", "kind"): "toy",
            ("guidance", "gain_init"): 10.0,
            ("env", "num_envs"): 2,
            ("ppo", "num_minibatches"): 1,
        },
    )
    with pytest.raises(UserError, match="virtual object"):
        Trainer("toy", cfg, None)
