"""Per-frame diagnostics of a retargeted clip and their printed summary.

:func:`compute_diagnostics` evaluates the robot solution against its targets and the objects:

* ``wrist_position_error`` (T, H) m: palm origin vs its target;
* ``wrist_orientation_error`` (T, H) rad: palm rotation vs its target;
* ``tip_error`` (T, H, 5) m: each fingertip vs its target (thumb, index, middle, ring, pinky);
* ``joints_at_limit`` (T, H) int: joints within :data:`AT_LIMIT_TOL` of a position limit;
* ``penetration_depth`` (T, H) m: deepest hand collision primitive inside any object
  (:mod:`contrack.retarget.penetration`, python-fcl);
* ``ik_iterations`` (T,) and ``ik_converged`` (T,) from the per-frame solver.

They are stored in the clip under ``robot/diagnostics/<name>`` (:meth:`RetargetDiagnostics.as_arrays`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import mujoco
import numpy as np

from contrack.core.rotations import quat_to_matrix
from contrack.datasets.clip import ObjectTrack
from contrack.retarget.penetration import PenetrationMeter, primitives_of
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
    ik_iterations: np.ndarray
    ik_converged: np.ndarray

    def as_arrays(self, prefix: str = "diagnostics/") -> dict[str, np.ndarray]:
        """``{prefix + name: array}`` for the clip's ``robot/`` group (float32 / int32 / uint8)."""
        out = {}
        for f in fields(self):
            a = np.asarray(getattr(self, f.name))
            kind = np.uint8 if a.dtype == bool else (np.int32 if a.dtype.kind in "iu" else np.float32)
            out[prefix + f.name] = a.astype(kind)
        return out

    def summary(self) -> dict[str, float]:
        """Medians, 95th percentiles and maxima in mm / deg, plus counts."""
        tip = 1000 * self.tip_error
        wp = 1000 * self.wrist_position_error
        wo = np.degrees(self.wrist_orientation_error)
        pen = 1000 * self.penetration_depth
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
            "ik_converged_fraction": float(np.mean(self.ik_converged)),
            "ik_iterations_mean": float(np.mean(self.ik_iterations)),
            "frames": int(len(self.ik_iterations)),
        }


def format_summary(summary: dict[str, float]) -> str:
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
            f"frames > 5 mm: {s['frames_penetrating_over_5mm']}",
            f"joint limits      frames with a joint at a limit: {s['frames_with_joint_at_limit']} of {s['frames']}",
            f"IK                converged on {100 * s['ik_converged_fraction']:.1f} % of frames, "
            f"{s['ik_iterations_mean']:.2f} steps per frame",
        ]
    )


def rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between rotation matrices, robust at small angles (chord form)."""
    chord = np.linalg.norm(a - b, axis=(-2, -1)) / (2.0 * np.sqrt(2.0))
    return 2.0 * np.arcsin(np.clip(chord, 0.0, 1.0))


def compute_diagnostics(
    qpos: np.ndarray,
    targets: HandTargets,
    is_rhand: Sequence[int] | np.ndarray,
    base_translation: np.ndarray,
    objects: Sequence[ObjectTrack] = (),
    iterations: np.ndarray | None = None,
    converged: np.ndarray | None = None,
) -> RetargetDiagnostics:
    """Diagnostics of ``qpos`` (T, H, 19) against ``targets`` and the ``objects`` of the clip."""
    kin = SceneKinematics(is_rhand, base_translation)
    poses = kin.poses(qpos)
    T, H = qpos.shape[:2]
    at_limit = np.zeros((T, H), dtype=np.int32)
    for h, side in enumerate(kin.layout.sides):
        lim = joint_limits(side)
        q = np.asarray(qpos[:, h], np.float64)
        at_limit[:, h] = ((q <= lim.lower + AT_LIMIT_TOL) | (q >= lim.upper - AT_LIMIT_TOL)).sum(axis=1)
    penetration = np.zeros((T, H))
    if objects:
        G = poses.geom_pos.shape[2]
        meter = PenetrationMeter(
            primitives_of(kin.model, kin.ids.collision_geom.reshape(-1)), [(o.vertices, o.faces) for o in objects]
        )
        obj_pos = np.stack([o.translations for o in objects], axis=1).astype(np.float64)
        obj_rot = np.stack([quat_to_matrix(o.orientations_xyzw.astype(np.float64)) for o in objects], axis=1)
        depth = meter.depth(
            poses.geom_pos.reshape(T, H * G, 3), poses.geom_rot.reshape(T, H * G, 3, 3), obj_pos, obj_rot
        )
        penetration = depth.reshape(T, H, G).max(axis=2)
    return RetargetDiagnostics(
        wrist_position_error=np.linalg.norm(poses.palm_pos - targets.palm_pos, axis=-1),
        wrist_orientation_error=rotation_angle(poses.palm_rot, targets.palm_rot),
        tip_error=np.linalg.norm(poses.tips - targets.tips, axis=-1),
        joints_at_limit=at_limit,
        penetration_depth=penetration,
        ik_iterations=np.zeros(T, np.int32) if iterations is None else np.asarray(iterations),
        ik_converged=np.ones(T, bool) if converged is None else np.asarray(converged, bool),
    )


__all__ = [
    "AT_LIMIT_TOL",
    "RetargetDiagnostics",
    "SceneKinematics",
    "ScenePoses",
    "compute_diagnostics",
    "format_summary",
    "rotation_angle",
]
