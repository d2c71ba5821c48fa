"""What a dataset folder holds: ``contrack stats DATASET`` (a row per clip plus totals) and ``contrack
inspect DATASET`` (every clip's status, stages and validation; a summary of the failures).

Rows come from the index (status, frames, stages) and, for clips that are ``ok``, from the clip file
(:func:`contrack.datasets.stats.clip_stats`: the Table-1 columns).
"""

from __future__ import annotations

import csv
import io
from collections import Counter
from pathlib import Path
from typing import Any

from contrack.core.errors import UserError
from contrack.datasets.clip import read_clip
from contrack.datasets.dataset_index import STAGE_ORDER, require_dataset
from contrack.datasets.stats import clip_stats
from contrack.datasets.validate import validate_clip_file

STAT_COLUMNS = ("duration_s", "hands", "articulated", "max_disp_m", "end2end_rot_rad", "contact_occ")
"""The Table-1 columns of a row (:class:`contrack.datasets.stats.ClipStats`)."""


def stage_state(record: dict[str, Any], stage: str) -> str:
    """``done``, ``stale`` or ``missing`` for one stage of a record."""
    entry = record.get("stages", {}).get(stage)
    if entry is None:
        return "missing"
    return "stale" if entry.get("stale") else "done"


def dataset_rows(folder: str | Path) -> list[dict[str, Any]]:
    """One row per clip of the dataset: index fields, stage states, and the Table-1 columns of ok clips."""
    folder = Path(folder)
    rows = []
    for key, record in require_dataset(folder).items():
        row: dict[str, Any] = {
            "clip": key,
            "sequence": record.get("source", {}).get("sequence", ""),
            "status": record["status"],
            "frames": record.get("frames", 0),
            **{stage: stage_state(record, stage) for stage in STAGE_ORDER},
            **dict.fromkeys(STAT_COLUMNS),
            "error": record.get("error", ""),
        }
        if record["status"] == "ok":
            try:
                stats = clip_stats(read_clip(folder / key)).as_dict()
                row.update({c: stats[c] for c in STAT_COLUMNS})
            except (UserError, OSError) as exc:
                row.update(status="failed", error=f"clip file: {str(exc).splitlines()[0]}")
        rows.append(row)
    return rows


def dataset_totals(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Totals over the rows: clips, ok / failed, frames, duration, bimanual clips, mean contact occupancy."""
    ok = [r for r in rows if r["status"] == "ok"]
    occ = [r["contact_occ"] for r in ok if r["contact_occ"] is not None]
    return {
        "clips": len(rows),
        "ok": len(ok),
        "failed": len(rows) - len(ok),
        "frames": sum(int(r["frames"]) for r in ok),
        "duration_s": sum(float(r["duration_s"]) for r in ok),
        "bimanual": sum(r["hands"] == "bimanual" for r in ok),
        "contacts_done": sum(r["contacts"] == "done" for r in ok),
        "mean_contact_occ": sum(occ) / len(occ) if occ else None,
    }


def rows_csv(rows: list[dict[str, Any]]) -> str:
    """The rows as CSV (header first), the totals as a last row named ``TOTAL``."""
    buf = io.StringIO()
    fields = list(rows[0]) if rows else ["clip"]
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    totals = dataset_totals(rows)
    writer.writerow(
        dict.fromkeys(fields, "")
        | {"clip": "TOTAL", "status": f"{totals['ok']} ok / {totals['failed']} failed", "frames": totals["frames"]}
        | {"duration_s": totals["duration_s"], "contact_occ": totals["mean_contact_occ"]}
    )
    return buf.getvalue()


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def format_rows(rows: list[dict[str, Any]]) -> str:
    """A fixed-width table of the rows and a totals line."""
    header = ("clip", "status", "frames", *STAGE_ORDER, "time (s)", "hand", "max disp (m)", "rot (rad)", "occ.")
    body = [
        (
            r["clip"],
            r["status"],
            str(r["frames"]),
            *(r[s] for s in STAGE_ORDER),
            _fmt(r["duration_s"], 2),
            _fmt(r["hands"]),
            _fmt(r["max_disp_m"]),
            _fmt(r["end2end_rot_rad"]),
            _fmt(r["contact_occ"]),
        )
        for r in rows
    ]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths)), "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths)) for b in body]
    t = dataset_totals(rows)
    lines.append(
        f"total: {t['clips']} clips, {t['ok']} ok, {t['failed']} failed; {t['frames']} frames, "
        f"{t['duration_s']:.1f} s, {t['bimanual']} bimanual, contacts on {t['contacts_done']}, "
        f"mean contact occupancy {_fmt(t['mean_contact_occ'])}"
    )
    return "\n".join(lines)


def inspect_dataset(folder: str | Path) -> dict[str, Any]:
    """Every clip: status, stages, frames, hands, objects, and (for ok clips) the full validation of its file;
    plus the failures grouped by message."""
    folder = Path(folder)
    clips = []
    for key, record in require_dataset(folder).items():
        entry: dict[str, Any] = {
            "clip": key,
            "sequence": record.get("source", {}).get("sequence", ""),
            "status": record["status"],
            "error": record.get("error", ""),
            "frames": record.get("frames", 0),
            "hands": record.get("hands", []),
            "objects": record.get("objects", []),
            "stages": {s: stage_state(record, s) for s in STAGE_ORDER},
            "problems": [],
        }
        if record["status"] == "ok":
            path = folder / key
            problems = validate_clip_file(path) if path.is_file() else ["file missing"]
            if problems:
                entry.update(status="invalid", problems=[str(p) for p in problems])
        clips.append(entry)
    errors = Counter(c["error"] or "clip file invalid" for c in clips if c["status"] != "ok")
    return {
        "dataset": str(folder),
        "clips": clips,
        "ok": sum(c["status"] == "ok" for c in clips),
        "failed": sum(c["status"] != "ok" for c in clips),
        "failures": [{"error": e, "clips": n} for e, n in errors.most_common()],
    }


def format_inspection(report: dict[str, Any]) -> str:
    """Text of :func:`inspect_dataset`: a line per clip, then the failures."""
    lines = [f"dataset {report['dataset']}: {len(report['clips'])} clips, {report['ok']} ok, {report['failed']} failed"]
    for c in report["clips"]:
        stages = ", ".join(f"{s} {state}" for s, state in c["stages"].items())
        what = f"{c['frames']} frames, {'+'.join(c['hands']) or '-'}, {','.join(c['objects']) or '-'}"
        lines.append(f"  {c['clip']}: {c['status']} ({what}; {stages})")
        lines += [f"      {p}" for p in c["problems"]]
        if c["error"]:
            lines.append(f"      error: {c['error']}")
    if report["failures"]:
        lines.append("failures:")
        lines += [f"  {f['clips']} x {f['error']}" for f in report["failures"]]
    return "\n".join(lines)


__all__ = [
    "dataset_rows",
    "dataset_totals",
    "format_inspection",
    "format_rows",
    "inspect_dataset",
    "rows_csv",
    "stage_state",
]
