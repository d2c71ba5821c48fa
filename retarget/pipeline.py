"""The retarget stage end to end: :class:`HumanMotion` in, a clip file's :class:`Clip` out.

Steps (:func:`retarget_motion`):

1. check every hand (shapes, finite values) and estimate the hand scale (or take ``config.hand_scale``);
2. robot targets from the human hands (:func:`contrack.retarget.human_map.targets_from_human`);
3. arm bases by the reach rule (:func:`contrack.retarget.placement.place_bases`);
4. object-aware (``config.object_aware``, the default, mink only): the robot scene with the objects'
   convex hulls (:mod:`contrack.retarget.object_model`) and, where the hands have MANO vertices, the
   contact targets of their 5 mm segment contacts (:mod:`contrack.retarget.contact_targets`);
5. per-frame IK (mink or placo) and, with ``smooth``, the whole-clip program with the same object terms
   (kept only when it lowers the program's objective);
6. diagnostics: tracking errors, penetration (meshes and hulls), kinematic contact agreement with the
   human contacts, convergence;
7. the clip: ``qpos`` (float32, within limits), ``base_translation``, ``is_rhand``, ``fps``, object tracks
   and meshes, articulations, ``human/`` (keypoints, wrist pose, vertices, MANO parameters,
   ``vertex_segment``), ``robot/`` (joint names, targets, alignment, scale, ``diagnostics/*``) and
   ``meta`` with the stage record.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from contrack.core.errors import UserError
from contrack.datasets.clip import Clip, ClipMeta, ObjectTrack
from contrack.datasets.human_motion import HumanMotion
from contrack.human.segments import vertex_segments
from contrack.retarget.config import RetargetConfig
from contrack.retarget.contact_targets import contacts_from_human
from contrack.retarget.diagnostics import RetargetDiagnostics, compute_diagnostics, hull_penetration
from contrack.retarget.human_map import check_human_hand, estimate_hand_scale, palm_alignment, targets_from_human
from contrack.retarget.ik import FrameScene, IKSolution, clip_to_limits
from contrack.retarget.object_model import ObjectModel, ObjectPoses, build_object_model
from contrack.retarget.object_program import linearize
from contrack.retarget.object_terms import ContactTargets
from contrack.retarget.penetration import MeshCollider
from contrack.retarget.placement import Placement, place_bases
from contrack.retarget.smooth import SmoothConfig, SmoothResult, smooth_clip
from contrack.retarget.solvers import make_retargeter
from contrack.retarget.targets import HandTargets, check_targets
from contrack.robot.spec import model_joint_names, side_of, urdf_joint_names

Log = Callable[[str], None]

OBJECT_ROUNDS = 3
"""Whole-clip solves, each linearising the object terms at the previous result, before giving up."""

PENETRATION_SLACK = 1e-4
"""The smoothed motion is kept when it penetrates the hulls at most this much (m) deeper than the per-frame one."""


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
    contacts: ContactTargets | None = None
    notes: tuple[str, ...] = ()


def _human_group(motion: HumanMotion, seg: np.ndarray | None) -> dict[str, np.ndarray]:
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
    if seg is not None:
        out["vertex_segment"] = np.asarray(seg).astype(np.int8)
    return out


def _objects(motion: HumanMotion) -> list[ObjectTrack]:
    return [
        ObjectTrack(o.translations, o.orientations_xyzw, o.vertices, o.faces, log_path=f"object/{o.name}")
        for o in motion.objects
    ]


def vertex_segment_of(motion: HumanMotion) -> np.ndarray | None:
    """(778,) finger segment of each MANO vertex (``-1`` palm) from the hands' MANO model, or None."""
    models = [hand.mano_model for hand in motion.hands if hand.mano_model is not None]
    return vertex_segments(models[-1]) if models else None


@dataclass(frozen=True)
class ObjectSetup:
    """Everything the object terms and diagnostics of one clip share (built once)."""

    model: ObjectModel
    poses: ObjectPoses
    meshes: list[MeshCollider]
    contacts: ContactTargets | None


def object_setup(
    is_rhand: Any,
    base_translation: np.ndarray,
    objects: list[ObjectTrack],
    config: RetargetConfig,
    contacts: ContactTargets | None = None,
) -> ObjectSetup:
    """The robot + hulls model (detection distance of ``config``), object poses and fcl meshes."""
    model = build_object_model(is_rhand, base_translation, objects, detection_distance=config.detection_distance)
    meshes = [MeshCollider.from_mesh(o.vertices, o.faces) for o in objects]
    return ObjectSetup(model, ObjectPoses.from_tracks(objects), meshes, contacts)


def solve_object_aware(
    targets: HandTargets,
    is_rhand: Any,
    base_translation: np.ndarray,
    fps: float,
    cfg: RetargetConfig,
    smooth: SmoothConfig | None,
    setup: ObjectSetup | None,
    reference: np.ndarray | None = None,
    say: Log = lambda _line: None,
) -> tuple[IKSolution, np.ndarray, SmoothResult | None]:
    """Per-frame IK (object terms when ``setup`` is given) and, with ``smooth``, the whole-clip program.

    Returns the per-frame solution, the kept motion (T, H, 19) and the smoothing result.
    """
    sides = [side_of(f) for f in is_rhand]
    ik = make_retargeter(is_rhand, base_translation, fps, cfg, object_model=None if setup is None else setup.model)
    scene = FrameScene(None if setup is None else setup.poses, None if setup is None else setup.contacts, reference)
    T = targets.num_frames
    solution = ik.solve(
        targets, progress=lambda t, n: say(f"  frame {t}/{n}") if t == n or t % 200 == 1 else None, scene=scene
    )
    say(
        f"per-frame IK: {solution.seconds:.2f} s ({T / max(solution.seconds, 1e-9):.0f} frames/s), "
        f"converged on {100 * solution.converged.mean():.1f} % of frames"
    )
    qpos, result = solution.qpos, None
    if smooth is not None:
        say("whole-clip smoothing (casadi / IPOPT) ...")
        start = qpos
        limit = None if setup is None else hull_penetration(setup.model, qpos, setup.poses).max() + PENETRATION_SLACK
        for round_ in range(1, (1 if setup is None else OBJECT_ROUNDS) + 1):
            lin = None if setup is None else linearize(setup.model, start, setup.poses, setup.contacts, cfg)
            result = smooth_clip(
                start, targets, sides, base_translation, fps, cfg, smooth, objects=lin, reference=reference
            )
            say(
                f"smoothing: {result.status}, {result.iterations} iterations, {result.seconds:.1f} s, objective "
                f"{result.objective_before:.4g} -> {result.objective_after:.4g}"
            )
            if not result.improved:
                say("smoothing did not lower the objective; keeping the per-frame result")
                break
            if setup is None:
                qpos = result.qpos
                break
            # the object terms were linear around the start: measure the result with the true distances
            deepest = hull_penetration(setup.model, result.qpos, setup.poses).max()
            assert limit is not None  # set whenever there is a setup
            if deepest <= limit:
                qpos = result.qpos
                break
            say(
                f"  round {round_}: the result penetrates a hull by {1000 * deepest:.2f} mm (per-frame "
                f"{1000 * (limit - PENETRATION_SLACK):.2f} mm); linearising again there"
            )
            start = result.qpos
        else:
            say("smoothing kept penetrating after re-linearising; keeping the per-frame result")
            assert result is not None  # the loop ran at least once
            result = dataclasses.replace(result, objective_after=np.inf)  # not improved: not kept
    qpos = clip_to_limits(sides, qpos.transpose(1, 0, 2)).transpose(1, 0, 2)
    return solution, qpos, result


def retarget_motion(
    motion: HumanMotion,
    config: RetargetConfig | None = None,
    smooth: SmoothConfig | None = None,
    log: Log | None = None,
    stage_params: dict[str, Any] | None = None,
    vertex_segment: np.ndarray | None = None,
) -> RetargetResult:
    """Retarget ``motion`` onto the xArm7 + XHAND1 arms (see the module docstring).

    Args:
        motion: the human hands and objects (one or two hands, at most one per side).
        config: IK, mapping, placement and object settings.
        smooth: run the whole-clip program with these settings (None: per-frame result only).
        log: called with progress lines.
        stage_params: extra entries for the clip's stage record (e.g. the input file).
        vertex_segment: (778,) MANO vertex segments, when the hands carry vertices but no MANO model
            (a motion read back from a clip's ``human/`` group).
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

    objects = _objects(motion)
    notes: list[str] = []
    seg = vertex_segment if vertex_segment is not None else vertex_segment_of(motion)
    verts = [hand.vertices for hand in motion.hands if hand.vertices is not None]
    contacts = None
    if objects and seg is not None and len(verts) == len(motion.hands):
        tic = time.perf_counter()
        contacts = contacts_from_human(verts, seg, objects)
        say(
            f"human contacts (5 mm segment contacts by link group): {time.perf_counter() - tic:.2f} s, "
            f"{int(contacts.flags.any(axis=(2, 3)).sum())} hand-frames in contact"
        )
    elif objects:
        notes.append("no MANO vertices: no contact targets (penetration terms only) and no contact diagnostics")
    object_aware = bool(cfg.object_aware and objects)
    if object_aware and cfg.solver != "mink":
        notes.append(f"--solver {cfg.solver} has no object terms: retargeted without them (use the mink solver)")
        object_aware = False
    for note in notes:
        say(f"note: {note}")
    setup = object_setup(is_rhand, placement.base_translation, objects, cfg, contacts) if objects else None
    solution, qpos, smooth_result = solve_object_aware(
        targets,
        is_rhand,
        placement.base_translation,
        motion.fps,
        cfg,
        smooth,
        setup if object_aware else None,
        say=say,
    )
    diagnostics = compute_diagnostics(
        qpos,
        targets,
        is_rhand,
        placement.base_translation,
        objects,
        solution.iterations,
        solution.converged,
        targets_met=solution.targets_met,
        contacts=contacts,
        meshes=None if setup is None else setup.meshes,
        object_model=None if setup is None else setup.model,
        contact_threshold=cfg.contact_threshold,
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
        human=_human_group(motion, seg),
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
        "object_aware": object_aware,
        "notes": notes,
        "summary": diagnostics.summary(),
    }
    clip = clip.with_stage("retarget", params)
    return RetargetResult(
        clip, targets, solution, diagnostics, placement, float(scale), smooth_result, contacts, tuple(notes)
    )
