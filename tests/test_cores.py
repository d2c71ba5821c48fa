"""The cores this process may use (affinity mask, cgroup quota): the default physics threads."""

from __future__ import annotations

import os

from contrack.core.cores import affinity_cores, cgroup_cores, quota_cores, usable_cores
from contrack.sim.bench import scaling_threads
from contrack.sim.physics import MujocoRolloutBackend


def test_quota_parsing():
    assert quota_cores(text_v2="max 100000\n") is None
    assert quota_cores(text_v2="150000 100000\n") == 2  # 1.5 cores: 2 threads make progress
    assert quota_cores(text_v2="50000 100000") == 1
    assert quota_cores(text_v2="800000 100000") == 8
    assert quota_cores(text_v2="garbage") is None
    assert quota_cores(quota_v1="-1\n", period_v1="100000\n") is None
    assert quota_cores(quota_v1="200000\n", period_v1="100000\n") == 2


def test_cgroup_files(tmp_path):
    assert cgroup_cores(tmp_path) is None
    assert usable_cores(tmp_path) == affinity_cores()
    (tmp_path / "cpu.max").write_text("100000 100000\n")
    assert cgroup_cores(tmp_path) == 1 and usable_cores(tmp_path) == 1
    v1 = tmp_path / "v1" / "cpu"
    v1.mkdir(parents=True)
    (v1 / "cpu.cfs_quota_us").write_text("300000\n")
    (v1 / "cpu.cfs_period_us").write_text("100000\n")
    assert cgroup_cores(tmp_path / "v1") == 3
    assert usable_cores(tmp_path / "v1") == min(3, affinity_cores())


def test_affinity_and_default_threads():
    expected = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert affinity_cores() == expected
    assert 1 <= usable_cores() <= affinity_cores()
    import mujoco

    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
    )
    assert MujocoRolloutBackend(model, 2, nthread=0).nthread == usable_cores()


def test_scaling_thread_counts():
    assert scaling_threads(1) == [1]
    assert scaling_threads(2) == [1, 2]
    assert scaling_threads(6) == [1, 2, 4, 6]
    assert scaling_threads(16) == [1, 2, 4, 8, 16]
