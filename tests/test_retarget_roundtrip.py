"""Round trip on the 13 release clips: targets from our FK of the release ``qpos`` (palm pose + fingertips),
retargeted from scratch (frame 0 from the neutral pose seeds, never from the truth) with the default
configuration (velocity limits on), every frame of every clip.

Thresholds (issue 3): per clip, median fingertip error <= 2 mm, 95th percentile <= 5 mm, median palm
error <= 1 mm and <= 1 deg, every joint within its limits. The per-frame solver and the placo backend
must agree on the same targets.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from contrack.datasets.clip import read_clip
from contrack.retarget.config import RetargetConfig
from contrack.retarget.diagnostics import rotation_angle
from contrack.retarget.solvers import make_retargeter
from contrack.retarget.targets import targets_from_fk
from contrack.robot.kinematics import RobotKinematics
from contrack.robot.spec import joint_limits

pytestmark = pytest.mark.filterwarnings("ignore:Please update your .hppfcl. imports:DeprecationWarning")

TIP_MEDIAN_MM = 2.0
TIP_P95_MM = 5.0
PALM_MEDIAN_MM = 1.0
PALM_MEDIAN_DEG = 1.0


@cache
def _round_trip(path: Path, solver: str = "mink"):
    clip = read_clip(path)
    kin = RobotKinematics(clip.is_rhand, clip.base_translation)
    truth = kin.fk(clip.qpos.astype(np.float64))
    targets = targets_from_fk(truth)
    ik = make_retargeter(clip.is_rhand, clip.base_translation, clip.frame_rate, RetargetConfig(solver=solver))
    solution = ik.solve(targets)
    got = kin.fk(solution.qpos)
    return (
        clip,
        solution,
        {
            "tip_mm": 1000 * np.linalg.norm(got.tips - truth.tips, axis=-1),
            "palm_mm": 1000 * np.linalg.norm(got.palm_pos - truth.palm_pos, axis=-1),
            "palm_deg": np.degrees(rotation_angle(got.palm_rot, truth.palm_rot)),
            "tips": got.tips,
        },
    )


def test_round_trip_all_release_clips(release_clips):
    assert len(release_clips) == 13
    rows, failures = [], []
    for path in release_clips:
        clip, solution, err = _round_trip(path)
        tip, palm, deg = err["tip_mm"], err["palm_mm"], err["palm_deg"]
        row = (path.name[:44], np.median(tip), np.percentile(tip, 95), np.median(palm), np.median(deg))
        rows.append(row)
        if not (
            row[1] <= TIP_MEDIAN_MM and row[2] <= TIP_P95_MM and row[3] <= PALM_MEDIAN_MM and row[4] <= PALM_MEDIAN_DEG
        ):
            failures.append(row)
        for h, side in enumerate(clip.sides):
            lim = joint_limits(side)
            q = solution.qpos[:, h]
            assert (q >= lim.lower).all() and (q <= lim.upper).all(), f"{path.name}: hand {h} outside its limits"
    table = "\n".join(
        f"{n:44s} tip median {a:.4f} p95 {b:.3f} mm, palm median {c:.4f} mm {d:.4f} deg" for n, a, b, c, d in rows
    )
    print("\n" + table)
    assert not failures, "round trip thresholds missed:\n" + table


def test_round_trip_starts_from_scratch(release_clips):
    """Frame 0 is solved from the seeds (many steps), not copied from the truth."""
    _, solution, _ = _round_trip(release_clips[0])
    assert solution.iterations[0] > 5


@pytest.mark.parametrize("name", ["dexterhand-Cuboid_00", "arctic-s01_box_use_01", "grab-s1_wineglass"])
def test_placo_agrees_with_mink(release_clips, name):
    path = next(p for p in release_clips if name in p.name)
    _, mink_sol, mink_err = _round_trip(path, "mink")
    _, placo_sol, placo_err = _round_trip(path, "placo")
    # both meet the round-trip thresholds ...
    for err in (mink_err, placo_err):
        assert np.median(err["tip_mm"]) <= TIP_MEDIAN_MM and np.percentile(err["tip_mm"], 95) <= TIP_P95_MM
        assert np.median(err["palm_mm"]) <= PALM_MEDIAN_MM and np.median(err["palm_deg"]) <= PALM_MEDIAN_DEG
    # ... and find the same motion: fingertips within 0.1 mm (median), joint angles within 0.01 rad (median)
    tip_gap = 1000 * np.linalg.norm(mink_err["tips"] - placo_err["tips"], axis=-1)
    assert np.median(tip_gap) < 0.1
    assert np.percentile(tip_gap, 95) < 1.0
    assert np.median(np.abs(mink_sol.qpos - placo_sol.qpos)) < 1e-2
