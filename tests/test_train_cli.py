"""``contrack train / eval / ablate`` through the module's own parser (toy env), config flags, user errors."""

from __future__ import annotations

import argparse
import json
import math

import pytest

from contrack.cli import train_cmd
from contrack.core.errors import UserError
from contrack.evaluation.metrics import METRIC_KEYS
from contrack.train.config import (
    TrainConfig,
    add_config_arguments,
    config_from_args,
    config_from_dict,
    config_to_dict,
    flag_of,
)

TOY = ["--env", "toy", "--envs", "8", "--actor-hidden", "16", "16", "--critic-hidden", "16", "16", "--no-plots"]


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="contrack")
    train_cmd.register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def test_config_flags_roundtrip():
    parser = argparse.ArgumentParser()
    add_config_arguments(parser, TrainConfig)
    args = parser.parse_args(
        [
            "--envs",
            "128",
            "--alpha",
            "0.8",
            "--updates",
            "7",
            "--seed",
            "3",
            "--no-curriculum",
            "--actor-hidden",
            "64",
            "32",
            "--reset-mode",
            "uniform",
            "--fixed-w",
            "0.25",
        ]
    )
    cfg = config_from_args(TrainConfig(), args)
    assert (cfg.env.num_envs, cfg.dual.alpha, cfg.run.updates, cfg.run.seed) == (128, 0.8, 7, 3)
    assert (
        cfg.env.termination.curriculum is False
        and cfg.ppo.actor_hidden == (64, 32)
        and cfg.reset.reset_mode == "uniform"
    )
    assert cfg.dual.fixed_w == 0.25
    assert cfg.ppo == TrainConfig().ppo.__class__(actor_hidden=(64, 32))  # untouched fields keep defaults
    assert config_from_dict(TrainConfig, json.loads(json.dumps(config_to_dict(cfg)))) == cfg
    assert flag_of(("env", "num_envs")) == "--envs"


def test_spec_defaults():
    cfg = TrainConfig()
    p, d, r = cfg.ppo, cfg.dual, cfg.reset
    assert (p.actor_hidden, p.critic_hidden, p.init_std, p.learning_rate, p.desired_kl) == (
        (256, 256, 128),
        (256, 256, 128),
        1.0,
        5e-4,
        0.01,
    )
    assert (p.lr_min, p.lr_max, p.lr_factor, p.clip_param, p.entropy_coef, p.value_loss_coef, p.max_grad_norm) == (
        1e-5,
        1e-2,
        1.5,
        0.2,
        0.001,
        1.0,
        1.0,
    )
    assert (p.gamma, p.lam, p.steps_per_env, p.num_epochs, p.schedule) == (0.99, 0.95, 16, 10, "adaptive")
    assert (d.alpha, d.eta, d.lambda_init, d.episode_window, d.update_window) == (0.9, 0.05, 0.0, 100, 20)
    assert (r.ema, r.best_decay, r.temperature, r.boundary_prob, r.boundary_topk, r.boundary_shift) == (
        0.05,
        0.99999,
        1.0,
        0.5,
        64,
        100,
    )


def test_train_resume_eval(tmp_path, capsys):
    out = tmp_path / "run"
    assert run(["train", "toy", "--out", str(out), "--updates", "2", *TOY]) == 0
    with pytest.raises(UserError, match="already holds a run"):
        run(["train", "toy", "--out", str(out), "--updates", "2", *TOY])
    with pytest.raises(UserError, match="cannot change on --resume"):
        run(["train", "toy", "--out", str(out), "--resume", "--updates", "3", "--alpha", "0.5", *TOY])
    assert run(["train", "toy", "--out", str(out), "--resume", "--updates", "3", *TOY]) == 0
    capsys.readouterr()
    assert run(["eval", str(out), "--json", "--episodes", "2"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in (*METRIC_KEYS, "clip", "method", "episodes"):
        assert key in result
    assert result["method"] == "contrack" and result["episodes"] == 2 and result["updates"] == 3
    assert 0.0 <= result["progress"] <= 1.0 and math.isfinite(result["obj_pos_err_m"])
    assert json.loads((out / "eval.json").read_text())["progress"] == result["progress"]
    with pytest.raises(UserError, match="--perturb needs a MuJoCo run"):
        run(["eval", str(out), "--perturb"])


def test_user_errors(tmp_path):
    with pytest.raises(UserError, match="clip file not found"):
        run(["train", str(tmp_path / "missing.h5"), "--out", str(tmp_path / "r")])
    with pytest.raises(UserError, match="nothing to resume"):
        run(["train", "toy", "--out", str(tmp_path / "r"), "--resume", *TOY])
    with pytest.raises(UserError, match="run folder not found"):
        run(["eval", str(tmp_path / "nope")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="not a training run"):
        run(["eval", str(tmp_path / "empty")])
    (tmp_path / "file").write_text("x")
    with pytest.raises(UserError, match="not a folder"):
        run(["train", "toy", "--out", str(tmp_path / "file"), *TOY])
    with pytest.raises(UserError, match="--alpha"):
        run(["train", "toy", "--out", str(tmp_path / "r2"), "--alpha", "1.5", *TOY])
    with pytest.raises(UserError, match="unknown variant"):
        run(["ablate", "toy", "--variants", "full,bogus", "--out", str(tmp_path / "ab"), *TOY])


@pytest.mark.slow
def test_ablate_writes_paper_shaped_table(tmp_path, capsys):
    out = tmp_path / "ab"
    variants = "full,fixed_task,fixed_equal,reset_start,reset_uniform,no_contact,no_contact_dist,fixed_w=0.7,alpha=0.5"
    assert (
        run(["ablate", "toy", "--variants", variants, "--updates", "1", "--seeds", "2", "--out", str(out), *TOY]) == 0
    )
    md = (out / "ablation.md").read_text()
    for header in ("Adaptive vs. fixed task-style mixing", "Reset library", "Contact prior reward"):
        assert f"## {header}" in md
    for label in (
        "Full (ours)",
        "Fixed task",
        "Fixed 1:1",
        "Reset from start",
        "Reset uniform",
        "w/o contact reward",
        "w/o contact distance reward",
        "fixed_w=0.7",
        "alpha=0.5",
    ):
        assert f"| {label} |" in md
    assert (
        "| Variant | Progress ↑ | Obj pos (m) ↓ | Obj rot (rad) ↓ | Finger err (rad) ↓ | Contact F1 ↑ "
        "| Contact pt (m) ↓ |" in md
    )
    assert " ± " in md
    data = json.loads((out / "ablation.json").read_text())
    assert set(data["table"]) == set(variants.split(","))
    assert all(v["runs"] == 2 for v in data["table"].values())
    assert len(data["runs"]) == 18
    assert (out / "tradeoff.png").is_file()
    methods = {
        json.loads((out / "runs" / v / "toy" / "seed0" / "eval.json").read_text())["method"]
        for v in variants.split(",")
    }
    assert methods == {
        "contrack",
        "fixed_task",
        "fixed_equal",
        "reset_start",
        "reset_uniform",
        "no_contact",
        "no_contact_dist",
        "fixed_w=0.7",
        "alpha=0.5",
    }
    # the contact ablations zero exactly their term in the env
    cfg = json.loads((out / "runs" / "no_contact" / "toy" / "seed0" / "config.json").read_text())["config"]
    assert not cfg["env"]["rewards"]["contact_reward"] and cfg["env"]["rewards"]["contact_distance_reward"]
    # a second call reuses the finished runs
    capsys.readouterr()
    assert run(["ablate", "toy", "--variants", "full", "--updates", "1", "--seeds", "2", "--out", str(out), *TOY]) == 0
    assert "reusing" in capsys.readouterr().err
