"""Where things live in a physics state vector, and vectorised reads/writes of many states at once.

A state is MuJoCo's ``mjSTATE_FULLPHYSICS`` vector: ``[time, qpos (nq), qvel (nv), act (na = 0), ...]``.
In it, per hand ``h`` (file order) the 19 joints in clip order; per free object its free joint
(``qpos``: position, quaternion **w x y z**; ``qvel``: world-frame linear velocity of the body origin,
**body-frame** angular velocity); per hinged child part (ARCTIC) its hinge angle and rate.

:class:`StateLayout` turns ``(N, nstate)`` states into the quantities rewards and observations use
(joints ``(N, H, 19)``, object poses ``(N, O, 3)`` + xyzw ``(N, O, 4)``, world-frame velocities), and builds
states from reference quantities (:meth:`StateLayout.compose`). A hinged part's world pose follows from
its parent's pose and the angle: ``p_j = p_i + R_i (x - Rot(a, theta) y)``, ``R_j = R_i Rot(a, theta)``,
``w_j = w_i + R_i a theta_dot``, ``v_j = v_i + w_i x (p_j - p_i) + (R_i a theta_dot) x (p_j - c)`` with the
world anchor ``c = p_i + R_i x`` (see :mod:`contrack.sim.hinge`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contrack.core.rotations import cross, quat_multiply, quat_rotate, quat_rotate_inv, quat_to_matrix
from contrack.sim.scene import TrackingScene


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as a slice when it is a contiguous increasing run, else unchanged."""
    index = np.asarray(index)
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0] + index.size))
    return index


@dataclass(frozen=True)
class _Hinge:
    obj: int
    parent: int
    angle: int  # state index of the angle
    rate: int  # state index of the rate
    axis: np.ndarray
    x: np.ndarray
    y: np.ndarray


class StateLayout:
    """Index tables of one compiled :class:`~contrack.sim.scene.TrackingScene` (see the module docstring)."""

    def __init__(self, scene: TrackingScene):
        m = scene.model
        self.nq, self.nv = int(m.nq), int(m.nv)
        import mujoco

        self.nstate = mujoco.mj_stateSize(m, int(mujoco.mjtState.mjSTATE_FULLPHYSICS))
        self.qpos0, self.qvel0 = 1, 1 + self.nq
        self.num_hands = scene.num_hands
        self.num_objects = scene.num_objects
        self.joint_qpos = (self.qpos0 + scene.ids.qpos_adr).reshape(-1)  # (H*19,)
        self.joint_qvel = (self.qvel0 + scene.ids.dof_adr).reshape(-1)
        free = [o for o in scene.objects if o.hinge is None]
        self.free_objects = np.array([o.index for o in free], dtype=np.int64)
        self.free_pos = np.array([self.qpos0 + o.qpos_adr + np.arange(3) for o in free], dtype=np.int64).reshape(-1, 3)
        # MuJoCo quaternion w x y z -> gather in x y z w order
        self.free_quat = np.array(
            [self.qpos0 + o.qpos_adr + np.array([4, 5, 6, 3]) for o in free], dtype=np.int64
        ).reshape(-1, 4)
        lin = [self.qvel0 + o.dof_adr + np.arange(3) for o in free]
        self.free_linvel = np.array(lin, dtype=np.int64).reshape(-1, 3)
        self.free_angvel = self.free_linvel + 3
        self.hinges = [
            _Hinge(
                obj=o.index,
                parent=o.hinge.parent,
                angle=self.qpos0 + o.qpos_adr,
                rate=self.qvel0 + o.dof_adr,
                axis=np.asarray(o.hinge.axis, float),
                x=np.asarray(o.hinge.anchor_parent, float),
                y=np.asarray(o.hinge.anchor_child, float),
            )
            for o in scene.objects
            if o.hinge is not None
        ]
        self.all_free = len(self.hinges) == 0 and np.array_equal(self.free_objects, np.arange(self.num_objects))
        # contiguous index runs become slices (views instead of gathers)
        self._jq = _as_slice(self.joint_qpos)
        self._jv = _as_slice(self.joint_qvel)

    # ---- reads ------------------------------------------------------------------------------------
    def joints(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and velocities, each (N, H, 19)."""
        n = len(states)
        q = states[:, self._jq].reshape(n, self.num_hands, -1)
        qd = states[:, self._jv].reshape(n, self.num_hands, -1)
        return q, qd

    def object_poses(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Object positions (N, O, 3) and xyzw orientations (N, O, 4) in the world frame."""
        pos_f = states[:, self.free_pos]
        quat_f = states[:, self.free_quat]  # unit: MuJoCo renormalises free-joint quaternions every step
        if self.all_free:
            return pos_f, quat_f
        n = len(states)
        pos = np.empty((n, self.num_objects, 3))
        quat = np.empty((n, self.num_objects, 4))
        pos[:, self.free_objects], quat[:, self.free_objects] = pos_f, quat_f
        for hj in self.hinges:
            parent_pos, parent_quat = pos[:, hj.parent], quat[:, hj.parent]
            pos[:, hj.obj], quat[:, hj.obj] = self._hinge_pose(parent_pos, parent_quat, states[:, hj.angle], hj)
        return pos, quat

    def object_state(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Object pose and world-frame velocities: pos (N,O,3), quat xyzw (N,O,4), lin (N,O,3), ang (N,O,3)."""
        pos, quat = self.object_poses(states)
        quat_f = quat[:, self.free_objects]
        lin_f = states[:, self.free_linvel]
        # body -> world: w_world = R w_body
        ang_f = np.matmul(quat_to_matrix(quat_f), states[:, self.free_angvel][..., None])[..., 0]
        if self.all_free:
            return pos, quat, lin_f, ang_f
        n = len(states)
        lin = np.empty((n, self.num_objects, 3))
        ang = np.empty((n, self.num_objects, 3))
        lin[:, self.free_objects], ang[:, self.free_objects] = lin_f, ang_f
        for hj in self.hinges:
            p_i, q_i = pos[:, hj.parent], quat[:, hj.parent]
            axis_w = quat_rotate(q_i, np.broadcast_to(hj.axis, p_i.shape)) * states[:, hj.rate, None]
            anchor = p_i + quat_rotate(q_i, np.broadcast_to(hj.x, p_i.shape))
            p_j = pos[:, hj.obj]
            ang[:, hj.obj] = ang[:, hj.parent] + axis_w
            lin[:, hj.obj] = lin[:, hj.parent] + cross(ang[:, hj.parent], p_j - p_i) + cross(axis_w, p_j - anchor)
        return pos, quat, lin, ang

    @staticmethod
    def _hinge_pose(p_i: np.ndarray, q_i: np.ndarray, theta: np.ndarray, hj: _Hinge) -> tuple[np.ndarray, np.ndarray]:
        half = 0.5 * theta[:, None]
        q_h = np.concatenate([np.sin(half) * hj.axis[None], np.cos(half)], axis=1)  # (N, 4) xyzw
        local = hj.x[None] - quat_rotate(q_h, np.broadcast_to(hj.y, (len(theta), 3)))
        return p_i + quat_rotate(q_i, local), quat_multiply(q_i, q_h)

    # ---- writes -----------------------------------------------------------------------------------
    def compose(
        self,
        template: np.ndarray,
        time: np.ndarray,
        qpos: np.ndarray,
        qvel: np.ndarray,
        obj_pos: np.ndarray,
        obj_quat: np.ndarray,
        obj_linvel: np.ndarray,
        obj_angvel: np.ndarray,
        hinge_angle: dict[int, np.ndarray] | None = None,
        hinge_rate: dict[int, np.ndarray] | None = None,
    ) -> np.ndarray:
        """States (N, nstate) from a template state and per-frame quantities (world-frame velocities).

        ``qpos``/``qvel`` (N, H, 19); objects (N, O, ...) with xyzw quaternions; ``hinge_angle``/
        ``hinge_rate`` map a hinged object's index to (N,) values (its pose arrays are then ignored).
        """
        n = len(time)
        states = np.tile(np.asarray(template, np.float64), (n, 1))
        states[:, 0] = time
        states[:, self.joint_qpos] = qpos.reshape(n, -1)
        states[:, self.joint_qvel] = qvel.reshape(n, -1)
        f = self.free_objects
        q = obj_quat[:, f] / np.linalg.norm(obj_quat[:, f], axis=-1, keepdims=True)
        states[:, self.free_pos] = obj_pos[:, f]
        states[:, self.free_quat] = q
        states[:, self.free_linvel] = obj_linvel[:, f]
        states[:, self.free_angvel] = quat_rotate_inv(q, obj_angvel[:, f])  # world -> body
        for hj in self.hinges:
            states[:, hj.angle] = 0.0 if hinge_angle is None else hinge_angle[hj.obj]
            states[:, hj.rate] = 0.0 if hinge_rate is None else hinge_rate[hj.obj]
        return states
