"""The CPU cores this process may use: its affinity mask, capped by a cgroup CPU quota.

``os.cpu_count()`` counts the machine's cores; a container or a ``taskset`` usually grants fewer. The
default thread counts (physics threads ``--env-threads 0``, ``bench sim``'s scaling range) come from
:func:`usable_cores`:

* the affinity mask (``os.sched_getaffinity``, where the platform has it; else ``os.cpu_count()``);
* a cgroup v2 quota (``/sys/fs/cgroup/cpu.max``: ``"QUOTA PERIOD"`` or ``"max PERIOD"``) or a cgroup v1
  one (``cpu.cfs_quota_us`` / ``cpu.cfs_period_us``, quota ``-1`` = none), rounded up to whole cores:
  a quota of 1.5 cores allows 2 threads to make progress.

The smaller of the two, at least 1.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

CGROUP_ROOT = Path("/sys/fs/cgroup")


def quota_cores(text_v2: str | None = None, quota_v1: str | None = None, period_v1: str | None = None) -> int | None:
    """Whole cores a cgroup quota allows (rounded up), or ``None`` without a quota.

    ``text_v2`` is the content of a v2 ``cpu.max``; ``quota_v1`` / ``period_v1`` those of v1's
    ``cpu.cfs_quota_us`` / ``cpu.cfs_period_us``. Unparseable content counts as no quota.
    """
    quota: float | None = None
    period: float | None = None
    try:
        if text_v2 is not None:
            parts = text_v2.split()
            if len(parts) >= 1 and parts[0] != "max":
                quota = float(parts[0])
                period = float(parts[1]) if len(parts) > 1 else 100000.0
        elif quota_v1 is not None and period_v1 is not None:
            q = float(quota_v1.strip())
            if q > 0:
                quota, period = q, float(period_v1.strip())
    except ValueError:
        return None
    if quota is None or period is None or not (quota > 0 and period > 0):
        return None
    return max(1, math.ceil(quota / period))


def _read(path: Path) -> str | None:
    try:
        return path.read_text()
    except OSError:
        return None


def cgroup_cores(root: Path = CGROUP_ROOT) -> int | None:
    """The cgroup CPU quota of this process in whole cores (v2, else v1), or ``None`` without one."""
    v2 = _read(root / "cpu.max")
    if v2 is not None:
        return quota_cores(text_v2=v2)
    for folder in (root / "cpu", root / "cpu,cpuacct", root):
        quota, period = _read(folder / "cpu.cfs_quota_us"), _read(folder / "cpu.cfs_period_us")
        if quota is not None and period is not None:
            return quota_cores(quota_v1=quota, period_v1=period)
    return None


def affinity_cores() -> int:
    """Cores in this process's affinity mask (``os.cpu_count()`` where the platform has no mask)."""
    getaffinity = getattr(os, "sched_getaffinity", None)
    if getaffinity is not None:
        try:
            return max(1, len(getaffinity(0)))
        except OSError:
            pass
    return max(1, os.cpu_count() or 1)


def usable_cores(root: Path = CGROUP_ROOT) -> int:
    """The cores this process may use: the affinity mask capped by the cgroup quota (at least 1)."""
    quota = cgroup_cores(root)
    cores = affinity_cores()
    return max(1, min(cores, quota) if quota is not None else cores)
