"""Per-frame diagnostics of a retargeted clip and their printed summary.

:func:`compute_diagnostics` evaluates the robot solution against its targets and the objects:

* ``wrist_position_error`` (T, H) m: palm origin vs its target;
* ``wrist_orientation_error`` (T, H) rad: palm rotation vs its target;
* ``tip_error`` (T, H, 5) m: each fingertip vs its target (thumb, index, middle, ring, pinky);
* ``joints_at_limit`` (T, H) int: joints within :data:`AT_LIMIT_TOL` of a position limit;
* ``penetration_depth`` (T, H) m: deepest hand collision primitive inside any object **mesh**
  (:mod:`contrack.retarget.penetration`, python-fcl);
* ``hull_penetration_depth`` (T, H) m: the same against the objects' **convex hulls**, the geometry the
  simulator collides (MuJoCo's signed distances, :mod:`contrack.retarget.object_model`);
* ``kinematic_contact`` (T, H, O, 10) uint8: link group within ``contact_threshold`` (5 mm) of the object
  mesh, and ``contact_precision`` / ``contact_recall`` / ``contact_f1`` (T,) of those flags against the
  contact annotation (NaN on a frame with neither; all NaN without an annotation);
* ``ik_iterations`` (T,), ``ik_converged`` (T,) (the frame's problem solved: a stationary point, see
  :meth:`contrack.retarget.ik.FrameRetargeter._iterate`) and ``ik_targets_met`` (T,) (every tracking
  tolerance met) from the per-frame solver.

They are stored in the clip under ``robot/diagnostics/<name>`` (:meth:`RetargetDiagnostics.as_arrays`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import mujoco
import numpy as np

from contrack.contacts.link_groups import link_body_names
from contrack.datasets.clip import DEFAULT_CONTACT_THRESHOLD, ObjectTrack
from contrack.retarget.object_model import ObjectModel, ObjectPoses, build_object_model
from contrack.retarget.object_terms import ContactTargets, HandObjectDistances
from contrack.retarget.penetration import MeshCollider, PenetrationMeter, primitives_of
from contrack.retarget.targets import HandTargets
from contrack.robot.mjcf import RobotModelConfig
from contrack.robot.scene import build_robot_spec
from contrack.robot.spec import joint_limits

AT_LIMIT_TOL = 1e-3
"""A joint counts as at its limit within this distance (rad); mink approaches limits geometrically."""


@dataclass(frozen=True)
class ScenePoses:
    """World poses of the robot for T frames: palm, fingertips and the hand collision geoms."""

    palm_pos: np.ndarray  # (T, H, 3)
    palm_rot: np.ndarray  # (T, H, 3, 3)
    tips: np.ndarray  # (T, H, 5, 3)
    geom_pos: np.ndarray  # (T, H, 12, 3)
    geom_rot: np.ndarray  # (T, H, 12, 3, 3)


class SceneKinematics:
    """The robot scene compiled once; :meth:`poses` runs ``mj_kinematics`` per frame."""

    def __init__(self, is_rhand: Sequence[int] | np.ndarray, base_translation: np.ndarray):
        spec, self.layout = build_robot_spec(
            is_rhand, base_translation, config=RobotModelConfig(arm_visuals=False), ground=False
        )
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.ids = self.layout.bind(self.model)

    def poses(self, qpos: np.ndarray) -> ScenePoses:
        m, d, ids = self.model, self.data, self.ids
        q = np.asarray(qpos, dtype=np.float64)
        T, H = q.shape[:2]
        qfull = np.tile(m.qpos0, (T, 1))
        qfull[:, ids.qpos_adr.reshape(-1)] = q.reshape(T, -1)
        palm, tips, geoms = ids.palm_body, ids.tip_site.reshape(-1), ids.collision_geom.reshape(-1)
        out = {
            k: np.empty(s)
            for k, s in (
                ("palm_pos", (T, H, 3)),
                ("palm_rot", (T, H, 9)),
                ("tips", (T, tips.size, 3)),
                ("geom_pos", (T, geoms.size, 3)),
                ("geom_rot", (T, geoms.size, 9)),
            )
        }
        for t in range(T):
            d.qpos[:] = qfull[t]
            mujoco.mj_kinematics(m, d)
            out["palm_pos"][t], out["palm_rot"][t] = d.xpos[palm], d.xmat[palm]
            out["tips"][t] = d.site_xpos[tips]
            out["geom_pos"][t], out["geom_rot"][t] = d.geom_xpos[geoms], d.geom_xmat[geoms]
        G = ids.collision_geom.shape[1]
        return ScenePoses(
            out["palm_pos"],
            out["palm_rot"].reshape(T, H, 3, 3),
            out["tips"].reshape(T, H, 5, 3),
            out["geom_pos"].reshape(T, H, G, 3),
            out["geom_rot"].reshape(T, H, G, 3, 3),
        )


@dataclass(frozen=True)
class RetargetDiagnostics:
    """Per-frame quality of a retargeted clip (see the module docstring for units)."""

    wrist_position_error: np.ndarray
    wrist_orientation_error: np.ndarray
    tip_error: np.ndarray
    joints_at_limit: np.ndarray
    penetration_depth: np.ndarray
    hull_penetration_depth: np.ndarray
    kinematic_contact: np.ndarray
    contact_precision: np.ndarray
    contact_recall: np.ndarray
    contact_f1: np.ndarray
    ik_iterations: np.ndarray
    ik_converged: np.ndarray
    ik_targets_met: np.ndarray
    contact_counts: tuple[int, int, int] | None = None  # (tp, fp, fn) over all frames; None: no annotation

    def as_arrays(self, prefix: str = "diagnostics/") -> dict[str, np.ndarray]:
        """``{prefix + name: array}`` for the clip's ``robot/`` group (float32 / int32 / uint8)."""
        out = {}
        for f in fields(self):
            if f.name == "contact_counts":
                continue
            a = np.asarray(getattr(self, f.name))
            kind = np.uint8 if a.dtype == bool else (np.int32 if a.dtype.kind in "iu" else np.float32)
            out[prefix + f.name] = a.astype(kind)
        return out

    def summary(self) -> dict[str, Any]:
        """Medians, 95th percentiles and maxima in mm / deg, plus counts."""
        tip = 1000 * self.tip_error
        wp = 1000 * self.wrist_position_error
        wo = np.degrees(self.wrist_orientation_error)
        pen = 1000 * self.penetration_depth
        hull = 1000 * self.hull_penetration_depth
        contact = contact_summary(self.contact_counts)
        return {
            "tip_err_mm_median": float(np.median(tip)),
            "tip_err_mm_p95": float(np.percentile(tip, 95)),
            "tip_err_mm_max": float(tip.max()),
            "wrist_pos_err_mm_median": float(np.median(wp)),
            "wrist_pos_err_mm_p95": float(np.percentile(wp, 95)),
            "wrist_pos_err_mm_max": float(wp.max()),
            "wrist_rot_err_deg_median": float(np.median(wo)),
            "wrist_rot_err_deg_p95": float(np.percentile(wo, 95)),
            "wrist_rot_err_deg_max": float(wo.max()),
            "frames_with_joint_at_limit": int((self.joints_at_limit > 0).any(axis=1).sum()),
            "penetration_mm_median": float(np.median(pen)),
            "penetration_mm_max": float(pen.max()),
            "frames_penetrating_over_5mm": int((pen > 5.0).any(axis=1).sum()),
            "hull_penetration_mm_median": float(np.median(hull)),
            "hull_penetration_mm_max": float(hull.max()),
            **contact,
            "ik_converged_fraction": float(np.mean(self.ik_converged)),
            "ik_targets_met_fraction": float(np.mean(self.ik_targets_met)),
            "ik_iterations_mean": float(np.mean(self.ik_iterations)),
            "frames": int(len(self.ik_iterations)),
        }


def format_summary(summary: dict[str, Any]) -> str:
    """A few aligned lines for the terminal."""
    s = summary
    return "\n".join(
        [
            f"fingertip error   median {s['tip_err_mm_median']:.2f} mm   p95 {s['tip_err_mm_p95']:.2f} mm   "
            f"max {s['tip_err_mm_max']:.2f} mm",
            f"wrist position    median {s['wrist_pos_err_mm_median']:.2f} mm   "
            f"p95 {s['wrist_pos_err_mm_p95']:.2f} mm   max {s['wrist_pos_err_mm_max']:.2f} mm",
            f"wrist rotation    median {s['wrist_rot_err_deg_median']:.2f} deg  "
            f"p95 {s['wrist_rot_err_deg_p95']:.2f} deg  max {s['wrist_rot_err_deg_max']:.2f} deg",
            f"penetration       median {s['penetration_mm_median']:.2f} mm   max {s['penetration_mm_max']:.2f} mm   "
            f"frames > 5 mm: {s['frames_penetrating_over_5mm']}   "
            f"(hulls: median {s['hull_penetration_mm_median']:.2f} mm, max {s['hull_penetration_mm_max']:.2f} mm)",
            "contacts          "
            + (
                f"links within 5 mm vs annotation: P {s['contact_precision']:.3f}  R {s['contact_recall']:.3f}  "
                f"F1 {s['contact_f1']:.3f}"
                if s["contact_f1"] is not None
                else "no contact annotation"
            ),
            f"joint limits      frames with a joint at a limit: {s['frames_with_joint_at_limit']} of {s['frames']}",
            f"IK                converged on {100 * s['ik_converged_fraction']:.1f} % of frames (targets met on "
            f"{100 * s['ik_targets_met_fraction']:.1f} %), {s['ik_iterations_mean']:.2f} steps per frame",
        ]
    )


def contact_summary(counts: tuple[int, int, int] | None) -> dict[str, float | None]:
    """Precision, recall and F1 of the kinematic contacts over all frames (None without an annotation)."""
    if counts is None:
        return {"contact_precision": None, "contact_recall": None, "contact_f1": None}
    tp, fp, fn = counts
    return {
        "contact_precision": tp / (tp + fp) if tp + fp else 0.0,
        "contact_recall": tp / (tp + fn) if tp + fn else 0.0,
        "contact_f1": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 1.0,
    }


def per_frame_scores(pred: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T,) precision, recall, F1 of (T, ...) flags against (T, ...) reference flags (NaN where undefined)."""
    p, r = pred.reshape(len(pred), -1), ref.reshape(len(ref), -1)
    tp = (p & r).sum(axis=1).astype(float)
    fp = (p & ~r).sum(axis=1)
    fn = (~p & r).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return tp / (tp + fp), tp / (tp + fn), 2 * tp / (2 * tp + fp + fn)


def rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between rotation matrices, robust at small angles (chord form)."""
    chord = np.linalg.norm(a - b, axis=(-2, -1)) / (2.0 * np.sqrt(2.0))
    return 2.0 * np.arcsin(np.clip(chord, 0.0, 1.0))


def hull_penetration(om: ObjectModel, qpos: np.ndarray, poses: ObjectPoses) -> np.ndarray:
    """(T, H) deepest penetration (m, >= 0) of each hand's primitives into the objects' convex hulls."""
    model, data = om.model, mujoco.MjData(om.model)
    distances = HandObjectDistances(om)
    q = np.asarray(qpos, np.float64)
    T, H = q.shape[:2]
    G = om.ids.collision_geom.shape[1]
    out = np.zeros((T, H))
    for t in range(T):
        data.qpos[om.ids.qpos_adr.reshape(-1)] = q[t].reshape(-1)
        poses.apply(data, om.mocap_ids, t)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        n = data.ncon
        if n == 0:
            continue
        geoms = np.asarray(data.contact.geom[:n])
        dist = np.asarray(data.contact.dist[:n])
        robot = distances.slot[geoms]
        hand = np.where(robot[:, 0] >= 0, robot[:, 0], robot[:, 1]) // G
        keep = (robot[:, 0] >= 0) ^ (robot[:, 1] >= 0)
        np.maximum.at(out[t], hand[keep], np.maximum(-dist[keep], 0.0))
    return out


def compute_diagnostics(
    qpos: np.ndarray,
    targets: HandTargets,
    is_rhand: Sequence[int] | np.ndarray,
    base_translation: np.ndarray,
    objects: Sequence[ObjectTrack] = (),
    iterations: np.ndarray | None = None,
    converged: np.ndarray | None = None,
    *,
    targets_met: np.ndarray | None = None,
    contacts: ContactTargets | None = None,
    meshes: Sequence[MeshCollider] | None = None,
    object_model: ObjectModel | None = None,
    contact_threshold: float = DEFAULT_CONTACT_THRESHOLD,
) -> RetargetDiagnostics:
    """Diagnostics of ``qpos`` (T, H, 19) against ``targets``, the ``objects`` and their contact annotation.

    ``meshes`` / ``object_model``: prebuilt fcl meshes and robot + hulls model of the objects (built here
    when omitted; the hulls come from the on-disk cache).
    """
    kin = SceneKinematics(is_rhand, base_translation)
    poses = kin.poses(qpos)
    T, H = qpos.shape[:2]
    O = len(objects)
    at_limit = np.zeros((T, H), dtype=np.int32)
    for h, side in enumerate(kin.layout.sides):
        lim = joint_limits(side)
        q = np.asarray(qpos[:, h], np.float64)
        at_limit[:, h] = ((q <= lim.lower + AT_LIMIT_TOL) | (q >= lim.upper - AT_LIMIT_TOL)).sum(axis=1)
    penetration, hull = np.zeros((T, H)), np.zeros((T, H))
    links = [
        [list(kin.ids.collision_body[h]).index(kin.model.body(b).id) for b in link_body_names(side)]
        for h, side in enumerate(kin.layout.sides)
    ]
    kinematic = np.zeros((T, H, O, len(links[0])), bool)
    if objects:
        G = poses.geom_pos.shape[2]
        meter = PenetrationMeter(
            primitives_of(kin.model, kin.ids.collision_geom.reshape(-1)), [(o.vertices, o.faces) for o in objects]
        )
        if meshes is not None:
            meter.meshes = list(meshes)
        track = ObjectPoses.from_tracks(objects)
        sd = meter.signed_distance(
            poses.geom_pos.reshape(T, H * G, 3),
            poses.geom_rot.reshape(T, H * G, 3, 3),
            track.pos,
            track.rot,
            max_distance=contact_threshold,
        ).reshape(T, H, G, O)
        penetration = np.maximum(-sd, 0.0).max(axis=(2, 3))
        for h in range(H):
            kinematic[:, h] = (sd[:, h, links[h]] <= contact_threshold).transpose(0, 2, 1)
        om = object_model or build_object_model(is_rhand, base_translation, objects)
        hull = hull_penetration(om, qpos, track)
    nan = np.full(T, np.nan)
    precision, recall, f1, counts = nan, nan.copy(), nan.copy(), None
    if contacts is not None and objects:
        ref = np.asarray(contacts.flags, bool)
        precision, recall, f1 = per_frame_scores(kinematic, ref)
        counts = (int((kinematic & ref).sum()), int((kinematic & ~ref).sum()), int((~kinematic & ref).sum()))
    return RetargetDiagnostics(
        wrist_position_error=np.linalg.norm(poses.palm_pos - targets.palm_pos, axis=-1),
        wrist_orientation_error=rotation_angle(poses.palm_rot, targets.palm_rot),
        tip_error=np.linalg.norm(poses.tips - targets.tips, axis=-1),
        joints_at_limit=at_limit,
        penetration_depth=penetration,
        hull_penetration_depth=hull,
        kinematic_contact=kinematic,
        contact_precision=precision,
        contact_recall=recall,
        contact_f1=f1,
        ik_iterations=np.zeros(T, np.int32) if iterations is None else np.asarray(iterations),
        ik_converged=np.ones(T, bool) if converged is None else np.asarray(converged, bool),
        ik_targets_met=np.ones(T, bool) if targets_met is None else np.asarray(targets_met, bool),
        contact_counts=counts,
    )


__all__ = [
    "AT_LIMIT_TOL",
    "contact_summary",
    "hull_penetration",
    "per_frame_scores",
    "RetargetDiagnostics",
    "SceneKinematics",
    "ScenePoses",
    "compute_diagnostics",
    "format_summary",
    "rotation_angle",
]
