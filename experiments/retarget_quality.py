"""``contrack bench retarget-quality``: how plausible a reference is, before and after the object terms.

Per clip file, two versions of its robot motion, measured the same way:

* a clip **without human data** (the release clips): the clip as given (before) and :func:`refine_clip`
  (after);
* a clip **with a human/ group** (written by ``contrack retarget``; the synthetic GRAB / ARCTIC data of
  ``contrack synth``): the human motion read back from the clip and retargeted again with ``--no-object``
  (before) and object-aware (after), same settings otherwise.

Figures per version: penetration median / max against the meshes (the fcl meter) and the hulls (what
the simulator collides), kinematic contact P / R / F1 (link groups within 5 mm vs the contact annotation:
the clip's for ``refine``, the human's 5 mm contacts for retargeting), palm and fingertip error against
the targets, frames/s of the per-frame IK (the solve alone, on this machine), the convergence fraction,
and the zero-residual replay in simulation (:func:`contrack.evaluation.replay.replay_clip`, unless
``replay=False``). A retargeted version goes through the contacts stage first (same human contacts for
both), so the replay scores its contacts too.

It runs the retarget stage, the contacts stage and the evaluation's replay together, so it lives here, in
the experiments layer above all three (``docs/pipeline.md#layers``).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from contrack.contacts.stage import annotate_clip
from contrack.core.errors import UserError
from contrack.core.versions import physics_versions
from contrack.datasets.clip import Clip, read_clip, write_clip
from contrack.datasets.human_motion import HandMotion, HumanMotion, ObjectMotion
from contrack.evaluation.replay import replay_clip
from contrack.retarget.config import RetargetConfig
from contrack.retarget.diagnostics import RetargetDiagnostics
from contrack.retarget.pipeline import retarget_motion
from contrack.retarget.refine import refine_clip, refine_config
from contrack.retarget.smooth import SmoothConfig

TARGET_MEDIAN_MM = 1.0
TARGET_MAX_MM = 5.0
TARGET_FPS = 300.0

REPLAY_KEYS = (
    "progress",
    "success_rate",
    "obj_pos_err_m",
    "obj_rot_err_rad",
    "contact_precision",
    "contact_recall",
    "contact_f1",
)


def has_human(clip: Clip) -> bool:
    return all(f"{h}/keypoints" in clip.human and f"{h}/wrist_pos" in clip.human for h in range(clip.num_hands))


def motion_from_clip(clip: Clip) -> tuple[HumanMotion, np.ndarray | None]:
    """The human motion stored in a retargeted clip's ``human/`` group, and its vertex segments."""
    hands = []
    for h, side in enumerate(clip.sides):
        g = clip.human
        rot = Rotation.from_quat(np.asarray(g[f"{h}/wrist_quat_xyzw"], np.float64)).as_matrix()
        verts = g.get(f"{h}/vertices")
        hands.append(
            HandMotion(
                side,
                np.asarray(g[f"{h}/keypoints"], np.float64),
                np.asarray(g[f"{h}/wrist_pos"], np.float64),
                rot,
                vertices=None if verts is None else np.asarray(verts, np.float64),
            )
        )
    objects = [
        ObjectMotion(
            o.name or f"object_{i}",
            o.vertices.astype(np.float64),
            o.faces.astype(np.int64),
            o.translations.astype(np.float64),
            o.orientations_xyzw.astype(np.float64),
        )
        for i, o in enumerate(clip.objects)
    ]
    meta = clip.meta
    motion = HumanMotion(
        fps=clip.frame_rate,
        source=meta.source_dataset if meta else "",
        sequence_id=clip.name,
        frame_range=(0, clip.num_frames),
        hands=hands,
        objects=objects,
        articulations=dict(clip.articulations),
        meta={"file": str(clip.source_path)},
    )
    seg = clip.human.get("vertex_segment")
    return motion, None if seg is None else np.asarray(seg)


def version_figures(diag: RetargetDiagnostics, seconds: float | None) -> dict[str, Any]:
    """The kinematic figures of one version of a clip's motion."""
    s = diag.summary()
    keys = (
        "penetration_mm_median",
        "penetration_mm_max",
        "hull_penetration_mm_median",
        "hull_penetration_mm_max",
        "frames_penetrating_over_5mm",
        "contact_precision",
        "contact_recall",
        "contact_f1",
        "tip_err_mm_median",
        "tip_err_mm_p95",
        "wrist_pos_err_mm_median",
        "wrist_rot_err_deg_median",
        "ik_converged_fraction",
    )
    out: dict[str, Any] = {k: s[k] for k in keys}
    out["frames_per_second"] = None if not seconds else s["frames"] / seconds
    return out


def _replayed(replay: bool, clip: Clip, folder: Path, name: str) -> dict[str, Any]:
    if not replay:
        return {}
    if clip.contacts is None and clip.link_contacts is None and "0/vertices" in clip.human:
        clip = annotate_clip(clip)[0]  # the contacts stage, so that the replay scores contacts too
    path = folder / f"{name}.h5"
    write_clip(clip, path)
    metrics = replay_clip(path)
    return {f"replay_{k}": metrics.get(k) for k in REPLAY_KEYS}


def bench_clip(
    path: Path, replay: bool, smooth: SmoothConfig | None, say: Callable[[str], None], folder: Path
) -> dict[str, Any]:
    """Before / after figures of one clip file."""
    clip = read_clip(path)
    if has_human(clip):
        mode = "retarget"
        motion, seg = motion_from_clip(clip)
        cfg = RetargetConfig()
        runs: dict[str, tuple[Clip, RetargetDiagnostics, float | None]] = {}
        for label, config in (("before", cfg.replace(object_aware=False)), ("after", cfg)):
            say(f"{path.name}: retarget {'--no-object' if label == 'before' else 'object-aware'} ...")
            retargeted = retarget_motion(motion, config, smooth, vertex_segment=seg)
            runs[label] = (retargeted.clip, retargeted.diagnostics, retargeted.solution.seconds)
    else:
        mode = "refine"
        say(f"{path.name}: refine ...")
        tic = time.perf_counter()
        refined = refine_clip(clip, refine_config(), smooth)
        say(f"  {time.perf_counter() - tic:.1f} s")
        runs = {
            "before": (clip, refined.before, None),
            "after": (refined.clip, refined.after, refined.solution.seconds),
        }
    row: dict[str, Any] = {"clip": path.name, "mode": mode, "frames": clip.num_frames, "hands": clip.sides}
    for label, (version, diag, seconds) in runs.items():
        say(f"  {label}: replay ..." if replay else f"  {label}")
        row[label] = {**version_figures(diag, seconds), **_replayed(replay, version, folder, label)}
    return row


def _median(rows: list[dict[str, Any]], side: str, key: str) -> float | None:
    values = [r[side][key] for r in rows if r[side].get(key) is not None]
    return float(np.median(values)) if values else None


def run_quality_bench(
    clips: Sequence[Path],
    replay: bool = True,
    log: Callable[[str], None] | None = None,
    smooth: bool = False,
) -> dict[str, Any]:
    """The whole benchmark; returns the JSON record (see the module docstring)."""
    say = log or (lambda _line: None)
    for path in clips:
        if not Path(path).is_file():
            raise UserError(f"{path}: clip file not found (expected an .h5 clip file)")
    rows = []
    with tempfile.TemporaryDirectory(prefix="contrack-quality-") as tmp:
        for i, path in enumerate(clips):
            folder = Path(tmp) / str(i)
            folder.mkdir()
            rows.append(bench_clip(Path(path), replay, SmoothConfig() if smooth else None, say, folder))
    summary: dict[str, Any] = {}
    for side in ("before", "after"):
        for key in (
            "penetration_mm_median",
            "penetration_mm_max",
            "hull_penetration_mm_max",
            "contact_f1",
            "frames_per_second",
            "replay_progress",
        ):
            summary[f"{side}_{key}_median_over_clips"] = _median(rows, side, key)
    after = [r["after"] for r in rows]
    f1_kept = [
        r["after"]["contact_f1"] >= r["before"]["contact_f1"]
        for r in rows
        if r["after"]["contact_f1"] is not None and r["before"]["contact_f1"] is not None
    ]
    progress_up = [
        r["after"]["replay_progress"] > r["before"]["replay_progress"]
        for r in rows
        if r["after"].get("replay_progress") is not None
    ]
    return {
        "clips": rows,
        **summary,
        "meets_median_target": all(a["penetration_mm_median"] <= TARGET_MEDIAN_MM for a in after),
        "meets_max_target": all(a["penetration_mm_max"] <= TARGET_MAX_MM for a in after),
        "contact_f1_not_lower": f"{sum(f1_kept)}/{len(f1_kept)}",
        "replay_progress_up": f"{sum(progress_up)}/{len(progress_up)}" if progress_up else None,
        "fps_ratio_after_over_before": _fps_ratio(rows),
        "smooth": smooth,
        **physics_versions(),
    }


def _fps_ratio(rows: list[dict[str, Any]]) -> float | None:
    pairs = [
        (r["after"]["frames_per_second"], r["before"]["frames_per_second"])
        for r in rows
        if r["after"]["frames_per_second"] and r["before"]["frames_per_second"]
    ]
    return float(np.median([a / b for a, b in pairs])) if pairs else None


__all__ = ["bench_clip", "has_human", "motion_from_clip", "run_quality_bench", "version_figures"]
