"""One configuration tree per command (core/config_tree.py): ``--set PATH=VALUE`` reaches every leaf, typed
one-line errors, a strict JSON form; the train config holds the env config (the compact actor, the reward
table) and a run restores it on ``--resume``; old run folders are refused in one line."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import torch
from _cli_checks import one_line_error

from contrack.cli.main import main
from contrack.core import config_tree
from contrack.core.errors import UserError
from contrack.datasets.clip import write_clip
from contrack.datasets.toy import make_toy_clip
from contrack.train.checkpointing import checkpoint_path, load_checkpoint
from contrack.train.config import (
    FLAGS,
    TrainConfig,
    add_config_arguments,
    config_from_dict,
    config_to_dict,
    flag_of,
    given_overrides,
    with_overrides,
)
from contrack.train.runner import Trainer

SMALL = [
    "--envs",
    "4",
    "--steps-per-env",
    "4",
    "--num-epochs",
    "1",
    "--num-minibatches",
    "1",
    "--actor-hidden",
    "16",
    "--critic-hidden",
    "16",
    "--no-plots",
    "--no-progress-bar",
    "--seed",
    "2",
]


def _parse(argv: list[str]) -> dict:
    parser = argparse.ArgumentParser()
    add_config_arguments(parser, TrainConfig)
    return given_overrides(parser.parse_args(argv))


def _text(value) -> str:
    return ",".join(map(str, value)) if isinstance(value, tuple) else str(value)


def test_set_reaches_every_leaf_of_the_train_config():
    default = TrainConfig()
    leaves = list(config_tree.leaves(TrainConfig))
    assert len(leaves) > 120 and any(p[:2] == ("env", "rewards") for p, _, _ in leaves)
    for path, _, _ in leaves:
        value = config_tree.get(default, path)
        assert _parse(["--set", f"{config_tree.dotted(path)}={_text(value)}"]) == {path: value}, path


def test_set_values_and_flags_land_on_their_paths():
    got = _parse(
        [
            "--set",
            "env.rewards.contact_reward=0.5",
            "--set",
            "ppo.learning_rate=3e-4",
            "--actor",
            "compact",
            "--set",
            "env.obs.delay_steps=0,2",
            "--set",
            "env.rewards.sigma.tracking_arm=0.3",
            "--no-curriculum",
            "--no-contact-distance-reward",
            "--set",
            "ppo.actor_hidden=64,32",
            "--env-threads",
            "2",
        ]
    )
    assert got == {
        ("env", "rewards", "contact_reward"): 0.5,
        ("ppo", "learning_rate"): 3e-4,
        ("env", "obs", "actor"): "compact",
        ("env", "obs", "delay_steps"): (0, 2),
        ("env", "rewards", "sigma", "tracking_arm"): 0.3,
        ("env", "termination", "curriculum"): False,
        ("env", "rewards", "contact_distance_reward"): 0.0,
        ("ppo", "actor_hidden"): (64, 32),
        ("env", "sim", "nthread"): 2,
    }
    cfg = with_overrides(TrainConfig(), got).validate()
    assert config_from_dict(TrainConfig, json.loads(json.dumps(config_to_dict(cfg)))) == cfg
    env = cfg.env.env_config(8, 3)
    assert (env.num_envs, env.seed, env.rewards.sigma.tracking_arm, env.obs.delay_steps) == (8, 3, 0.3, (0, 2))
    assert flag_of(("env", "num_envs")) == "--envs" and flag_of(("env", "obs", "actor")) == "--actor"
    assert flag_of(("env", "rewards", "contact_reward")) == "--set env.rewards.contact_reward"
    index = config_tree.leaf_index(TrainConfig)
    assert all(config_tree.dotted(p) in index for p in FLAGS) and len(FLAGS) > 60


@pytest.mark.parametrize(
    "item, message",
    [
        ("ppo.learning_rate=nan", "--set ppo.learning_rate=nan: not a valid float ('nan' is not a finite number)"),
        ("ppo.learning_rate=-inf", "--set ppo.learning_rate=-inf: not a valid float ('-inf' is not a finite number)"),
        ("env.num_envs=1.5", "--set env.num_envs=1.5: not a valid int ('1.5' is not an integer)"),
        ("run.plots=maybe", "--set run.plots=maybe: not a valid bool (expected true or false)"),
        ("env.obs.actor=half", "--set env.obs.actor=half: not a valid choice (expected one of full, compact)"),
        ("env.obs.delay_steps=1", "--set env.obs.delay_steps=1: not a valid tuple (expected 2 comma-separated values"),
        (
            "env.rewards.contact_rewrd=0",
            "--set env.rewards.contact_rewrd: unknown setting (did you mean env.rewards.contact_reward",
        ),
        ("lr=1", "--set lr: unknown setting (settings start with one of dual, env, guidance, ppo, reset, run)"),
        ("ppo.learning_rate", "--set ppo.learning_rate: expected PATH=VALUE"),
    ],
)
def test_bad_settings_are_one_line_naming_path_and_type(item, message):
    with pytest.raises(UserError) as err:
        _parse(["--set", item])
    assert message in str(err.value) and "\n" not in str(err.value)


def test_conflicts_and_refused_values():
    with pytest.raises(UserError, match=r"--set env.num_envs: also given as --envs \(give it once\)"):
        _parse(["--envs", "4", "--set", "env.num_envs=8"])
    with pytest.raises(UserError, match="given twice with different values"):
        _parse(["--set", "ppo.gamma=0.9", "--set", "ppo.gamma=0.8"])
    with pytest.raises(UserError, match=r"env.rewards: sigma.tracking_arm must be > 0 \(got -1.0\)"):
        with_overrides(TrainConfig(), _parse(["--set", "env.rewards.sigma.tracking_arm=-1"]))
    with pytest.raises(UserError, match=r"env.obs.delay_steps: 3,1 \(expected 0 <= first <= second\)"):
        with_overrides(TrainConfig(), _parse(["--set", "env.obs.delay_steps=3,1"])).validate()


def test_recorded_config_is_read_strictly():
    good = config_to_dict(TrainConfig())
    old = json.loads(json.dumps(good))
    old["env"] = {
        "kind": "mujoco",
        "num_envs": 64,
        "contact_reward": True,
        "contact_distance_reward": True,
        "curriculum": True,
        "env_threads": 0,
        "toy_frames": 90,
    }  # a run from before the env was recorded
    cases = [
        (
            old,
            "env: missing scene, sim, rewards, termination, obs, virtual_object; unknown contact_distance_reward, "
            "contact_reward, curriculum, env_threads (written by another version of contrack",
        )
    ]
    bad = json.loads(json.dumps(good))
    bad["run"]["colour"] = "blue"
    cases.append((bad, "run: unknown key(s) colour (expected updates, max_minutes"))
    bad = json.loads(json.dumps(good))
    bad["env"]["rewards"]["contact_reward"] = "high"
    cases.append((bad, "env.rewards.contact_reward: a str 'high' (expected a finite number)"))
    bad = json.loads(json.dumps(good))
    bad["ppo"]["gamma"] = float("nan")
    cases.append((bad, "ppo.gamma: a float nan (expected a finite number)"))
    bad = json.loads(json.dumps(good))
    bad["env"]["obs"]["delay_steps"] = [0, 1, 2]
    cases.append((bad, "env.obs.delay_steps: 3 values (expected 2 comma-separated values"))
    for data, message in cases:
        with pytest.raises(UserError) as err:
            config_from_dict(TrainConfig, data)
        assert message in str(err.value) and "\n" not in str(err.value)


@pytest.fixture(scope="module")
def toy_clip(tmp_path_factory):
    return write_clip(make_toy_clip(seconds=1.0, fps=30.0), tmp_path_factory.mktemp("clip") / "toy.h5")


def test_compact_actor_without_contact_reward_runs_records_and_resumes(toy_clip, tmp_path, capfd):
    """The issue's command: both settings in config.json and the checkpoint, restored on --resume (equal to an
    uninterrupted run), refused when changed on --resume; an old run folder is refused in one line."""
    issue = ["--actor", "compact", "--set", "env.rewards.contact_reward=0"]
    run, straight = tmp_path / "run", tmp_path / "straight"
    assert main(["train", str(toy_clip), "--out", str(run), *issue, "--updates", "1", *SMALL]) == 0
    meta = json.loads((run / "config.json").read_text())
    env = meta["config"]["env"]
    assert env["obs"]["actor"] == "compact" and env["rewards"]["contact_reward"] == 0.0
    assert env["rewards"]["contact_distance_reward"] == 100.0 and env["scene"]["object_friction"] == 4.0
    assert meta["env"]["obs_dim"] == 19 + 7 + 19 + 6 < meta["env"]["critic_obs_dim"]  # [z; v] of one hand, one object
    state = load_checkpoint(checkpoint_path(run))
    assert json.loads(json.dumps(state["config"])) == meta["config"]
    first = next(v for k, v in state["policy"].items() if k.startswith("actor") and v.ndim == 2)
    assert first.shape[1] == meta["env"]["obs_dim"]  # the actor network takes the compact vector

    capfd.readouterr()
    assert (
        main(["train", str(toy_clip), "--out", str(run), "--resume", "--updates", "2", "--actor", "full", *SMALL]) == 1
    )
    one_line_error(capfd, "--actor cannot change on --resume")
    assert main(["train", str(toy_clip), "--out", str(run), "--resume", "--updates", "2", *SMALL]) == 0
    resumed = Trainer.resume(run)
    assert resumed.cfg.env.obs.actor == "compact" and resumed.cfg.env.rewards.contact_reward == 0.0
    assert resumed.env.obs_dim == meta["env"]["obs_dim"] and resumed.update == 2
    assert main(["train", str(toy_clip), "--out", str(straight), *issue, "--updates", "2", *SMALL]) == 0
    a, b = load_checkpoint(checkpoint_path(run))["policy"], load_checkpoint(checkpoint_path(straight))["policy"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    capfd.readouterr()
    assert main(["eval", str(run), "--json"]) == 0
    assert json.loads(capfd.readouterr().out)["method"] == "no_contact"

    # a run of the previous format: its checkpoint and its config.json are refused in one line
    path = checkpoint_path(run)
    old = torch.load(path, weights_only=True)
    old["format"] = "contrack-train-checkpoint/2"
    torch.save(old, path)
    capfd.readouterr()
    assert main(["train", str(toy_clip), "--out", str(run), "--resume", "--updates", "3", *SMALL]) == 1
    one_line_error(capfd, "format 'contrack-train-checkpoint/2', expected contrack-train-checkpoint/3")
    meta["config"]["env"] = {"kind": "mujoco", "num_envs": 4, "toy_frames": 90}
    (run / "config.json").write_text(json.dumps(meta))
    assert main(["eval", str(run)]) == 1
    one_line_error(capfd, "config.json: config: env: missing scene, sim, rewards")


def test_toy_env_takes_the_table_weights_and_refuses_what_it_lacks(tmp_path, capfd):
    from contrack.sim.point_mass_env import DEFAULT_WEIGHTS, point_mass_weights

    cfg = TrainConfig().env
    assert point_mass_weights(cfg) == DEFAULT_WEIGHTS  # obj pos carries pos + rot: 500 + 500
    assert point_mass_weights(with_overrides(cfg, {("rewards", "tracking_obj_rot"): 0.0}))["tracking_obj_pos"] == 500.0
    toy = ["train", "toy", "--env", "toy", "--out", str(tmp_path / "r"), "--updates", "1", *SMALL]
    for extra, needle in [
        (["--actor", "compact"], "env.obs.actor"),
        (["--set", "env.rewards.qvel_penalty_finger=-2"], "env.rewards.qvel_penalty_finger"),
        (["--set", "env.rewards.sigma.tracking_arm=0.3"], "env.rewards.sigma.tracking_arm"),
    ]:
        capfd.readouterr()
        assert main([*toy, *extra]) == 1
        one_line_error(capfd, "--env toy: the toy env does not model", needle)
    assert not (tmp_path / "r").exists()


def test_other_commands_share_the_mechanism(toy_clip, tmp_path, capfd):
    from contrack.cli import retarget_cmd, spider_cmd

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    spider_cmd.register(sub)
    retarget_cmd.register(sub)
    args = parser.parse_args(
        [
            "spider",
            str(toy_clip),
            "--out",
            "t.h5",
            "--samples",
            "8",
            "--set",
            "sampling.temperature=0.2",
            "--set",
            "cost.obj_rot=0.5",
            "--no-guidance",
        ]
    )
    cfg = spider_cmd.config_from_args(args)
    assert (cfg.sampling.num_samples, cfg.sampling.temperature, cfg.cost.obj_rot, cfg.guidance.gain) == (
        8,
        0.2,
        0.5,
        0.0,
    )
    args = parser.parse_args(
        [
            "retarget",
            "keypoints",
            "k.npz",
            "--out",
            "c.h5",
            "--solver",
            "placo",
            "--set",
            "tip_cost=2",
            "--set",
            "smooth.acceleration_cost=1e-4",
        ]
    )
    ik, smooth = retarget_cmd.config_from_args(args)
    assert (ik.solver, ik.tip_cost, smooth.acceleration_cost) == ("placo", 2.0, 1e-4)
    assert (
        retarget_cmd.config_from_args(parser.parse_args(["retarget", "keypoints", "k.npz", "--out", "c.h5"]))[1] is None
    )

    capfd.readouterr()
    assert main(["replay", str(toy_clip), "--json", "--set", "env.scene.object_friction=2"]) == 0
    assert json.loads(capfd.readouterr().out)["settings"] == {"env.scene.object_friction": 2.0}
    assert main(["replay", str(toy_clip), "--set", "env.scene.friction=2"]) == 1
    one_line_error(capfd, "--set env.scene.friction: unknown setting (did you mean env.scene.")
    assert (
        main(["export-real", str(toy_clip), "--out", str(tmp_path / "csv"), "--force", "--set", "velocity_scale=0.8"])
        == 0
    )
    assert json.loads((tmp_path / "csv" / "export.json").read_text())["config"]["velocity_scale"] == 0.8
    assert np.isfinite(json.loads((tmp_path / "csv" / "export.json").read_text())["config"]["period_s"])
