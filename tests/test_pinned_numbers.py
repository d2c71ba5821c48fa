"""Seeded results pinned before the architecture refactor (issue 12): a refactor keeps every number.

Each case runs a command through the CLI on a release clip and compares its metrics with the values the
code produced when this file was written (``PINNED``; regenerate only for a deliberate change of behaviour,
with ``python tests/test_pinned_numbers.py``, and say why in the commit). Covered: the reference replay
(single-hand and bimanual), a short seeded ConTrack training run (its last log row and the evaluation of
its final policy), a DexMachina-preset run (virtual object guidance) on the bimanual clip, and a short
sampling-baseline run evaluated on its trajectory.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from contextlib import redirect_stdout
from pathlib import Path

import pytest

CLIPS = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "clips" / "xhand"
CUBOID = CLIPS / "dexterhand-Cuboid_01-fps_20-xarm7_xhand-7824_7864.h5"
GRAB = CLIPS / "grab-s1_cubemedium_offhand_1-xarm7_xhand-180_540.h5"

METRICS = (
    "progress",
    "obj_pos_err_m",
    "obj_rot_err_rad",
    "arm_err_rad",
    "finger_err_rad",
    "contact_precision",
    "contact_recall",
    "contact_f1",
    "contact_pt_err_m",
)
LOG_COLUMNS = (
    "w_task",
    "lambda",
    "J",
    "J_star",
    "policy_loss",
    "value_loss",
    "entropy",
    "kl",
    "learning_rate",
    "action_std",
    "reward_rg",
    "reward_rs",
    "reward_rp",
    "episode_count",
    "reset_frame_mean",
)
TRAIN_FLAGS = ["--torch-threads", "1", "--no-plots", "--no-progress-bar"]
REL_TOL = 1e-6  # the refactor should be bit-exact; this only absorbs printing / summation-order noise


def _run_json(argv: list[str]) -> dict:
    from contrack.cli.main import main

    out = io.StringIO()
    with redirect_stdout(out):
        code = main(argv)
    assert code == 0, (argv, out.getvalue()[-2000:])
    return json.loads(out.getvalue().strip().splitlines()[-1])


def _last_log_row(run: Path) -> dict[str, float]:
    with open(run / "log.csv", newline="") as fh:
        row = list(csv.DictReader(fh))[-1]
    return {k: float(row[k]) if row[k] != "" else math.nan for k in LOG_COLUMNS}


def compute(tmp: Path) -> dict[str, dict[str, float]]:
    """Every pinned case; ``tmp`` receives the run folders and trajectories."""
    out: dict[str, dict[str, float]] = {}
    for name, clip in (("replay_cuboid", CUBOID), ("replay_grab", GRAB)):
        res = _run_json(["replay", str(clip), "--json"])
        out[name] = {k: res[k] for k in METRICS}

    run = tmp / "run_cuboid"
    from contrack.cli.main import main

    with redirect_stdout(io.StringIO()):
        assert (
            main(
                [
                    "train",
                    str(CUBOID),
                    "--out",
                    str(run),
                    "--updates",
                    "4",
                    "--envs",
                    "16",
                    "--seed",
                    "3",
                    "--eval-every",
                    "2",
                    *TRAIN_FLAGS,
                ]
            )
            == 0
        )
    out["train_cuboid_log"] = _last_log_row(run)
    res = _run_json(["eval", str(run), "--json"])
    out["train_cuboid_eval"] = {k: res[k] for k in METRICS}

    run = tmp / "run_grab_dexmachina"
    with redirect_stdout(io.StringIO()):
        assert (
            main(
                [
                    "train",
                    str(GRAB),
                    "--out",
                    str(run),
                    "--updates",
                    "2",
                    "--envs",
                    "8",
                    "--seed",
                    "5",
                    "--preset",
                    "dexmachina",
                    "--eval-every",
                    "2",
                    *TRAIN_FLAGS,
                ]
            )
            == 0
        )
    out["train_grab_dexmachina_log"] = _last_log_row(run)
    res = _run_json(["eval", str(run), "--json"])
    out["train_grab_dexmachina_eval"] = {k: res[k] for k in METRICS}

    res = _run_json(
        [
            "spider",
            str(CUBOID),
            "--out",
            str(tmp / "spider.h5"),
            "--samples",
            "16",
            "--iterations",
            "2",
            "--seed",
            "1",
            "--json",
            "--no-progress",
        ]
    )
    out["spider_cuboid"] = {k: res[k] for k in METRICS}
    res = _run_json(["eval", str(tmp / "spider.h5"), "--json"])
    out["spider_cuboid_eval"] = {k: res[k] for k in METRICS}
    return out


PINNED: dict[str, dict[str, float]] = json.loads(
    """
{
    "replay_cuboid": {
        "progress": 0.42735042735042733,
        "obj_pos_err_m": 0.02926374146490322,
        "obj_rot_err_rad": 0.40257631444884073,
        "arm_err_rad": 0.009906418924335955,
        "finger_err_rad": 0.028591831756331416,
        "contact_precision": 0.7489361702127659,
        "contact_recall": 0.5534591194968553,
        "contact_f1": 0.6365280289330921,
        "contact_pt_err_m": 0.03724783400994207
    },
    "replay_grab": {
        "progress": 0.3463687150837989,
        "obj_pos_err_m": 0.005240226898218514,
        "obj_rot_err_rad": 0.08440914120589074,
        "arm_err_rad": 0.023832924093277884,
        "finger_err_rad": 0.04938814686380096,
        "contact_precision": 0.6893203883495146,
        "contact_recall": 0.7717391304347826,
        "contact_f1": 0.7282051282051282,
        "contact_pt_err_m": 0.009605013511965639
    },
    "train_cuboid_log": {
        "w_task": 0.4962501,
        "lambda": -0.02,
        "J": 375.094,
        "J_star": 375.094,
        "policy_loss": -0.01786382,
        "value_loss": 3112.166,
        "entropy": 26.96911,
        "kl": 0.0165341,
        "learning_rate": 1e-05,
        "action_std": 1.000507,
        "reward_rg": 12.54627,
        "reward_rs": 1.682941,
        "reward_rp": -0.2836545,
        "episode_count": 7.0,
        "reset_frame_mean": 24.42857
    },
    "train_cuboid_eval": {
        "progress": 0.4358974358974359,
        "obj_pos_err_m": 0.028758498397687203,
        "obj_rot_err_rad": 0.4172767238312663,
        "arm_err_rad": 0.010164899787715601,
        "finger_err_rad": 0.02914235300013583,
        "contact_precision": 0.75,
        "contact_recall": 0.5723076923076923,
        "contact_f1": 0.6492146596858638,
        "contact_pt_err_m": 0.03782242246730588
    },
    "train_grab_dexmachina_log": {
        "w_task": 1.0,
        "lambda": 0.0,
        "J": NaN,
        "J_star": NaN,
        "policy_loss": -0.08286379,
        "value_loss": 13985.63,
        "entropy": 53.91673,
        "kl": 0.0381088,
        "learning_rate": 1e-05,
        "action_std": 0.999889,
        "reward_rg": 16.6659,
        "reward_rs": 0.3246041,
        "reward_rp": -0.1764994,
        "episode_count": 0.0,
        "reset_frame_mean": NaN
    },
    "train_grab_dexmachina_eval": {
        "progress": 0.36312849162011174,
        "obj_pos_err_m": 0.010155128975170492,
        "obj_rot_err_rad": 0.10758706710019024,
        "arm_err_rad": 0.025236551955725717,
        "finger_err_rad": 0.07198803900891639,
        "contact_precision": 0.5737704918032787,
        "contact_recall": 0.6730769230769231,
        "contact_f1": 0.6194690265486725,
        "contact_pt_err_m": 0.011542562079281801
    },
    "spider_cuboid": {
        "progress": 0.46153846153846156,
        "obj_pos_err_m": 0.033992660771309906,
        "obj_rot_err_rad": 0.40184000809991954,
        "arm_err_rad": 0.014221797153110593,
        "finger_err_rad": 0.07423848817150817,
        "contact_precision": 0.757847533632287,
        "contact_recall": 0.49127906976744184,
        "contact_f1": 0.5961199294532628,
        "contact_pt_err_m": 0.03937986538342255
    },
    "spider_cuboid_eval": {
        "progress": 0.46153846153846156,
        "obj_pos_err_m": 0.033992660771309906,
        "obj_rot_err_rad": 0.40184000809991954,
        "arm_err_rad": 0.014221797153110593,
        "finger_err_rad": 0.07423848817150817,
        "contact_precision": 0.757847533632287,
        "contact_recall": 0.49127906976744184,
        "contact_f1": 0.5961199294532628,
        "contact_pt_err_m": 0.03937986538342255
    }
}
"""
)  # produced by the generator below at commit "Pin seeded results before the refactor"


@pytest.mark.slow
@pytest.mark.skipif(not CUBOID.is_file() or not GRAB.is_file(), reason="needs ../shared/reference/clips")
def test_seeded_results_are_unchanged(tmp_path):
    got = compute(tmp_path)
    assert set(got) == set(PINNED)
    bad = []
    for case, values in PINNED.items():
        for key, want in values.items():
            have = got[case][key]
            same = (math.isnan(want) and math.isnan(have)) or math.isclose(have, want, rel_tol=REL_TOL, abs_tol=1e-12)
            if not same:
                bad.append(f"{case}.{key}: {have!r} != pinned {want!r}")
    assert not bad, "\n".join(bad)


if __name__ == "__main__":  # regenerate PINNED (prints the JSON to paste into PINNED)
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        values = compute(Path(d))
    json.dump(values, sys.stdout, indent=4)
    print()
