"""`--max-minutes`: training stops at the wall-clock budget, evaluated and checkpointed."""

from __future__ import annotations

from contrack.train.config import TrainConfig, with_overrides
from contrack.train.runner import Trainer, checkpoint_path


def test_max_minutes_stops_training_with_a_checkpoint(tmp_path):
    cfg = with_overrides(
        TrainConfig(),
        {
            ("env", "kind"): "toy",
            ("env", "num_envs"): 4,
            ("ppo", "num_minibatches"): 1,
            ("run", "updates"): 1000,
            ("run", "max_minutes"): 1e-6,
            ("run", "eval_every"): 500,
            ("run", "progress_bar"): False,
            ("run", "plots"): False,
        },
    )
    trainer = Trainer("toy", cfg, tmp_path / "run")
    rows = trainer.train()
    assert trainer.update == 1 and len(rows) == 1
    assert "eval_progress" in rows[-1]  # the last update is evaluated
    assert checkpoint_path(tmp_path / "run").is_file()


def test_best_checkpoint_is_the_best_periodic_evaluation(tmp_path):
    from contrack.cli.main import main
    from contrack.train.runner import load_checkpoint

    cfg = with_overrides(
        TrainConfig(),
        {
            ("env", "kind"): "toy",
            ("env", "num_envs"): 8,
            ("ppo", "num_minibatches"): 2,
            ("run", "updates"): 12,
            ("run", "eval_every"): 3,
            ("run", "progress_bar"): False,
            ("run", "plots"): False,
        },
    )
    trainer = Trainer("toy", cfg, tmp_path / "run")
    trainer.train()
    curve = trainer.eval_curve
    best = max(
        curve, key=lambda r: (r["progress"], r["contact_f1"])
    )  # max keeps the first of equal scores, as the trainer
    assert trainer.best["update"] == best["update"] and len(curve) == 5
    state = load_checkpoint(checkpoint_path(tmp_path / "run", "best"))
    assert state["update"] == trainer.best["update"]
    assert main(["eval", str(tmp_path / "run"), "--checkpoint", "best", "--json"]) == 0
    assert (tmp_path / "run" / "eval_best.json").is_file()
