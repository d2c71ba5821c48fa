"""``contrack bench batch``: the batch stages' parallel speed on generated data (docs/datasets.md#speed).

N synthetic GRAB sequences (``synth grab --sequences N``) are retargeted and annotated (retarget +
contacts) into a fresh dataset folder three times, the same work each time: ``--workers 1`` (the
baseline, the tasks in this process), ``--workers W`` (W spawned processes, W = 2 by default) and a
local Ray with W CPUs (``--ray``). Reported: wall seconds of each, the speed-up of W workers over one,
the ratio Ray / W workers, and the machine's load (``os.getloadavg``) before and after, since a shared
machine makes every figure noisy. The local Ray is started before its batch is timed (``ray_start_s``,
reported apart): on a cluster started with ``ray start`` a batch never pays it, so ``ray_over_workers``
compares the batches alone and ``ray_over_workers_with_start`` adds the start.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from contrack.core.cores import usable_cores
from contrack.datasets.dataset_index import read_index
from contrack.datasets.synth_grab import write_grab
from contrack.experiments.batch import Parallel, start_ray, threads_per_worker
from contrack.experiments.dataset_stages import RetargetJob, contacts_dataset, retarget_dataset
from contrack.retarget.config import RetargetSettings


def _one(root: Path, out: Path, frames: tuple[int, int | None], parallel: Parallel) -> dict[str, Any]:
    config, _ = RetargetSettings().split()

    def make_job(sequence: str, clip: str) -> RetargetJob:
        return RetargetJob("grab", sequence, str(root / "grab"), clip, config, mano=str(root / "mano"), frames=frames)

    t0 = time.perf_counter()
    r = retarget_dataset("grab", root / "grab", out, make_job, parallel=parallel)
    t1 = time.perf_counter()
    c = contacts_dataset(out, parallel=parallel)
    t2 = time.perf_counter()
    ok = sum(rec["status"] == "ok" for rec in read_index(out).values())
    return {
        "seconds": t2 - t0,
        "retarget_s": t1 - t0,
        "contacts_s": t2 - t1,
        "ok": ok,
        "failed": r.failed + c.failed,
    }


def bench_batch(
    sequences: int = 20,
    frames: tuple[int, int | None] = (0, 120),
    workers: int = 2,
    ray: bool = True,
    log: Callable[[str], None] = lambda _s: None,
) -> dict[str, Any]:
    """Run the three configurations and return the JSON record."""
    tmp = Path(tempfile.mkdtemp(prefix="contrack-bench-batch-"))
    try:
        load_before = os.getloadavg()
        log(f"bench batch: generating {sequences} synthetic GRAB sequences ...")
        write_grab(tmp / "grab", seed=0, sequences=sequences)
        modes: list[tuple[str, Parallel]] = [
            ("workers_1", Parallel(workers=1, progress=False)),
            (f"workers_{workers}", Parallel(workers=workers, progress=False)),
        ]
        if ray:
            modes.append((f"ray_local_{workers}", Parallel(workers=workers, ray="", progress=False)))
        results = {}
        ray_start_s = 0.0
        for name, parallel in modes:
            if parallel.ray is not None:
                t0 = time.perf_counter()
                start_ray("", workers * threads_per_worker(workers))
                ray_start_s = time.perf_counter() - t0
            log(f"bench batch: {name} ...")
            results[name] = _one(tmp / "grab", tmp / name, frames, parallel)
            log(f"bench batch: {name}: {results[name]['seconds']:.1f} s")
        base, par = results["workers_1"]["seconds"], results[f"workers_{workers}"]["seconds"]
        record: dict[str, Any] = {
            "bench": "batch",
            "sequences": sequences,
            "frames": list(frames),
            "workers": workers,
            "usable_cores": usable_cores(),
            **{f"{k}_{f}": v[f] for k, v in results.items() for f in ("seconds", "retarget_s", "contacts_s", "ok")},
            "speedup_workers_over_1": base / par,
            "meets_speedup_target": base / par >= 1.7,
            "loadavg_before": list(load_before),
            "loadavg_after": list(os.getloadavg()),
        }
        if ray:
            ray_s = results[f"ray_local_{workers}"]["seconds"]
            ratio = ray_s / par
            record |= {
                "ray_start_s": ray_start_s,
                "ray_over_workers": ratio,
                "ray_over_workers_with_start": (ray_s + ray_start_s) / par,
                "meets_ray_target": abs(ratio - 1.0) <= 0.15,
            }
        return record
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


__all__ = ["bench_batch"]
