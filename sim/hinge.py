"""Fit a revolute joint between two object parts from their pose tracks (ARCTIC articulated objects).

The release's recipe (docs/simulation.md#articulated-objects), in the parent part's frame:

* relative motion: ``R_rel(t) = R_i(t)^T R_j(t)``, ``p_rel(t) = R_i(t)^T (p_j(t) - p_i(t))``;
* axis: the direction of the relative rotation vector ``log(R_rel(t))`` of largest norm;
* angle: ``theta(t) = log(R_rel(t)) . axis`` (so the model is ``R_rel = Rot(axis, theta)``: at theta = 0
  the child's frame has the parent's orientation, true for ARCTIC's shared canonical part frames);
* anchor: least squares over all frames of ``x - R_rel(t) y = p_rel(t)``, where ``x`` is the anchor in
  the parent frame and ``y`` the same point in the child frame (minimum-norm solution; for ARCTIC both
  parts share one translation track, so ``x = y = 0``);
* limits: the clip's range of ``theta``.

In the simulator the child part is a body under the parent part at ``x - y`` with a hinge at ``y`` about
``axis`` (see :mod:`contrack.sim.scene`); its pose at angle theta is then exactly
``p_rel = x - Rot(axis, theta) y``, ``R_rel = Rot(axis, theta)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class HingeFit:
    """A fitted hinge between parent part ``parent`` and child part ``child`` (object indices).

    Attributes:
        axis: (3,) unit axis, parent frame (= child frame at theta = 0).
        anchor_parent: (3,) ``x``, the anchor in the parent frame.
        anchor_child: (3,) ``y``, the anchor in the child frame.
        lower, upper: joint range (rad), the clip's range of theta.
        angles: (T,) theta per frame of the tracks it was fitted on.
        residual_rad: largest angle between ``R_rel(t)`` and ``Rot(axis, theta(t))`` (fit quality).
        residual_m: largest position residual of the anchor model (m).
    """

    parent: int
    child: int
    axis: np.ndarray
    anchor_parent: np.ndarray
    anchor_child: np.ndarray
    lower: float
    upper: float
    angles: np.ndarray
    residual_rad: float
    residual_m: float

    @property
    def body_pos(self) -> np.ndarray:
        """Position of the child body in the parent body frame (at theta = 0)."""
        return self.anchor_parent - self.anchor_child


def relative_motion(
    p_i: np.ndarray, q_i_xyzw: np.ndarray, p_j: np.ndarray, q_j_xyzw: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(R_rel (T, 3, 3), p_rel (T, 3))`` of part j in part i's frame."""
    r_i = Rotation.from_quat(np.asarray(q_i_xyzw, np.float64))
    r_j = Rotation.from_quat(np.asarray(q_j_xyzw, np.float64))
    r_rel = (r_i.inv() * r_j).as_matrix()
    p_rel = r_i.inv().apply(np.asarray(p_j, np.float64) - np.asarray(p_i, np.float64))
    return r_rel, p_rel


def hinge_angles(r_rel: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """theta(t) = log(R_rel(t)) . axis."""
    return Rotation.from_matrix(r_rel).as_rotvec() @ np.asarray(axis, np.float64)


def fit_hinge(
    parent: int,
    child: int,
    p_i: np.ndarray,
    q_i_xyzw: np.ndarray,
    p_j: np.ndarray,
    q_j_xyzw: np.ndarray,
) -> HingeFit:
    """Fit the hinge joining child part j to parent part i from their (T, 3) / (T, 4) xyzw tracks."""
    r_rel, p_rel = relative_motion(p_i, q_i_xyzw, p_j, q_j_xyzw)
    rotvec = Rotation.from_matrix(r_rel).as_rotvec()
    norms = np.linalg.norm(rotvec, axis=1)
    k = int(np.argmax(norms))
    # with no relative motion any axis will do (zero range)
    axis = np.array([0.0, 0.0, 1.0]) if norms[k] < 1e-9 else rotvec[k] / norms[k]
    angles = rotvec @ axis

    # x - R_rel(t) y = p_rel(t), stacked over frames: A (3T, 6) [x; y] = b (3T,)
    n = len(p_rel)
    a = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)), -r_rel], axis=2).reshape(3 * n, 6)
    sol, *_ = np.linalg.lstsq(a, p_rel.reshape(-1), rcond=1e-10)
    x, y = sol[:3], sol[3:]

    model_rot = Rotation.from_rotvec(angles[:, None] * axis[None, :])
    resid_rot = (model_rot.inv() * Rotation.from_matrix(r_rel)).magnitude()
    resid_pos = np.linalg.norm(x[None] - model_rot.apply(y) - p_rel, axis=1)
    return HingeFit(
        parent=parent,
        child=child,
        axis=axis,
        anchor_parent=x,
        anchor_child=y,
        lower=float(angles.min()),
        upper=float(angles.max()),
        angles=angles,
        residual_rad=float(resid_rot.max()),
        residual_m=float(resid_pos.max()),
    )
