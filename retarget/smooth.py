"""``--smooth``: refine the per-frame result with one nonlinear program over the whole clip (casadi + IPOPT).

The per-frame IK is greedy: each frame tracks its targets as well as the velocity limits allow from the
previous frame, so where the demonstration is faster than the robot it lags and then catches up, and its
accelerations are whatever the greedy steps produce. The program here optimises all frames at once::

    min_Q  1/T sum_t sum_h [ cp^2 |p_h(q_t) - p*|^2 + co^2/2 |R_h(q_t) - R*|_F^2 + ct^2 sum_k |tip_hk(q_t) - tip*|^2 ]
           + 1/T sum_t ca^2 |(q_{t+1} - 2 q_t + q_{t-1}) fps^2|^2
    s.t.   q_lo <= q_t <= q_hi,      |q_{t+1} - q_t| <= scale v_max / fps

with the palm (``p``, ``R``) and fingertip (``tip``) forward kinematics written symbolically
(:mod:`contrack.retarget.casadi_fk`), the same tracking costs as the per-frame IK (``|R - R*|_F^2 / 2`` is
the squared rotation angle for small angles), an acceleration cost ``ca`` (per rad/s^2), and the per-frame
solution as the warm start (it is feasible). IPOPT solves it with the exact Hessian, which is sparse
(block-diagonal tracking terms plus the banded acceleration term).

Object-aware (``objects``), the residuals also carry the penetration of every hand primitive that was
close to an object hull in the warm start and the contact pull of the annotated link groups, linearised
at the warm start (:mod:`contrack.retarget.object_program`); with a given motion (``refine``) they carry
its joint angles and velocities.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from contrack.retarget.casadi_fk import hand_fk_function
from contrack.retarget.config import RetargetConfig, SmoothConfig
from contrack.retarget.ik import reference_costs
from contrack.retarget.object_program import ObjectLinearization, object_residuals
from contrack.retarget.targets import HandTargets
from contrack.robot.spec import N_ARM_HAND, joint_limits

OBJECTIVE_SCALE = 1e6
"""The objective is evaluated in mm^2 (tracking) so that its values are of order one for IPOPT."""


@dataclass(frozen=True)
class SmoothResult:
    """The refined clip and what IPOPT reported.

    ``objective_before`` / ``objective_after`` are the program's objective (mm^2 scale) at the per-frame
    warm start and at the result; :attr:`improved` says whether the result is better.
    """

    qpos: np.ndarray  # (T, H, 19)
    status: str
    iterations: int
    objective_before: float
    objective_after: float
    seconds: float

    @property
    def improved(self) -> bool:
        return self.objective_after < self.objective_before


def acceleration_norm(qpos: np.ndarray, fps: float) -> float:
    """RMS joint acceleration (rad/s^2) of a (T, H, 19) trajectory by second differences."""
    q = np.asarray(qpos, dtype=np.float64)
    if len(q) < 3:
        return 0.0
    acc = (q[2:] - 2.0 * q[1:-1] + q[:-2]) * fps**2
    return float(np.sqrt(np.mean(acc**2)))


def smooth_clip(
    qpos: np.ndarray,
    targets: HandTargets,
    sides: Sequence[str],
    base_translation: np.ndarray,
    fps: float,
    config: RetargetConfig | None = None,
    smooth: SmoothConfig | None = None,
    objects: ObjectLinearization | None = None,
    reference: np.ndarray | None = None,
) -> SmoothResult:
    """Solve the program of the module docstring from the per-frame solution ``qpos`` (T, H, 19).

    ``objects`` adds the penetration and contact residuals linearised at ``qpos``
    (:mod:`contrack.retarget.object_program`); ``reference`` (T, H, 19) adds the pull toward a given
    motion (``refine``): joint angles (``reference_arm_cost`` / ``reference_hand_cost``) and joint
    velocities (``SmoothConfig.reference_velocity_cost``).
    """
    cfg, scfg = config or RetargetConfig(), smooth or SmoothConfig()
    q0 = np.asarray(qpos, dtype=np.float64)
    T, H, _ = q0.shape
    n = H * N_ARM_HAND
    base = np.asarray(base_translation, dtype=np.float64).reshape(-1, 3)
    x = ca.MX.sym("q", n * T)
    Q = ca.reshape(x, n, T)  # column t = frame t, hands stacked

    terms = []
    cp, co, ct = cfg.palm_position_cost, cfg.palm_orientation_cost / np.sqrt(2.0), cfg.tip_cost
    for h, side in enumerate(sides):
        fk = hand_fk_function(side, base[h]).map(T)  # type: ignore[arg-type]
        pos, rot, tips = fk(Q[h * N_ARM_HAND : (h + 1) * N_ARM_HAND, :])
        terms.append(cp * (pos - ca.DM(targets.palm_pos[:, h].T)))
        terms.append(co * (rot - ca.DM(np.concatenate(targets.palm_rot[:, h], axis=1))))
        terms.append(ct * (tips - ca.DM(targets.tips[:, h].reshape(T * 5, 3).T)))
    if T >= 3:
        terms.append(scfg.acceleration_cost * fps**2 * (Q[:, 2:] - 2 * Q[:, 1:-1] + Q[:, :-2]))
    if objects is not None:
        terms += object_residuals(objects, Q, sides, base, cfg)
    if reference is not None:
        R = ca.DM(np.asarray(reference, np.float64).reshape(T, n).T)
        weight = ca.DM(np.tile(reference_costs(cfg), H))
        terms.append(ca.repmat(weight, 1, T) * (Q - R))
        if T >= 2:
            terms.append(scfg.reference_velocity_cost * fps * ((Q[:, 1:] - Q[:, :-1]) - (R[:, 1:] - R[:, :-1])))
    # In mm^2 rather than m^2: IPOPT's barrier and tolerances assume an objective of order one.
    residual = np.sqrt(OBJECTIVE_SCALE / T) * ca.vertcat(*(ca.reshape(r, -1, 1) for r in terms))
    objective = ca.sumsqr(residual)

    lower = np.concatenate([joint_limits(s).lower for s in sides])  # type: ignore[arg-type]
    upper = np.concatenate([joint_limits(s).upper for s in sides])  # type: ignore[arg-type]
    nlp: dict[str, Any] = {"x": x, "f": objective}
    args: dict[str, Any] = {"x0": q0.reshape(T, n).reshape(-1), "lbx": np.tile(lower, T), "ubx": np.tile(upper, T)}
    if cfg.velocity_limit_scale > 0 and T >= 2:
        step = np.concatenate([cfg.velocity_limit_scale * joint_limits(s).velocity / fps for s in sides])  # type: ignore[arg-type]
        nlp["g"] = ca.reshape(Q[:, 1:] - Q[:, :-1], -1, 1)
        args["lbg"], args["ubg"] = np.tile(-step, T - 1), np.tile(step, T - 1)
    # The warm start must be feasible; float32 storage may leave it a hair outside a bound.
    args["x0"] = np.clip(args["x0"], args["lbx"], args["ubx"])

    opts: dict[str, Any] = {
        "ipopt.print_level": scfg.print_level,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": scfg.max_iterations,
        "ipopt.tol": scfg.tolerance,
        "ipopt.acceptable_tol": scfg.acceptable_tolerance,
        "ipopt.acceptable_iter": 3,
        "ipopt.acceptable_obj_change_tol": 1e-4,
        "ipopt.hessian_approximation": "limited-memory" if scfg.hessian == "limited-memory" else "exact",
    }
    if scfg.hessian == "gauss-newton":
        # A least-squares objective: 2 J^T J is positive semidefinite and exact at zero residual.
        jac = ca.jacobian(residual, x)
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", nlp["g"].shape[0] if "g" in nlp else 0)
        opts["hess_lag"] = ca.Function(
            "hess_gn",
            [x, ca.MX.sym("p", 0), lam_f, lam_g],
            [lam_f * ca.triu(2 * ca.mtimes(jac.T, jac))],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        )
        opts["ipopt.hessian_approximation"] = "exact"
    opts.update({f"ipopt.{k}": v for k, v in scfg.ipopt_options})
    tic = time.perf_counter()
    solver = ca.nlpsol("smooth", "ipopt", nlp, opts)
    f0 = float(ca.Function("f", [x], [objective])(args["x0"]))
    sol = solver(**args)
    seconds = time.perf_counter() - tic
    stats = solver.stats()
    q = np.asarray(sol["x"]).reshape(T, H, N_ARM_HAND)
    q = np.clip(q, lower.reshape(H, N_ARM_HAND), upper.reshape(H, N_ARM_HAND))
    return SmoothResult(
        q, str(stats.get("return_status", "")), int(stats.get("iter_count", 0)), f0, float(sol["f"]), seconds
    )
