"""The retarget stage end to end: :class:`HumanMotion` in, a clip file's :class:`Clip` out.

Steps (:func:`retarget_motion`):

1. check every hand (shapes, finite values) and estimate the hand scale (or take ``config.hand_scale``);
2. robot targets from the human hands (:func:`contrack.retarget.human_map.targets_from_human`);
3. arm bases by the reach rule (:func:`contrack.retarget.placement.place_bases`);
4. per-frame IK (mink or placo) and, with ``smooth``, the whole-clip program (kept only when it lowers
   the program's objective);
5. diagnostics, including the hand-object penetration depth;
6. the clip: ``qpos`` (float32, within limits), ``base_translation``, ``is_rhand``, ``fps``, object tracks
   and meshes, articulations, ``human/`` (keypoints, wrist pose, vertices, MANO parameters,
   ``vertex_segment``), ``robot/`` (joint names, targets, alignment, scale, ``diagnostics/*``) and
   ``meta`` with the stage record.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from contrack.core.errors import UserError
from contrack.datasets.clip import Clip, ClipMeta, ObjectTrack
from contrack.datasets.human_motion import HumanMotion
from contrack.human.segments import vertex_segments
from contrack.retarget.config import RetargetConfig
from contrack.retarget.diagnostics import RetargetDiagnostics, compute_diagnostics
from contrack.retarget.human_map import check_human_hand, estimate_hand_scale, palm_alignment, targets_from_human
from contrack.retarget.ik import IKSolution, clip_to_limits
from contrack.retarget.placement import Placement, place_bases
from contrack.retarget.smooth import SmoothConfig, SmoothResult, smooth_clip
from contrack.retarget.solvers import make_retargeter
from contrack.retarget.targets import HandTargets, check_targets
from contrack.robot.spec import model_joint_names, side_of, urdf_joint_names

Log = Callable[[str], None]


@dataclass(frozen=True)
class RetargetResult:
    """Everything the stage produced; :attr:`clip` is what gets written."""

    clip: Clip
    targets: HandTargets
    solution: IKSolution
    diagnostics: RetargetDiagnostics
    placement: Placement
    hand_scale: float
    smooth: SmoothResult | None


def _human_group(motion: HumanMotion) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for h, hand in enumerate(motion.hands):
        out[f"{h}/keypoints"] = np.asarray(hand.keypoints, np.float32)
        out[f"{h}/wrist_pos"] = np.asarray(hand.wrist_position, np.float32)
        out[f"{h}/wrist_quat_xyzw"] = np.asarray(hand.wrist_quat_xyzw, np.float32)
        if hand.vertices is not None:
            out[f"{h}/vertices"] = np.asarray(hand.vertices, np.float32)
        for key, value in (hand.mano_params or {}).items():
            a = np.asarray(value)
            out[f"{h}/mano/{key}"] = a.astype(np.uint8) if a.dtype == bool else a
    models = [hand.mano_model for hand in motion.hands if hand.mano_model is not None]
    if models:
        out["vertex_segment"] = vertex_segments(models[-1]).astype(np.int8)
    return out


def _objects(motion: HumanMotion) -> list[ObjectTrack]:
    return [
        ObjectTrack(o.translations, o.orientations_xyzw, o.vertices, o.faces, log_path=f"object/{o.name}")
        for o in motion.objects
    ]


def retarget_motion(
    motion: HumanMotion,
    config: RetargetConfig | None = None,
    smooth: SmoothConfig | None = None,
    log: Log | None = None,
    stage_params: dict[str, Any] | None = None,
) -> RetargetResult:
    """Retarget ``motion`` onto the xArm7 + XHAND1 arms (see the module docstring).

    Args:
        motion: the human hands and objects (one or two hands, at most one per side).
        config: IK, mapping and placement settings.
        smooth: run the whole-clip program with these settings (None: per-frame result only).
        log: called with progress lines.
        stage_params: extra entries for the clip's stage record (e.g. the input file).
    """
    cfg = config or RetargetConfig()
    say = log or (lambda _line: None)
    where = motion.meta.get("file", motion.sequence_id) if isinstance(motion.meta, dict) else motion.sequence_id
    if not motion.hands:
        raise UserError(f"{where}: no hands in the sequence (expected one or two)")
    sides = [hand.side for hand in motion.hands]
    if len(set(sides)) != len(sides):
        raise UserError(f"{where}: hands {sides} (expected at most one left and one right hand)")
    is_rhand = [1 if s == "right" else 0 for s in sides]
    for hand in motion.hands:
        check_human_hand(f"{where} ({hand.side} hand)", hand.keypoints, hand.wrist_position, hand.wrist_rotation)

    keypoints = [hand.keypoints for hand in motion.hands]
    scale = cfg.hand_scale if cfg.hand_scale is not None else estimate_hand_scale(keypoints)
    alignment = [palm_alignment(hand.keypoints, hand.wrist_rotation) for hand in motion.hands]
    targets = targets_from_human(
        keypoints,
        [h.wrist_position for h in motion.hands],
        [h.wrist_rotation for h in motion.hands],
        scale,
        cfg.palm_offset,
        alignment,
    )
    targets = check_targets(targets, len(sides), where)
    placement = place_bases(is_rhand, targets.palm_pos, cfg.base_y, cfg.reach_min, cfg.reach_max)
    for h, moved in enumerate(placement.moved):
        if moved:
            say(
                f"{sides[h]} arm base moved {placement.shift[h]:.3f} m to "
                f"{np.round(placement.base_translation[h], 3).tolist()} so the wrist track is reachable"
            )
    say(
        f"hand scale {scale:.3f}; retargeting {motion.n_frames} frames at {motion.fps:g} fps "
        f"({', '.join(sides)}) with {cfg.solver} ..."
    )

    ik = make_retargeter(is_rhand, placement.base_translation, motion.fps, cfg)
    solution = ik.solve(targets, progress=lambda t, T: say(f"  frame {t}/{T}") if t == T or t % 200 == 1 else None)
    say(f"per-frame IK: {solution.seconds:.2f} s ({motion.n_frames / max(solution.seconds, 1e-9):.0f} frames/s)")
    qpos = solution.qpos
    smooth_result = None
    if smooth is not None:
        say("whole-clip smoothing (casadi / IPOPT) ...")
        smooth_result = smooth_clip(qpos, targets, sides, placement.base_translation, motion.fps, cfg, smooth)
        say(
            f"smoothing: {smooth_result.status}, {smooth_result.iterations} iterations, "
            f"{smooth_result.seconds:.1f} s, objective {smooth_result.objective_before:.4g} -> "
            f"{smooth_result.objective_after:.4g}"
        )
        if smooth_result.improved:
            qpos = smooth_result.qpos
        else:
            say("smoothing did not lower the objective; keeping the per-frame result")
    qpos = clip_to_limits(sides, qpos.transpose(1, 0, 2)).transpose(1, 0, 2)

    objects = _objects(motion)
    diagnostics = compute_diagnostics(
        qpos, targets, is_rhand, placement.base_translation, objects, solution.iterations, solution.converged
    )
    robot: dict[str, np.ndarray] = {
        "joint_names": np.array([urdf_joint_names(side_of(f)) for f in is_rhand], dtype="S"),
        "model_joint_names": np.array([model_joint_names(side_of(f)) for f in is_rhand], dtype="S"),
        "hand_scale": np.float32(scale),
        "palm_alignment": np.stack(alignment).astype(np.float32),
        "targets/palm_pos": targets.palm_pos.astype(np.float32),
        "targets/palm_rot": targets.palm_rot.astype(np.float32),
        "targets/tips": targets.tips.astype(np.float32),
        **diagnostics.as_arrays(),
    }
    meta = ClipMeta(
        source_dataset=motion.source,
        sequence_id=motion.sequence_id,
        frame_range=(int(motion.frame_range[0]), int(motion.frame_range[1])),
    )
    clip = Clip(
        qpos=qpos.astype(np.float32),
        base_translation=placement.base_translation,
        is_rhand=np.asarray(is_rhand, np.uint8),
        fps=np.full(len(sides), motion.fps, np.float32),
        objects=objects,
        articulations=dict(motion.articulations),
        human=_human_group(motion),
        robot=robot,
        meta=meta,
    )
    params = {
        **(stage_params or {}),
        "config": cfg.as_dict(),
        "smooth": None if smooth is None else smooth.as_dict(),
        "hand_scale": scale,
        "base_translation": placement.base_translation,
        "base_moved": placement.moved,
        "summary": diagnostics.summary(),
    }
    clip = clip.with_stage("retarget", params)
    return RetargetResult(clip, targets, solution, diagnostics, placement, float(scale), smooth_result)
