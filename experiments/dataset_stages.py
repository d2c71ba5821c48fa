"""Pipeline stages over a whole dataset folder (docs/datasets.md): retarget a GRAB / ARCTIC root into
``DATASET/clips/*.h5``, then the contacts stage over every clip, recorded in ``DATASET/index.json``.

Each stage decides here, in the calling process, which clips are up to date (the same configuration and
input hashes as recorded, :func:`~contrack.datasets.dataset_index.stage_current`), sends one task per
remaining clip to :func:`contrack.experiments.batch.run_tasks`, and records each result (or its one-line
error) in the index as soon as it comes back, rewriting the index atomically every time: a batch that is
killed loses at most the clips in flight, and running it again does only those and the failed ones.

The task functions (:func:`retarget_clip`, :func:`contacts_clip`) run in the workers; they write their
clip atomically and return the fields of its record.
"""

from __future__ import annotations

import fnmatch
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from contrack import __version__
from contrack.contacts.stage import annotate_clip
from contrack.core.config_tree import to_dict
from contrack.core.errors import UserError
from contrack.datasets import arctic, grab
from contrack.datasets.clip import read_clip, write_clip, write_valid_clip
from contrack.datasets.dataset_index import (
    clip_name,
    failed,
    read_index,
    require_dataset,
    sha256_files,
    sha256_json,
    stage_current,
    stage_key,
    with_stage,
    write_index,
)
from contrack.experiments.batch import Counts, Outcome, Parallel, Task, run_tasks
from contrack.retarget.config import RetargetConfig, SmoothConfig
from contrack.retarget.pipeline import retarget_motion

Dataset = Literal["grab", "arctic"]


@dataclass(frozen=True)
class RetargetJob:
    """Everything a worker needs to retarget one sequence into one clip file (picklable)."""

    dataset: Dataset
    sequence: str
    root: str
    out: str
    config: RetargetConfig
    smooth: SmoothConfig | None = None
    mano: str | None = None
    frames: tuple[int, int | None] | None = None
    ground: str = "object"
    fix_left: bool = False
    force: bool = False


def find_sequences(dataset: Dataset, root: str | Path, pattern: str | None = None) -> list[str]:
    """The sequence ids under ``root`` (all, or those matching the glob ``pattern``, e.g. ``s1/*pass*``)."""
    if not Path(root).is_dir():
        raise UserError(f"{root}: --root: not a folder (expected the {dataset.upper()} dataset root)")
    ids = (grab if dataset == "grab" else arctic).list_sequences(root)
    if pattern is not None:
        ids = [s for s in ids if fnmatch.fnmatchcase(s, pattern)]
    if not ids:
        what = f"matching '{pattern}'" if pattern is not None else "at all"
        raise UserError(f"{root}: --root: no {dataset.upper()} sequences {what}")
    return ids


def _input_files(job: RetargetJob) -> list[Path]:
    if job.dataset == "grab":
        paths = [grab.resolve_sequence(job.sequence, job.root)[0]]
    else:
        paths = list(arctic.resolve_sequence(job.sequence, job.root))
    if job.mano is not None:
        mano = Path(job.mano)
        paths += sorted(mano.glob("*.pkl")) if mano.is_dir() else [mano]
    return paths


def retarget_config_hash(job: RetargetJob) -> str:
    """The hash of every setting that changes a retargeted clip (the IK tree, smoothing, reader options)."""
    return sha256_json(
        {
            "config": to_dict(job.config),
            "smooth": None if job.smooth is None else to_dict(job.smooth),
            "frames": job.frames,
            "ground": job.ground,
            "fix_left": job.fix_left,
            "force": job.force,
            "version": __version__,
        }
    )


def retarget_clip(job: RetargetJob, threads: int = 1) -> dict[str, Any]:
    """Worker task: read the sequence, retarget it, write the clip (validated, atomically); its record fields."""
    del threads  # the IK is single-threaded; the worker's library threads are already limited
    extra: dict[str, Any] = {} if job.dataset == "grab" else {"fix_left": job.fix_left}
    read: Callable[..., Any] = grab.read_grab if job.dataset == "grab" else arctic.read_arctic
    motion = read(
        job.sequence, root=job.root, mano=job.mano, frames=job.frames, ground=job.ground, force=job.force, **extra
    )
    params = {"dataset": job.dataset, "input": job.sequence, "root": job.root, "frames": job.frames}
    result = retarget_motion(motion, job.config, job.smooth, stage_params=params)
    write_valid_clip(result.clip, job.out)
    start = job.frames[0] if job.frames else 0
    return {
        "frames": motion.n_frames,
        "hands": list(motion.sides),
        "objects": [o.name for o in motion.objects],
        "frame_range": [start, start + motion.n_frames],
    }


def contacts_clip(path: str, threshold: float | None, embodiment: str | None, threads: int = 1) -> dict[str, Any]:
    """Worker task: the contacts stage on one clip file, in place (atomically)."""
    del threads
    clip, report = annotate_clip(read_clip(path), threshold=threshold, embodiment=embodiment)
    write_clip(clip, path)
    return {"source": report.source, "segment_occupancy": report.segment_occupancy}


class _Recorder:
    """Owns ``DATASET/index.json`` during a batch: each finished task updates its record and rewrites it."""

    def __init__(self, folder: Path, records: dict[str, dict[str, Any]]):
        self.folder, self.records = folder, records

    def put(self, key: str, record: dict[str, Any]) -> None:
        self.records[key] = record
        write_index(self.folder, self.records)


def failed_before(record: dict[str, Any] | None, config_hash: str, input_hash: str) -> bool:
    """Whether ``record`` failed (in the stage, not a lost worker) on these very inputs and settings."""
    return (
        record is not None
        and record.get("status") == "failed"
        and record.get("attempt") == {"config_hash": config_hash, "input_hash": input_hash}
    )


def retarget_dataset(
    dataset: Dataset,
    root: str | Path,
    out: str | Path,
    make_job: Callable[[str, str], RetargetJob],
    *,
    pattern: str | None = None,
    redo: bool = False,
    parallel: Parallel | None = None,
) -> Counts:
    """Retarget every sequence of ``root`` (matching ``pattern``) into the dataset folder ``out``.

    ``make_job(sequence, clip_path)`` builds the job of one sequence. Up-to-date clips are skipped unless
    ``redo``, and so are clips that failed on the same inputs and settings (counted as failed again, with
    their recorded error); a clip whose retargeting reruns gets its contacts stage marked stale.
    """
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    records = read_index(folder)
    tasks, skipped, still_failed = [], 0, []
    inputs: dict[str, tuple[RetargetJob, str, str]] = {}
    for sequence in find_sequences(dataset, root, pattern):
        key = clip_name(sequence)
        if key in inputs:
            raise UserError(f"{root}: sequences {inputs[key][0].sequence} and {sequence} give the same clip {key}")
        job = make_job(sequence, str((folder / key).resolve()))
        config_hash = retarget_config_hash(job)
        try:
            input_hash = sha256_files(_input_files(job))
        except (UserError, OSError):
            input_hash = ""  # reported by the task itself, with the reader's message
        inputs[key] = (job, config_hash, input_hash)
        if not redo and input_hash and stage_current(folder, records.get(key), "retarget", config_hash, input_hash):
            skipped += 1
            continue
        if not redo and input_hash and failed_before(records.get(key), config_hash, input_hash):
            still_failed.append((key, records[key]["error"]))  # the same inputs and settings fail the same way
            continue
        tasks.append(Task(key, retarget_clip, (job,)))
    recorder = _Recorder(folder, records)

    def done(outcome: Outcome) -> None:
        job, config_hash, input_hash = inputs[outcome.key]
        old = records.get(outcome.key, {})
        base = {
            "clip": outcome.key,
            "source": {"dataset": dataset, "sequence": job.sequence, "frames": list(job.frames or (0, None))},
            "frames": old.get("frames", 0),
            "hands": old.get("hands", []),
            "objects": old.get("objects", []),
            "stages": old.get("stages", {}),
        }
        if not outcome.ok:  # the clip on disk (if any) is not this configuration's: no stage is done
            record = failed({**base, "stages": {}}, outcome.error)
            if outcome.raised:  # the stage itself refused the input: the same attempt is not repeated
                record["attempt"] = {"config_hash": config_hash, "input_hash": input_hash}
            recorder.put(outcome.key, record)
            return
        value = outcome.value
        base.update(frames=value["frames"], hands=value["hands"], objects=value["objects"], status="ok", error="")
        base["source"]["frames"] = value["frame_range"]
        entry = {"config_hash": config_hash, "input_hash": input_hash, "seconds": round(outcome.seconds, 3)}
        recorder.put(outcome.key, with_stage(base, "retarget", entry))

    counts = run_tasks(
        tasks,
        done,
        parallel,
        skipped=skipped + len(still_failed),
        desc="retarget",
    )
    return counts.with_earlier_failures(still_failed)


def contacts_dataset(
    out: str | Path,
    *,
    threshold: float | None = None,
    embodiment: str | None = None,
    pattern: str | None = None,
    redo: bool = False,
    parallel: Parallel | None = None,
) -> Counts:
    """The contacts stage on every retargeted clip of the dataset ``out`` (stale or new ones; all with ``redo``).

    Clips whose retargeting failed are left out (counted neither done nor failed); clips whose contacts
    failed before are tried again.
    """
    folder = Path(out)
    records = require_dataset(folder)
    config_hash = sha256_json({"threshold": threshold, "embodiment": embodiment, "version": __version__})
    tasks, skipped = [], 0
    inputs: dict[str, str] = {}
    for key, record in records.items():
        if pattern is not None and not fnmatch.fnmatchcase(record.get("source", {}).get("sequence", key), pattern):
            continue
        retarget = record.get("stages", {}).get("retarget")
        if retarget is None:
            continue  # not retargeted (or its retargeting failed): nothing to annotate
        inputs[key] = stage_key(retarget)
        if not redo and stage_current(folder, record, "contacts", config_hash, inputs[key]):
            skipped += 1
            continue
        tasks.append(Task(key, contacts_clip, (str(folder / key), threshold, embodiment)))
    recorder = _Recorder(folder, records)

    def done(outcome: Outcome) -> None:
        record = records[outcome.key]
        if not outcome.ok:
            recorder.put(outcome.key, failed(record, outcome.error))
            return
        entry = {"config_hash": config_hash, "input_hash": inputs[outcome.key], "seconds": round(outcome.seconds, 3)}
        recorder.put(outcome.key, {**with_stage(record, "contacts", entry), "status": "ok", "error": ""})

    return run_tasks(
        tasks,
        done,
        parallel,
        skipped=skipped,
        desc="contacts",
    )


def timed(fn: Callable[[], Counts]) -> tuple[Counts, float]:
    """``fn()`` and its wall seconds."""
    t0 = time.perf_counter()
    counts = fn()
    return counts, time.perf_counter() - t0


__all__ = [
    "RetargetJob",
    "contacts_dataset",
    "contacts_clip",
    "find_sequences",
    "retarget_clip",
    "retarget_config_hash",
    "retarget_dataset",
]
