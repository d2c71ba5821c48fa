"""`contrack bench report`: results from disk or computed with a budget; missing ones said plainly."""

from __future__ import annotations

import json

import mujoco
import pytest

from contrack.cli.main import main
from contrack.datasets.clip import write_clip
from contrack.datasets.toy import make_toy_clip
from contrack.train.checkpointing import checkpoint_path, load_checkpoint


@pytest.mark.slow
def test_report_builds_computes_and_reuses(tmp_path, capsys):
    clips = [str(write_clip(make_toy_clip(seconds=s), tmp_path / f"toy{i}.h5")) for i, s in enumerate((1.0, 1.5))]
    results = tmp_path / "results"
    base = ["bench", "report", *clips, "--methods", "replay,contrack", "--results", str(results), "--json"]
    assert main(base) == 0  # nothing trained on disk, nothing computed: contrack is missing
    first = json.loads(capsys.readouterr().out)
    assert {(m["method"], m["clip"]) for m in first["missing"]} == {("contrack", "toy0"), ("contrack", "toy1")}
    assert list(first["methods"]) == ["replay"] and first["methods"]["replay"]["runs"] == 2
    assert first["mujoco_version"] == mujoco.__version__

    assert main([*base, "--run-missing", "--updates", "2", "--envs", "4"]) == 0
    second = json.loads(capsys.readouterr().out)
    assert second["missing"] == [] and set(second["methods"]) == {"replay", "contrack"}
    assert all(r["source"] == "computed now" for r in second["per_clip"] if r["method"] == "contrack")
    assert (results / "contrack" / "toy0" / "eval.json").is_file()
    table = (results / "report.md").read_text()
    assert "| ConTrack (ours) |" in table and "over 2 runs (clips)" in table

    assert main(base) == 0  # the third call finds every result on disk
    third = json.loads(capsys.readouterr().out)
    assert all(r["source"].startswith("disk") or r["method"] == "replay" for r in third["per_clip"])
    assert third["methods"]["contrack"]["progress"] == pytest.approx(second["methods"]["contrack"]["progress"])


def test_report_rejects_missing_clip(tmp_path, capsys):
    assert main(["bench", "report", str(tmp_path / "nope.h5"), "--results", str(tmp_path / "r")]) == 1
    assert "clip file not found" in capsys.readouterr().err


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.slow
def test_budgeted_report_times_every_method_and_trains_on_the_plan(tmp_path, capsys):
    clip = str(write_clip(make_toy_clip(seconds=1.0), tmp_path / "toy.h5"))
    results = tmp_path / "results"
    argv = ["bench", "report", clip, "--methods", "replay,spider-contact,contrack,contrack-plan", "--results"]
    argv.append(str(results))
    budget = ["--run-missing", "--minutes", "0.02", "--envs", "4", "--spider-samples", "8", "--spider-iterations", "2"]
    assert main([*argv, *budget, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["missing"] == [] and out["budget_minutes"] == 0.02
    rows = {r["method"]: r for r in out["per_clip"]}
    assert set(rows) == {"replay", "spider-contact", "contrack", "contrack-plan"}
    for method in ("contrack", "contrack-plan"):  # the clock stopped them, not --updates
        # minutes = the training loop's time (rollouts + updates), a little under the 1.2 s clock it ran by
        assert 0.01 <= rows[method]["minutes"] < 0.2, rows[method]
        assert (
            json.loads((results / method / "toy" / "config.json").read_text())["config"]["run"]["max_minutes"] == 0.02
        )
    sampler = rows["spider-contact"]["minutes"]
    assert sampler > 0 and rows["contrack-plan"]["plan_minutes"] == sampler
    meta = json.loads((results / "contrack-plan" / "toy" / "config.json").read_text())
    assert meta["plan"] == str((results / "spider-contact" / "toy.traj.h5").resolve())  # the winning plan
    assert json.loads((results / "contrack" / "toy" / "config.json").read_text())["plan"] is None
    md = (results / "report.md").read_text()
    assert "## Per clip" in md and "| ConTrack on the SPIDER-like plan | toy |" in md and "Budget: 0.02 min" in md
    assert (results / "scatter.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a finished run with other settings than the report's is reported as it is, and named; --overwrite retrains it
    assert main([*argv, "--methods", "contrack", "--envs", "2", "--json"]) == 0
    captured = capsys.readouterr()
    assert "other settings" in captured.err and "--envs" in captured.err
    assert json.loads(captured.out)["per_clip"][0]["source"] == "disk"
    retrain = [*argv, "--methods", "contrack", "--run-missing", "--overwrite", "--minutes", "0.02", "--envs", "2"]
    assert main([*retrain, "--json"]) == 0
    captured = capsys.readouterr()
    assert "training it again" in captured.err and json.loads(captured.out)["per_clip"][0]["source"] == "computed now"
    assert json.loads((results / "contrack" / "toy" / "config.json").read_text())["config"]["env"]["num_envs"] == 2
    assert main([*argv, "--perturb", "--perturb-episodes", "2", "--json"]) == 0  # every method, the plan run too
    perturbed = json.loads(capsys.readouterr().out)["perturbed"]
    assert set(perturbed["methods"]) == {"replay", "spider-contact", "contrack", "contrack-plan"}
    assert (results / "contrack-plan" / "toy" / "eval_perturbed.json").is_file()


@pytest.mark.slow
def test_report_of_best_checkpoints(tmp_path, capsys):
    clip = str(write_clip(make_toy_clip(seconds=1.0), tmp_path / "toy.h5"))
    results = tmp_path / "results"
    argv = ["bench", "report", clip, "--methods", "contrack", "--results", str(results), "--json"]
    budget = ["--run-missing", "--updates", "4", "--envs", "4"]
    assert main([*argv, *budget]) == 0  # the last checkpoint, trained without periodic evaluations
    assert json.loads(capsys.readouterr().out)["checkpoint"] == "last"
    assert main([*argv, "--checkpoint", "best"]) == 0  # that run has no best checkpoint: said, left out
    captured = capsys.readouterr()
    assert "no best checkpoint" in captured.err
    assert json.loads(captured.out)["missing"] == [{"method": "contrack", "clip": "toy"}]
    best = [*argv, *budget, "--checkpoint", "best", "--eval-every", "2", "--overwrite"]
    assert main(best) == 0  # trained again with an evaluation every 2 updates; its best checkpoint reported
    out = json.loads(capsys.readouterr().out)
    row = out["per_clip"][0]
    assert out["checkpoint"] == "best" and row["source"] == "computed now"
    run = results / "contrack" / "toy"
    assert json.loads((run / "config.json").read_text())["config"]["run"]["eval_every"] == 2
    stored = json.loads((run / "eval_best.json").read_text())
    assert stored["checkpoint"] == "best" and stored["progress"] == row["progress"]
    last = load_checkpoint(checkpoint_path(run))  # the curve's best point is the one reported
    assert max(p["progress"] for p in last["eval_curve"]) == pytest.approx(row["progress"])
    assert last["best"]["update"] == stored["updates"]
    assert "best checkpoint of each run" in (results / "report.md").read_text()
    assert main([*argv, "--checkpoint", "best", "--perturb", "--perturb-episodes", "2"]) == 0
    assert json.loads((run / "eval_perturbed_best.json").read_text())["checkpoint"] == "best"
    capsys.readouterr()
    assert main([*argv, "--checkpoint", "best", "--eval-every", "0"]) == 1
    assert "--eval-every" in _one_line(capsys)


def test_report_refuses_a_sampler_mode_this_build_lacks(tmp_path, capsys, monkeypatch):
    from contrack.experiments import report

    clip = str(write_clip(make_toy_clip(seconds=1.0), tmp_path / "toy.h5"))
    monkeypatch.setitem(report.METHODS, "spider-magic", report.Method("sampling", "x", guidance="magic"))
    base = ["bench", "report", clip, "--results", str(tmp_path / "r")]
    assert main([*base, "--methods", "replay,spider-magic"]) == 1
    assert "spider-magic" in _one_line(capsys)
    if "contact" not in report.guidance_modes():  # until the faithful SPIDER mode is merged
        assert main([*base, "--methods", "spider-contact"]) == 1
        assert "no contact guidance" in _one_line(capsys)
    assert main([*base, "--methods", "nonsense-method"]) == 1
    assert "nonsense-method" in _one_line(capsys)
    assert not (tmp_path / "r" / "report.md").exists()


def test_report_perturbed_columns(tmp_path, capsys):
    clip = str(write_clip(make_toy_clip(seconds=0.5, box_half=0.05), tmp_path / "toy.h5"))
    results = tmp_path / "results"
    base = ["bench", "report", clip, "--methods", "replay,spider", "--results", str(results), "--json"]
    small = ["--run-missing", "--spider-samples", "4", "--spider-iterations", "1"]
    assert main([*base, *small, "--perturb", "--perturb-episodes", "2"]) == 0
    first = json.loads(capsys.readouterr().out)
    p = first["perturbed"]
    assert p["perturbation"]["episodes"] == 2 and set(p["methods"]) == {"replay", "spider"}
    assert all(r["source"] == "computed now" and r["episodes"] == 2 for r in p["per_clip"])
    for r in p["per_clip"]:  # the nominal value of the same result differs from the perturbed one
        nominal = next(n for n in first["per_clip"] if n["method"] == r["method"])
        assert r["obj_pos_err_m"] != nominal["obj_pos_err_m"]
    assert (results / "spider" / "toy.perturbed.json").is_file()
    assert "## Perturbed (2 episodes per clip, seed 0" in (results / "report.md").read_text()
    assert main([*base, "--perturb", "--perturb-episodes", "2"]) == 0  # reused from disk
    again = json.loads(capsys.readouterr().out)["perturbed"]
    assert all(r["source"] == "disk" for r in again["per_clip"]) and again["methods"] == p["methods"]
    stored = results / "spider" / "toy.perturbed.json"  # a result of another protocol version is evaluated again
    old = json.loads(stored.read_text())
    stored.write_text(json.dumps({**old, "protocol": 1}))
    assert main([*base, "--perturb", "--perturb-episodes", "2"]) == 0
    redone = {r["method"]: r["source"] for r in json.loads(capsys.readouterr().out)["perturbed"]["per_clip"]}
    assert redone == {"replay": "disk", "spider": "computed now"}
    assert json.loads(stored.read_text())["protocol"] == 2
    assert main([*base, "--perturb", "--perturb-episodes", "2", "--set", "perturb.seed=1"]) == 0  # new settings
    other = json.loads(capsys.readouterr().out)["perturbed"]
    assert all(r["source"] == "computed now" for r in other["per_clip"])
    assert main(base) == 0 and "perturbed" not in json.loads(capsys.readouterr().out)
