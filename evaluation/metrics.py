"""Evaluation metrics (docs/evaluation.md#metrics; paper Sec. 4.2-4.3).

Per episode (:func:`episode_metrics`, from an :class:`EpisodeRecord` of the frames 0, 1, ... it scored):

* ``tau``: the first frame where some object is more than 0.10 m or 1.00 rad from its reference, else
  ``T - 1``; ``success`` = ``tau == T - 1``; ``progress`` = ``tau / (T - 1)``;
* ``obj_pos_err_m`` / ``obj_rot_err_rad``: mean over frames ``0..tau`` and objects;
* ``arm_err_rad`` / ``finger_err_rad``: mean absolute joint error over frames ``0..tau`` (7 arm, 12 finger
  joints per hand, all hands);
* contact precision / recall / F1 from one confusion matrix of simulated vs reference link contacts over
  (t <= tau, object, hand, link); with no predicted contact precision is 0, with no reference contact
  recall is 0, and with neither all three are undefined (NaN; ``null`` in JSON, ``n/a`` in tables);
* ``contact_pt_err_m``: mean ``|y_sim - y_ref|`` (object frame) over matched events (both flags 1);
  NaN when there is none.

:func:`aggregate` reports mean and std over episodes (and :func:`aggregate_results` over clips), with the
JSON keys (docs/evaluation.md#json-output): ``progress``, ``success_rate``, ``obj_pos_err_m``, ``obj_rot_err_rad``,
``arm_err_rad``, ``finger_err_rad``, ``contact_precision``, ``contact_recall``, ``contact_f1``,
``contact_pt_err_m``, plus ``clip``, ``method``, ``episodes`` (stds as ``<key>_std``). Undefined values
are left out of the mean and std, ``<key>_n`` says over how many episodes (clips) each was defined, and
a metric defined nowhere is ``null``.

Pure computations on recorded arrays; the episodes they read come from the one episode runner,
:func:`contrack.evaluation.episodes.run_episodes`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

POS_THRESHOLD = 0.10
ROT_THRESHOLD = 1.00

METRIC_KEYS = (
    "progress",
    "success_rate",
    "obj_pos_err_m",
    "obj_rot_err_rad",
    "arm_err_rad",
    "finger_err_rad",
    "contact_precision",
    "contact_recall",
    "contact_f1",
    "contact_pt_err_m",
)
"""The JSON metric keys (docs/evaluation.md#json-output), in output order."""


@dataclass
class EpisodeRecord:
    """What one episode scored, one row per step (frames 0, 1, ..., in order).

    Shapes: S recorded steps, O objects, H hands, L link groups.

    Attributes:
        num_frames: T, the clip length at the action rate.
        frames: (S,) the reference frame each step was scored against.
        obj_pos_err: (S, O) object position error (m).
        obj_rot_err: (S, O) object rotation error (rad).
        arm_err / finger_err: (S,) mean absolute joint error (rad) over all hands' arm / finger joints.
        sim_contact / ref_contact: (S, O, H, L) bool.
        sim_points / ref_points: (S, O, H, L, 3) object-frame points.
    """

    num_frames: int
    frames: np.ndarray
    obj_pos_err: np.ndarray
    obj_rot_err: np.ndarray
    arm_err: np.ndarray
    finger_err: np.ndarray
    sim_contact: np.ndarray
    ref_contact: np.ndarray
    sim_points: np.ndarray
    ref_points: np.ndarray


@dataclass
class EpisodeMetrics:
    """The metrics of one episode (see the module docstring)."""

    tau: int
    success: bool
    progress: float
    obj_pos_err_m: float
    obj_rot_err_rad: float
    arm_err_rad: float
    finger_err_rad: float
    contact_precision: float
    contact_recall: float
    contact_f1: float
    contact_pt_err_m: float
    tp: int
    fp: int
    fn: int


def first_break(
    obj_pos_err: np.ndarray, obj_rot_err: np.ndarray, pos_thr: float = POS_THRESHOLD, rot_thr: float = ROT_THRESHOLD
) -> int | None:
    """Index of the first row where some object breaks a threshold, or None."""
    broken = (np.asarray(obj_pos_err) > pos_thr).any(axis=1) | (np.asarray(obj_rot_err) > rot_thr).any(axis=1)
    idx = np.flatnonzero(broken)
    return int(idx[0]) if idx.size else None


def _ratio(num: float, den: float, empty: float) -> float:
    return float(num / den) if den > 0 else empty


def contact_scores(sim: np.ndarray, ref: np.ndarray) -> tuple[int, int, int, float, float, float]:
    """(tp, fp, fn, precision, recall, f1) of one confusion matrix over all entries (NaN scores when both are empty)."""
    sim, ref = np.asarray(sim, bool), np.asarray(ref, bool)
    tp = int(np.sum(sim & ref))
    fp = int(np.sum(sim & ~ref))
    fn = int(np.sum(~sim & ref))
    if tp + fp + fn == 0:  # no reference and no simulated contact: nothing to score
        return tp, fp, fn, float("nan"), float("nan"), float("nan")
    precision = _ratio(tp, tp + fp, 0.0)
    recall = _ratio(tp, tp + fn, 0.0)
    f1 = _ratio(2 * precision * recall, precision + recall, 0.0)
    return tp, fp, fn, precision, recall, f1


def episode_metrics(
    rec: EpisodeRecord, pos_thr: float = POS_THRESHOLD, rot_thr: float = ROT_THRESHOLD
) -> EpisodeMetrics:
    """Metrics of one episode recorded from frame 0 (see the module docstring)."""
    t_last = rec.num_frames - 1
    n = len(rec.frames)
    brk = first_break(rec.obj_pos_err, rec.obj_rot_err, pos_thr, rot_thr)
    if brk is not None:
        tau_row = brk
        tau = int(rec.frames[brk])
    else:
        tau_row = n - 1
        # an episode that stopped early without a recorded break (e.g. a physics failure) ends where it stopped
        tau = int(rec.frames[-1]) if n else 0
        if n and int(rec.frames[-1]) >= t_last:
            tau = t_last
    rows = slice(0, tau_row + 1)
    tp, fp, fn, p, r, f1 = contact_scores(rec.sim_contact[rows], rec.ref_contact[rows])
    matched = rec.sim_contact[rows] & rec.ref_contact[rows]
    if matched.any():
        d = np.linalg.norm(rec.sim_points[rows] - rec.ref_points[rows], axis=-1)
        pt_err = float(d[matched].mean())
    else:
        pt_err = float("nan")
    return EpisodeMetrics(
        tau=tau,
        success=tau == t_last,
        progress=tau / t_last if t_last > 0 else 1.0,
        obj_pos_err_m=float(np.mean(rec.obj_pos_err[rows])),
        obj_rot_err_rad=float(np.mean(rec.obj_rot_err[rows])),
        arm_err_rad=float(np.mean(rec.arm_err[rows])),
        finger_err_rad=float(np.mean(rec.finger_err[rows])),
        contact_precision=p,
        contact_recall=r,
        contact_f1=f1,
        contact_pt_err_m=pt_err,
        tp=tp,
        fp=fp,
        fn=fn,
    )


def _clean(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def aggregate(episodes: list[EpisodeMetrics], clip: str = "", method: str = "") -> dict:
    """One JSON object: mean (and ``_std``) of every metric over the episodes."""
    table = {
        "progress": [e.progress for e in episodes],
        "success_rate": [float(e.success) for e in episodes],
        "obj_pos_err_m": [e.obj_pos_err_m for e in episodes],
        "obj_rot_err_rad": [e.obj_rot_err_rad for e in episodes],
        "arm_err_rad": [e.arm_err_rad for e in episodes],
        "finger_err_rad": [e.finger_err_rad for e in episodes],
        "contact_precision": [e.contact_precision for e in episodes],
        "contact_recall": [e.contact_recall for e in episodes],
        "contact_f1": [e.contact_f1 for e in episodes],
        "contact_pt_err_m": [e.contact_pt_err_m for e in episodes],
    }
    out: dict = {"clip": clip, "method": method, "episodes": len(episodes)}
    return {**out, **_summaries({key: table[key] for key in METRIC_KEYS})}


def _summaries(table: Mapping[str, Sequence[float | None]]) -> dict:
    """``key``, ``key_std`` (None where no value is defined) and ``key_n`` (defined values) per key.

    Keys come in blocks (all means, then all stds, then all counts), as the JSON files list them.
    """
    means, stds, counts = {}, {}, {}
    for key, column in table.items():
        values = np.array([np.nan if v is None else v for v in column], dtype=np.float64)
        finite = values[np.isfinite(values)]
        means[key] = _clean(float(finite.mean())) if finite.size else None
        stds[f"{key}_std"] = _clean(float(finite.std())) if finite.size else None
        counts[f"{key}_n"] = int(finite.size)
    return {**means, **stds, **counts}


def aggregate_results(results: list[dict], method: str = "") -> dict:
    """Mean and std over clips of per-clip results of :func:`aggregate` (``clip`` = "all")."""
    out: dict = {
        "clip": "all",
        "method": method or (results[0]["method"] if results else ""),
        "episodes": int(sum(r["episodes"] for r in results)),
    }
    return {**out, **_summaries({key: [r.get(key) for r in results] for key in METRIC_KEYS})}


def format_metric(
    value: float | None, std: float | None = None, defined: int | None = None, total: int | None = None
) -> str:
    """``0.8123 ± 0.0100``; ``n/a`` when undefined; ``(k of n)`` when only ``defined`` of ``total`` values were."""
    if value is None or not np.isfinite(value):
        return "n/a"
    text = f"{value:.4f}" + ("" if std is None or not np.isfinite(std) else f" ± {std:.4f}")
    return text + (f" ({defined} of {total})" if defined is not None and total is not None and defined < total else "")


def metrics_dict(m: EpisodeMetrics) -> dict:
    return {k: (_clean(v) if isinstance(v, float) else v) for k, v in asdict(m).items()}
