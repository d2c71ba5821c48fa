"""``refine``: make an existing clip's robot motion physically plausible without its human data.

A clip with robot ``qpos``, object tracks and link-group contacts (the 13 release clips) goes through
the object-aware program of the retarget stage with the given motion as the reference:

* targets: the palm poses and fingertips of the given ``qpos`` (its own forward kinematics), tracked with
  the retarget costs, plus a pull toward the given joint angles (``reference_arm_cost`` /
  ``reference_hand_cost``) in every step, and each frame starts from the given posture (clipped into the
  velocity limits of the previous frame);
* objects: hand primitives kept out of the objects' convex hulls (pushed out where the given motion
  penetrates);
* contacts: the annotated link groups (``link_contacts``, else aggregated from the segment ``contacts``)
  pulled onto the surface of their object where they are within the detection distance of it
  (``contact_mode = "surface"``), so the refined motion keeps the contacts the given one nearly has;
* limits: joint position and velocity limits of the retarget stage;
* ``smooth``: the whole-clip program with the same terms and the given joint velocities as a target.

Where nothing penetrates and every annotated contact is kept, every residual is zero at the given motion
and it comes back unchanged. The output is the input clip with the new ``qpos``, the diagnostics under
``robot/diagnostics/`` and a ``refine`` stage record; everything else is copied.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from contrack.core.errors import UserError
from contrack.datasets.clip import Clip
from contrack.retarget.config import RetargetConfig, refine_settings
from contrack.retarget.contact_targets import contacts_from_clip
from contrack.retarget.diagnostics import RetargetDiagnostics, compute_diagnostics
from contrack.retarget.ik import IKSolution
from contrack.retarget.object_terms import ContactTargets
from contrack.retarget.pipeline import object_setup, solve_object_aware
from contrack.retarget.smooth import SmoothConfig, SmoothResult
from contrack.retarget.targets import HandTargets, targets_from_fk
from contrack.robot.kinematics import RobotKinematics

Log = Callable[[str], None]


def refine_config(**changes: Any) -> RetargetConfig:
    """The retarget configuration ``refine`` starts from (:func:`~contrack.retarget.config.refine_settings`:
    contacts pulled to the nearest surface), with ``changes``."""
    return refine_settings().split()[0].replace(**changes)


@dataclass(frozen=True)
class RefineResult:
    """The refined clip and how it was obtained."""

    clip: Clip
    targets: HandTargets
    solution: IKSolution
    before: RetargetDiagnostics
    after: RetargetDiagnostics
    contacts: ContactTargets | None
    smooth: SmoothResult | None
    notes: tuple[str, ...] = ()


def _where(clip: Clip) -> str:
    return str(clip.source_path) if clip.source_path is not None else clip.name


def refine_clip(
    clip: Clip,
    config: RetargetConfig | None = None,
    smooth: SmoothConfig | None = None,
    log: Log | None = None,
    stage_params: dict[str, Any] | None = None,
) -> RefineResult:
    """Refine ``clip`` (see the module docstring)."""
    cfg = config or refine_config()
    say = log or (lambda _line: None)
    if cfg.solver != "mink":
        raise UserError(f"--solver {cfg.solver}: refine needs the object terms of the mink solver (expected mink)")
    if not cfg.object_aware:
        raise UserError("object_aware=false: refine is the object-aware program (expected object_aware=true)")
    if clip.num_objects == 0:
        raise UserError(f"{_where(clip)}: objects: none (expected at least one object track to refine against)")
    q_ref = clip.qpos.astype(np.float64)
    if not np.all(np.isfinite(q_ref)):
        raise UserError(f"{_where(clip)}: qpos: non-finite values (expected finite joint angles)")
    notes: list[str] = []
    kin = RobotKinematics(clip.is_rhand, clip.base_translation)
    targets = targets_from_fk(kin.fk(q_ref))
    setup = object_setup(clip.is_rhand, clip.base_translation, clip.objects, cfg)
    contacts = None
    if clip.link_contacts is not None or clip.contacts is not None:
        contacts = contacts_from_clip(clip, setup.meshes)
        setup = dataclasses.replace(setup, contacts=contacts)
    else:
        notes.append("no link_contacts / contacts: penetration terms only, no contact terms or diagnostics")
        say(f"note: {notes[-1]}")
    common: dict[str, Any] = {
        "meshes": setup.meshes,
        "object_model": setup.model,
        "contact_threshold": cfg.contact_threshold,
        "contacts": contacts,
    }
    before = compute_diagnostics(q_ref, targets, clip.is_rhand, clip.base_translation, clip.objects, **common)
    say(
        f"refining {clip.num_frames} frames at {clip.frame_rate:g} fps ({', '.join(clip.sides)}), "
        f"{clip.num_objects} object(s): penetration median {1000 * np.median(before.penetration_depth):.2f} mm, "
        f"max {1000 * before.penetration_depth.max():.2f} mm before"
    )
    solution, qpos, smooth_result = solve_object_aware(
        targets, clip.is_rhand, clip.base_translation, clip.frame_rate, cfg, smooth, setup, reference=q_ref, say=say
    )
    after = compute_diagnostics(
        qpos,
        targets,
        clip.is_rhand,
        clip.base_translation,
        clip.objects,
        solution.iterations,
        solution.converged,
        targets_met=solution.targets_met,
        **common,
    )
    robot = {k: v for k, v in clip.robot.items() if not k.startswith("diagnostics/")}
    robot.update(after.as_arrays())
    out = dataclasses.replace(clip, qpos=qpos.astype(np.float32), robot=robot, source_path=None)
    params = {
        **(stage_params or {}),
        "config": cfg.as_dict(),
        "smooth": None if smooth is None else smooth.as_dict(),
        "smooth_kept": bool(smooth_result is not None and smooth_result.improved),
        "notes": notes,
        "max_joint_change_rad": float(np.abs(qpos - q_ref).max()),
        "summary_before": before.summary(),
        "summary": after.summary(),
    }
    out = out.with_stage("refine", params)
    return RefineResult(out, targets, solution, before, after, contacts, smooth_result, tuple(notes))


__all__ = ["RefineResult", "refine_clip", "refine_config"]
