"""A mink limit for frame-by-frame IK: joint velocity limits across frames, plus a per-iteration trust region.

mink's :class:`mink.VelocityLimit` bounds *one* IK step, ``|dq| <= v_max dt``. Retargeting iterates
several steps per frame until the targets are met, so that bound would either be too loose (k steps move
k times further) or, with ``dt / k``, too tight. :class:`FrameVelocityLimit` bounds what the velocity
limit is about, the change from the previous frame's solution::

    q_prev - v_max dt  <=  q + dq  <=  q_prev + v_max dt        (dt = 1 / fps)

and additionally ``|dq| <= max_step`` for each step (a trust region that keeps Gauss-Newton steps from
far-away targets stable). Joint position limits stay with mink's :class:`mink.ConfigurationLimit`.
The frame box always contains the current ``q`` (it started at ``q_prev`` and every step stayed in the
box), so the QP stays feasible.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np
from mink.limits import Constraint


class FrameVelocityLimit(mink.Limit):
    """``|q + dq - q_ref| <= max_change`` on the chosen dofs and ``|dq| <= max_step`` on all.

    Args:
        model: the MuJoCo model (hinge joints only: qpos and qvel indices coincide).
        max_change: (nv,) largest change per frame of each dof (rad); ``inf`` where unlimited, 0 to
            freeze a dof.
        max_step: largest change of any dof in one iteration (rad).

    Call :meth:`set_reference` with the previous frame's ``q`` before each frame, and
    :meth:`release` for a frame without velocity limits (the first one).
    """

    def __init__(self, model: mujoco.MjModel, max_change: np.ndarray, max_step: float):
        if model.nq != model.nv:
            raise ValueError("FrameVelocityLimit supports hinge/slide joints only (nq == nv)")
        self.max_change = np.asarray(max_change, dtype=np.float64).reshape(model.nv)
        self.max_step = float(max_step)
        self.frozen = self.max_change == 0.0
        self._q_ref = np.zeros(model.nv)
        self._active = False
        eye = np.eye(model.nv)
        self._G = np.vstack([eye, -eye])
        self._h = np.empty(2 * model.nv)

    def set_reference(self, q_ref: np.ndarray) -> None:
        """Bound the next frame's solution around ``q_ref`` (the previous frame's solution)."""
        self._q_ref[:] = q_ref
        self._active = True

    def release(self, q_ref: np.ndarray) -> None:
        """No velocity box for the next frame (frozen dofs stay at ``q_ref``), trust region only."""
        self._q_ref[:] = q_ref
        self._active = False

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> Constraint:
        del dt  # The box is per frame; mink's step dt is irrelevant.
        n = self._q_ref.size
        upper = np.full(n, self.max_step)
        lower = np.full(n, self.max_step)  # as a bound on -dq
        offset = configuration.q - self._q_ref
        if self._active:
            np.minimum(upper, self.max_change - offset, out=upper)
            np.minimum(lower, self.max_change + offset, out=lower)
        else:
            upper[self.frozen] = -offset[self.frozen]
            lower[self.frozen] = offset[self.frozen]
        # Rounding can leave q a hair outside the box; never hand the QP an empty interval.
        np.maximum(upper, -lower, out=upper)
        self._h[:n] = upper
        self._h[n:] = lower
        return Constraint(G=self._G, h=self._h)
