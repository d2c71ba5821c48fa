"""Joint-command export for the real robot: one CSV per arm at the controller's outer update period.

Pipeline: joint targets at their own rate -> linear resampling to ``period_s`` rows -> clamp to the
joint limits -> checks against the robot's limits -> CSV per arm + a JSON sidecar.

Checks (refused with a message naming joint and time unless ``force``):

* velocity: the largest per-joint ``|q[k+1] - q[k]| / period`` against the URDF velocity limit;
* effort: the torques the motion needs, from Pinocchio inverse dynamics (RNEA with gravity) on our
  own robot model, with velocities and accelerations by finite differences of the rows, against the
  URDF effort limits. The model has no payload: the object's weight is not included.

CSV layout (``<side>_arm.csv``): a header ``time_s,joint1,...,joint7,<side>_hand_thumb_bend_joint,...``
(the release URDF's joint names, clip order), then one row per period, radians, 6 decimals.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from contrack.core.atomic import atomic_path, write_text_atomic
from contrack.core.errors import UserError
from contrack.robot.mjcf import robot_spec
from contrack.robot.spec import Side, joint_limits, urdf_joint_names

LIMIT_RTOL = 1e-4
"""Relative tolerance of the limit checks: motion planned exactly at a limit (float rounding) passes."""


@dataclass(frozen=True)
class ExportConfig:
    """Options of ``contrack export-real``."""

    period_s: float = 0.15
    """The real controller's outer update period (s): one CSV row per period."""
    slowdown: float = 1.0
    """Play the motion this many times slower (2 = half speed); velocities and accelerations drop accordingly."""
    velocity_scale: float = 1.0
    """Fraction of the URDF velocity limit the motion may use."""
    effort_scale: float = 1.0
    """Fraction of the URDF effort limit the motion may use."""
    force: bool = False
    """Write the CSVs even when a check fails (the violations are recorded in the sidecar)."""


@dataclass(frozen=True)
class LimitViolation:
    kind: str  # "velocity" | "effort"
    side: str
    joint: str
    time_s: float
    value: float
    limit: float

    def __str__(self) -> str:
        unit = "rad/s" if self.kind == "velocity" else "N m"
        return (
            f"{self.side} {self.joint} needs {self.value:.3f} {unit} at t = {self.time_s:.2f} s "
            f"({self.kind} limit {self.limit:.3f} {unit})"
        )


@dataclass
class ExportResult:
    files: list[Path]
    times: np.ndarray  # (K,)
    rows: np.ndarray  # (K, H, 19)
    clamped: int
    max_velocity_ratio: float
    max_effort_ratio: float
    violations: list[LimitViolation] = field(default_factory=list)


def resample_rows(q: np.ndarray, rate_hz: float, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear resampling of (T, ...) joint values at ``rate_hz`` onto times ``0, period, ...`` within the clip."""
    if period_s <= 0:
        raise UserError(f"export: --period must be positive (got {period_s})")
    duration = (len(q) - 1) / rate_hz
    times = np.arange(0.0, duration + 1e-9, period_s)
    src = np.arange(len(q)) / rate_hz
    flat = q.reshape(len(q), -1).astype(np.float64)
    out = np.stack([np.interp(times, src, flat[:, j]) for j in range(flat.shape[1])], axis=1)
    return times, out.reshape(len(times), *q.shape[1:])


def clamp_to_limits(rows: np.ndarray, sides: list[Side]) -> tuple[np.ndarray, int]:
    """Clamp (K, H, 19) rows to each side's joint limits; returns the rows and the number of clamped values."""
    out = rows.copy()
    for h, side in enumerate(sides):
        lim = joint_limits(side)
        out[:, h] = np.clip(rows[:, h], lim.lower, lim.upper)
    return out, int(np.count_nonzero(out != rows))


@lru_cache(maxsize=4)
def _pinocchio_model(side: Side) -> Any:
    """Pinocchio model of one arm + hand, loaded from our own MuJoCo model (same joints, clip order)."""
    import tempfile

    import pinocchio as pin  # heavy: loaded only when torques are checked

    with tempfile.NamedTemporaryFile("w", suffix=".xml", delete=True) as tmp:
        tmp.write(robot_spec(side).to_xml())
        tmp.flush()
        model = pin.buildModelFromMJCF(tmp.name)
    names = [model.names[i] for i in range(1, model.njoints)]
    expected = [f"{side}_{n}" if n.startswith("joint") else n for n in urdf_joint_names(side)]
    if names != expected:
        raise RuntimeError(f"pinocchio model joints {names} differ from the clip order {expected}")
    return model


def inverse_dynamics(rows: np.ndarray, period_s: float, side: Side) -> np.ndarray:
    """(K, 19) joint torques (N m) for one arm's rows, RNEA with finite-difference velocity/acceleration."""
    import pinocchio as pin

    model = _pinocchio_model(side)
    data = model.createData()
    qd = np.gradient(rows, period_s, axis=0) if len(rows) > 1 else np.zeros_like(rows)
    qdd = np.gradient(qd, period_s, axis=0) if len(rows) > 2 else np.zeros_like(rows)
    return np.stack([pin.rnea(model, data, q, v, a) for q, v, a in zip(rows, qd, qdd)])


def check_limits(
    times: np.ndarray, rows: np.ndarray, sides: list[Side], cfg: ExportConfig
) -> tuple[list[LimitViolation], float, float]:
    """Worst violation per joint and kind, plus the largest velocity and effort ratios over all joints."""
    violations: list[LimitViolation] = []
    vel_ratio = eff_ratio = 0.0
    for h, side in enumerate(sides):
        lim = joint_limits(side)
        names = urdf_joint_names(side)
        checks = []
        if len(rows) > 1:
            velocity = np.abs(np.diff(rows[:, h], axis=0)) / cfg.period_s  # between consecutive rows
            checks.append(("velocity", velocity, lim.velocity * cfg.velocity_scale, times[1:]))
        effort = np.abs(inverse_dynamics(rows[:, h], cfg.period_s, side))
        checks.append(("effort", effort, lim.effort * cfg.effort_scale, times))
        for kind, value, limit, when in checks:
            ratio = value / limit
            if kind == "velocity":
                vel_ratio = max(vel_ratio, float(ratio.max()))
            else:
                eff_ratio = max(eff_ratio, float(ratio.max()))
            for j in np.flatnonzero((ratio > 1.0 + LIMIT_RTOL).any(axis=0)):
                k = int(np.argmax(ratio[:, j]))
                violations.append(
                    LimitViolation(kind, side, names[j], float(when[k]), float(value[k, j]), float(limit[j]))
                )
    return violations, vel_ratio, eff_ratio


def _csv_text(times: np.ndarray, rows: np.ndarray, side: Side) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["time_s", *urdf_joint_names(side)])
    for t, q in zip(times, rows):
        writer.writerow([f"{t:.6f}", *(f"{v:.6f}" for v in q)])
    return buf.getvalue()


def export_joint_commands(
    q: np.ndarray,
    rate_hz: float,
    sides: list[Side],
    out_dir: str | Path,
    provenance: dict[str, Any],
    cfg: ExportConfig = ExportConfig(),
) -> ExportResult:
    """Resample, clamp, check and write one CSV per arm plus ``export.json``.

    Args:
        q: (T, H, 19) joint targets in clip order at ``rate_hz``.
        sides: side of each hand, file order.
        out_dir: output folder (created).
        provenance: what the rows came from (clip, run or trajectory, method); stored in the sidecar.

    Raises:
        UserError: a velocity or effort check failed and ``cfg.force`` is off (nothing is written).
    """
    if q.ndim != 3 or q.shape[1] != len(sides) or q.shape[2] != 19:
        raise UserError(f"export: joint targets of shape {q.shape} (expected (T, {len(sides)}, 19))")
    if not np.isfinite(q).all():
        raise UserError("export: joint targets contain NaN/Inf (expected finite values)")
    if cfg.slowdown <= 0:
        raise UserError(f"export: --slowdown must be positive (got {cfg.slowdown})")
    times, rows = resample_rows(q, rate_hz / cfg.slowdown, cfg.period_s)
    rows, clamped = clamp_to_limits(rows, sides)
    violations, vel_ratio, eff_ratio = check_limits(times, rows, sides, cfg)
    if violations and not cfg.force:
        lines = "\n  ".join(str(v) for v in violations)
        raise UserError(
            "export refused, the motion exceeds the robot's limits "
            f"(slow it down with --slowdown, or use --force to write anyway):\n  {lines}"
        )
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    for h, side in enumerate(sides):
        files.append(write_text_atomic(out_dir / f"{side}_arm.csv", _csv_text(times, rows[:, h], side)))
    sidecar = {
        **provenance,
        "period_s": cfg.period_s,
        "rows": int(len(times)),
        "duration_s": float(times[-1]) if len(times) else 0.0,
        "arms": [{"side": s, "csv": f.name, "joints": urdf_joint_names(s)} for s, f in zip(sides, files)],
        "config": asdict(cfg),
        "limits": {
            s: {k: getattr(joint_limits(s), k).tolist() for k in ("lower", "upper", "velocity", "effort")}
            for s in dict.fromkeys(sides)
        },
        "limits_source": "release URDF xarm_xhand_{left,right}.urdf (contrack.robot.spec)",
        "clamped_values": clamped,
        "max_velocity_ratio": vel_ratio,
        "max_effort_ratio": eff_ratio,
        "effort_model": "Pinocchio RNEA on contrack's robot model, gravity included, no payload",
        "violations": [asdict(v) for v in violations],
    }
    with atomic_path(out_dir / "export.json") as tmp:
        tmp.write_text(json.dumps(sidecar, indent=2))
    files.append(out_dir / "export.json")
    return ExportResult(files, times, rows, clamped, vel_ratio, eff_ratio, violations)
