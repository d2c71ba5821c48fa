"""``contrack bench retarget`` on a short release hand (the full run is the CLI's; it takes ~25 s)."""

from __future__ import annotations

import importlib.util

import mujoco
import pytest

from contrack.core.errors import UserError
from contrack.retarget import bench

pytestmark = pytest.mark.filterwarnings("ignore:Please update your .hppfcl. imports:DeprecationWarning")

KEYS = (
    "ours_fps",
    "ours_tip_err_mm",
    "peer_fps",
    "peer_tip_err_mm",
    "peer_default_fps",
    "peer_default_tip_err_mm",
    "bimanual_frames",
    "bimanual_seconds",
)


@pytest.mark.skipif(importlib.util.find_spec("dex_retargeting") is None, reason="dex_retargeting not installed")
def test_bench_record_on_a_short_clip(release_clips):
    record = bench.run_bench("dexterhand-Cuboid_00", "left", repeats=1)
    assert all(isinstance(record[k], (int, float)) for k in KEYS)
    assert record["ours_tip_err_mm"] <= bench.TARGET_TIP_ERR_MM
    assert record["peer_reached_ours"] and record["peer_tip_err_mm"] <= record["ours_tip_err_mm"]
    assert record["peer_default_tip_err_mm"] > record["ours_tip_err_mm"]
    assert record["bimanual_frames"] == 360 and record["bimanual_seconds"] < bench.TARGET_BIMANUAL_SECONDS
    assert record["mujoco_version"] == mujoco.__version__


def test_bench_without_shared_says_so(monkeypatch, tmp_path):
    monkeypatch.setenv("CONTRACK_SHARED", str(tmp_path / "absent"))
    with pytest.raises(UserError, match="not found"):
        bench.hand_workload()
    with pytest.raises(UserError, match="not found"):
        bench.release_hand_urdf("right")
