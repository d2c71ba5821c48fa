"""Result tables in the shape of the paper's (main and ablation tables): mean +- std per method.

Rows are methods or variants; the columns are the paper's (:data:`COLUMNS`); each cell is the mean and
standard deviation over that row's runs (clips x seeds), the best value of a column in bold. A run whose
metric is undefined (``null``, e.g. contact F1 of an episode without any contact) is left out of that
cell, which then says over how many runs it was defined (``0.812 ± 0.010 (2 of 3)``); ``n/a`` when none.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: (metric key, column header, higher is better)
COLUMNS = (
    ("progress", "Progress ↑", True),
    ("obj_pos_err_m", "Obj pos (m) ↓", False),
    ("obj_rot_err_rad", "Obj rot (rad) ↓", False),
    ("finger_err_rad", "Finger err (rad) ↓", False),
    ("contact_f1", "Contact F1 ↑", True),
    ("contact_pt_err_m", "Contact pt (m) ↓", False),
)
EXTRA_KEYS = ("success_rate", "arm_err_rad", "contact_precision", "contact_recall")


def aggregate(results: list[dict[str, Any]], key: str = "variant") -> dict[str, dict[str, float]]:
    """Per row (``result[key]``): mean and std over its runs (seeds x clips) of each metric in ``result["metrics"]``."""
    out: dict[str, dict[str, float]] = {}
    for variant in dict.fromkeys(r[key] for r in results):
        runs = [r for r in results if r[key] == variant]
        agg: dict[str, float] = {"runs": len(runs)}
        for metric in [c[0] for c in COLUMNS] + list(EXTRA_KEYS):
            vals = np.array([_num(r["metrics"].get(metric)) for r in runs], dtype=np.float64)
            vals = vals[np.isfinite(vals)]
            agg[metric] = float(vals.mean()) if vals.size else float("nan")
            agg[f"{metric}_std"] = float(vals.std()) if vals.size else float("nan")
            agg[f"{metric}_n"] = int(vals.size)
        out[variant] = agg
    return out


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def _cell(mean: float, std: float, bold: bool, defined: float | None = None, runs: int | None = None) -> str:
    if not math.isfinite(mean):
        return "n/a"
    text = f"**{mean:.3f}** ± {std:.3f}" if bold else f"{mean:.3f} ± {std:.3f}"
    return text + (f" ({defined} of {runs})" if defined is not None and runs is not None and defined < runs else "")


def markdown_table(
    group: str,
    rows: list[str],
    table: dict[str, dict[str, float]],
    labels: dict[str, str] | None = None,
    what: str = "seeds x clips",
) -> list[str]:
    """One markdown table (title ``group``) of ``rows`` of an :func:`aggregate` table, best values in bold."""
    labels = labels or {}
    lines = [
        f"## {group}",
        "",
        "| " + ("Variant" if what == "seeds x clips" else "Method") + " | " + " | ".join(c[1] for c in COLUMNS) + " |",
        "|---|" + "---|" * len(COLUMNS),
    ]
    best = {}
    for key, _, higher in COLUMNS:
        vals = [table[v][key] for v in rows if math.isfinite(table[v][key])]
        best[key] = (max(vals) if higher else min(vals)) if len(vals) > 1 else None
    for v in rows:
        cells = [
            _cell(
                table[v][k],
                table[v][f"{k}_std"],
                best[k] is not None and table[v][k] == best[k],
                table[v].get(f"{k}_n"),
                int(table[v]["runs"]),
            )
            for k, _, _ in COLUMNS
        ]
        lines.append(f"| {labels.get(v, v)} | " + " | ".join(cells) + " |")
    runs = {table[v]["runs"] for v in rows}
    lines += ["", f"mean ± std over {'/'.join(str(int(r)) for r in sorted(runs))} runs ({what}) per row.", ""]
    return lines
