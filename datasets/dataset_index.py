"""The dataset folder: ``DATASET/clips/*.h5`` plus ``DATASET/index.json``, one record per clip.

A record (docs/datasets.md#index)::

    {"clip": "clips/s1_cubesmall_pass_1.h5",
     "source": {"dataset": "grab", "sequence": "s1/cubesmall_pass_1", "frames": [0, 360]},
     "frames": 360, "hands": ["left", "right"], "objects": ["cubesmall"],
     "status": "ok" | "failed", "error": "" | "<one line>",
     "stages": {"retarget": {"config_hash": ..., "input_hash": ..., "seconds": ...},
                "contacts": {"config_hash": ..., "input_hash": ..., "seconds": ..., "stale": true?}}}

A stage is up to date when its recorded ``config_hash`` and ``input_hash`` equal the ones the stage would
use now (and the clip file is there); a later stage's input hash is the hash of the stage before it
(:func:`stage_key`), so redoing ``retarget`` makes ``contacts`` stale. The index is rewritten atomically
(:func:`write_index`) after every finished clip by the one process that owns it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from contrack.core.atomic import write_text_atomic
from contrack.core.errors import UserError, field_error

INDEX_NAME = "index.json"
CLIPS_DIR = "clips"
FORMAT = "contrack-dataset"
VERSION = 1
STATUSES = ("ok", "failed")
STAGE_ORDER = ("retarget", "contacts")
"""The clip stages a dataset records, in pipeline order."""


def sha256_json(value: Any) -> str:
    """SHA-256 of ``value`` as canonical JSON (sorted keys): the hash of a configuration."""
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()


def sha256_files(paths: Iterable[str | Path]) -> str:
    """SHA-256 over the names and contents of ``paths`` (in the order given): the hash of a stage's inputs."""
    h = hashlib.sha256()
    for path in paths:
        p = Path(path)
        h.update(p.name.encode() + b"\0")
        with p.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def stage_key(stage: Mapping[str, Any]) -> str:
    """The hash that identifies a finished stage (its configuration and inputs): the next stage's input."""
    return sha256_json({"config_hash": stage.get("config_hash"), "input_hash": stage.get("input_hash")})


def is_dataset(path: str | Path) -> bool:
    """Whether ``path`` is a dataset folder (holds ``index.json``)."""
    return (Path(path) / INDEX_NAME).is_file()


def clip_name(sequence: str) -> str:
    """The clip file of a sequence id: ``s1/cubesmall_pass_1`` -> ``clips/s1_cubesmall_pass_1.h5``."""
    stem = sequence.strip("/").replace("/", "_").replace("\\", "_")
    return f"{CLIPS_DIR}/{stem}.h5"


def _check_record(path: Path, i: int, record: Any) -> dict[str, Any]:
    where = f"clips[{i}]"
    if not isinstance(record, dict):
        raise field_error(path, where, f"is {type(record).__name__}", "an object with clip, source, status, stages")
    clip = record.get("clip")
    if not isinstance(clip, str) or not clip.startswith(f"{CLIPS_DIR}/") or ".." in Path(clip).parts:
        raise field_error(path, f"{where}.clip", repr(clip), f"a path under {CLIPS_DIR}/")
    if record.get("status") not in STATUSES:
        raise field_error(path, f"{where}.status", repr(record.get("status")), " or ".join(STATUSES))
    stages = record.get("stages", {})
    if not isinstance(stages, dict) or not all(isinstance(s, dict) for s in stages.values()):
        raise field_error(path, f"{where}.stages", "malformed", "{stage: {config_hash, input_hash, seconds}}")
    if not isinstance(record.get("source", {}), dict):
        raise field_error(path, f"{where}.source", "malformed", "{dataset, sequence, frames}")
    return record


def read_json_index(path: Path, fmt: str) -> dict[str, Any] | None:
    """The JSON object of an index file whose ``format`` is ``fmt``; None when the file is absent.

    Raises:
        UserError: not JSON, or another format (one line naming the file and field).
    """
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise field_error(path, "index", f"not JSON ({exc})", f"a {fmt} index") from None
    if not isinstance(data, dict) or data.get("format") != fmt:
        raise field_error(path, "format", repr(data.get("format") if isinstance(data, dict) else data), fmt)
    return data


def read_index(folder: str | Path) -> dict[str, dict[str, Any]]:
    """The records of a dataset folder, by clip path; an absent index is an empty dataset.

    Raises:
        UserError: the index is not JSON or not this format (one line naming the field).
    """
    path = Path(folder) / INDEX_NAME
    data = read_json_index(path, FORMAT)
    if data is None:
        return {}
    if data.get("version") != VERSION:
        raise field_error(path, "version", repr(data.get("version")), str(VERSION))
    clips = data.get("clips")
    if not isinstance(clips, list):
        raise field_error(path, "clips", "missing or not a list", "a list of clip records")
    records = [_check_record(path, i, r) for i, r in enumerate(clips)]
    return {r["clip"]: r for r in records}


def write_index(folder: str | Path, records: Mapping[str, Mapping[str, Any]]) -> Path:
    """Write the index atomically (records sorted by clip path)."""
    payload = {"format": FORMAT, "version": VERSION, "clips": [records[k] for k in sorted(records)]}
    return write_text_atomic(Path(folder) / INDEX_NAME, json.dumps(payload, indent=1) + "\n")


def require_dataset(folder: str | Path) -> dict[str, dict[str, Any]]:
    """The records of an existing dataset folder; a folder without an index is one clear error."""
    if not is_dataset(folder):
        raise UserError(f"{folder}: not a dataset folder (no {INDEX_NAME}; make one with contrack retarget ... --out)")
    return read_index(folder)


def stage_current(
    folder: str | Path, record: Mapping[str, Any] | None, stage: str, config_hash: str, input_hash: str
) -> bool:
    """Whether ``stage`` of ``record`` is done with these hashes, not stale, and its clip file is there."""
    if record is None or record.get("status") != "ok":
        return False
    done = record.get("stages", {}).get(stage)
    return (
        done is not None
        and not done.get("stale", False)
        and done.get("config_hash") == config_hash
        and done.get("input_hash") == input_hash
        and (Path(folder) / record["clip"]).is_file()
    )


def with_stage(record: Mapping[str, Any], stage: str, entry: Mapping[str, Any]) -> dict[str, Any]:
    """``record`` with ``stage`` set to ``entry`` and every later stage marked stale (its input changed)."""
    stages = {name: dict(value) for name, value in record.get("stages", {}).items()}
    stages[stage] = dict(entry)
    later = STAGE_ORDER[STAGE_ORDER.index(stage) + 1 :] if stage in STAGE_ORDER else ()
    for name in later:
        if name in stages and stages[name].get("input_hash") != stage_key(entry):
            stages[name]["stale"] = True
    return {**record, "stages": stages}


def failed(record: Mapping[str, Any], error: str) -> dict[str, Any]:
    """``record`` marked failed with a one-line ``error``."""
    return {**record, "status": "failed", "error": one_line(error)}


def one_line(text: str) -> str:
    """The last non-empty line of ``text`` (an error message, a Ray traceback), stripped."""
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return lines[-1] if lines else "unknown error"


__all__ = [
    "CLIPS_DIR",
    "INDEX_NAME",
    "STAGE_ORDER",
    "clip_name",
    "failed",
    "is_dataset",
    "one_line",
    "read_index",
    "read_json_index",
    "require_dataset",
    "sha256_files",
    "sha256_json",
    "stage_current",
    "stage_key",
    "with_stage",
    "write_index",
]
