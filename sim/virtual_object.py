"""Virtual object controllers: a PD wrench pulling each object body toward its reference pose.

Used as *guidance* by drivers that want the object to follow its track while the hand learns or searches
to hold it: the SPIDER-like sampler (:mod:`contrack.baselines.spider`, gain annealed to zero over the
optimiser iterations) and the DexMachina-like trainer preset (gains decaying as tracking improves). The
environment applies it through MuJoCo's ``xfrc_applied`` (see :meth:`contrack.sim.env.TrackingEnv.set_virtual_gain`;
the env's per-env gains and wrenches: :mod:`contrack.sim.guidance`).

Law, per env ``n`` and object body ``o`` at the step scored against reference frame ``f`` (computed once
per action step from the **pre-step** state and held, as ``xfrc_applied``, over the ``decimation`` = 2
physics sub-steps; the wrench acts at the body's centre of mass, world frame)::

    F = m   * clip( k_p (c_ref - c) + k_d (v_ref - v),  |.| <= max_linear_accel )
    tau = I_w @ clip( k_p rotvec(q_ref q^-1) + k_d (w_ref - w),  |.| <= max_angular_accel )

with ``c`` / ``v`` the centre of mass and its velocity (from the body origin pose / velocity and the body's
``ipos``), ``q`` / ``w`` the orientation and world angular velocity, ``m`` the body mass and ``I_w`` its
world-frame inertia tensor; the reference side uses the 60 Hz reference pose at ``f`` and its
finite-difference velocities. Damping acts on the velocity error relative to the reference motion (pure
velocity damping when the reference is at rest).

Units: gains are **per unit mass / inertia**, so one number means the same on every clip:
``k_p`` in 1/s^2 (N/m per kg; N m/rad per kg m^2), ``k_d`` in 1/s. The default damping is critical,
``k_d = 2 * damping_ratio * sqrt(k_p)``; a caller may give ``k_d`` explicitly (DexMachina decays k_p and
k_v separately). Reference numbers: ``k_p = 400`` is a 20 rad/s (3.2 Hz) spring whose static sag under
gravity alone is 9.81 / 400 = 2.5 cm; with the zero-order hold over 1/60 s the critically damped loop is
stable for ``k_p`` up to about 2000 (``k_d dt < 1.5``). There is **no gravity compensation**: a gain that
decays to zero hands the full weight back to the robot smoothly. ``k_p = 0`` (and ``k_d = 0``) means no
wrench at all; the environment then steps exactly as without the controller (the rollout's control spec
does not even include ``xfrc_applied``).

ARCTIC: a hinged child part is a body too and gets its own wrench (pulling both parts drives the hinge
angle toward its reference as well).
"""

from __future__ import annotations

import numpy as np

from contrack.core.rotations import cross, quat_multiply, quat_rotate, quat_rotate_inv
from contrack.sim.config import VirtualObjectConfig
from contrack.sim.reference import Reference
from contrack.sim.scene import TrackingScene
from contrack.sim.state import StateLayout

DEFAULT_GAIN = 400.0
"""A reference stiffness (1/s^2): the sampler's starting guidance gain."""


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) of xyzw quaternions (..., 4), shortest way (|angle| <= pi)."""
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:4])
    # angle / s -> 2 / w as s -> 0 (w -> 1)
    factor = np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 2.0 / np.maximum(q[..., 3:4], 1e-12))
    return v * factor


def _clip_norm(x: np.ndarray, limit: float) -> np.ndarray:
    if not np.isfinite(limit):
        return x
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    return x * np.minimum(1.0, limit / np.maximum(norm, 1e-300))


class ObjectInertia:
    """The object bodies' masses and inertias (nominal model), and the wrench arithmetic both guidance
    controllers share (this one and :class:`contrack.sim.contact_guidance.ContactGuidanceController`)."""

    def __init__(self, scene: TrackingScene):
        m = scene.model
        self.nbody = int(m.nbody)
        self.body_ids = np.array([o.body_id for o in scene.objects], dtype=np.int64)  # (O,)
        self.mass = np.asarray(m.body_mass[self.body_ids], dtype=np.float64)  # (O,)
        self.inertia = np.asarray(m.body_inertia[self.body_ids], dtype=np.float64)  # (O, 3) principal
        iq = np.asarray(m.body_iquat[self.body_ids], dtype=np.float64)  # w x y z
        self.iquat = np.concatenate([iq[:, 1:], iq[:, :1]], axis=1)  # xyzw, body -> inertia frame
        self.ipos = np.asarray(m.body_ipos[self.body_ids], dtype=np.float64)  # (O, 3) body frame

    def world_inertia_times(self, quat: np.ndarray, alpha: np.ndarray) -> np.ndarray:
        """(n, O, 3) ``I_w alpha`` for body orientations ``quat`` (n, O, 4): ``R_i diag(I) R_i^T alpha``,
        ``R_i = R_body R_iquat``."""
        q_i = quat_multiply(quat, np.broadcast_to(self.iquat, quat.shape))
        return quat_rotate(q_i, self.inertia * quat_rotate_inv(q_i, alpha))

    def world_inverse_inertia_times(self, quat: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """(n, O, 3) ``I_w^-1 tau`` (the angular acceleration a torque commands)."""
        q_i = quat_multiply(quat, np.broadcast_to(self.iquat, quat.shape))
        return quat_rotate(q_i, quat_rotate_inv(q_i, tau) / np.maximum(self.inertia, 1e-300))

    def assistance(self, wrench: np.ndarray) -> np.ndarray:
        """(n, O) how much a guidance wrench (n, O, 6) helped, in units of the object's weight (dimensionless).

        ``|F| / (m g) + |tau| / (m g r)``, ``r`` the radius of gyration ``sqrt(mean(I) / m)``: 1.0 = the
        controller carries the full weight (or an equivalent torque). A driver can penalise it so that,
        under guidance, plans whose hand does the work score better.
        """
        g = 9.81
        r = np.sqrt(self.inertia.mean(axis=1) / np.maximum(self.mass, 1e-12))
        f = np.linalg.norm(wrench[..., :3], axis=-1) / (self.mass * g)
        t = np.linalg.norm(wrench[..., 3:], axis=-1) / (self.mass * g * np.maximum(r, 1e-6))
        return f + t

    def xfrc(self, wrench: np.ndarray) -> np.ndarray:
        """(n, nbody * 6) ``xfrc_applied`` rows (zeros except the object bodies) of object wrenches (n, O, 6)."""
        out = np.zeros((len(wrench), self.nbody, 6))
        out[:, self.body_ids] = wrench
        return out.reshape(len(wrench), -1)


class VirtualObjectController:
    """Computes the object wrenches of the module docstring for a batch of states.

    Args:
        scene: the compiled clip scene (object body ids, masses, inertias).
        layout: its state layout.
        reference: the 60 Hz reference the wrench pulls toward.
        config: damping ratio and caps.
    """

    def __init__(
        self, scene: TrackingScene, layout: StateLayout, reference: Reference, config: VirtualObjectConfig | None = None
    ):
        self.config = config or VirtualObjectConfig()
        self.layout = layout
        self.body = body = ObjectInertia(scene)
        self.nbody, self.body_ids = body.nbody, body.body_ids
        self.mass, self.inertia, self.iquat, self.ipos = body.mass, body.inertia, body.iquat, body.ipos
        self.ref = reference
        ipos = np.broadcast_to(self.ipos, reference.obj_pos.shape)
        r_ipos = quat_rotate(reference.obj_quat, ipos)
        self._ref_com = reference.obj_pos + r_ipos  # (T, O, 3)
        self._ref_com_vel = reference.obj_linvel + cross(reference.obj_angvel, r_ipos)

    def default_damping(self, gains: np.ndarray) -> np.ndarray:
        """``2 * damping_ratio * sqrt(k_p)`` (1/s)."""
        return 2.0 * self.config.damping_ratio * np.sqrt(np.maximum(gains, 0.0))

    def wrench(
        self, states: np.ndarray, frames: np.ndarray, gains: np.ndarray, damping: np.ndarray | None = None
    ) -> np.ndarray:
        """(n, O, 6) world-frame ``[force, torque]`` at each object's centre of mass.

        Args:
            states: (n, nstate) pre-step physics states.
            frames: (n,) reference frame of the step.
            gains: (n,) ``k_p`` (1/s^2), 0 = no wrench.
            damping: (n,) ``k_d`` (1/s); default critical (see :meth:`default_damping`).
        """
        cfg = self.config
        gains = np.asarray(gains, dtype=np.float64).reshape(-1, 1, 1)
        kd = self.default_damping(gains) if damping is None else np.asarray(damping, np.float64).reshape(-1, 1, 1)
        pos, quat, lin, ang = self.layout.object_state(states)
        r_ipos = quat_rotate(quat, np.broadcast_to(self.ipos, pos.shape))
        com = pos + r_ipos
        com_vel = lin + cross(ang, r_ipos)
        f = np.asarray(frames, dtype=np.int64)
        acc = gains * (self._ref_com[f] - com) + kd * (self._ref_com_vel[f] - com_vel)
        acc = _clip_norm(acc, cfg.max_linear_accel)
        q_ref = self.ref.obj_quat[f]
        err = quat_to_rotvec(quat_multiply(q_ref, np.concatenate([-quat[..., :3], quat[..., 3:]], axis=-1)))
        alpha = _clip_norm(gains * err + kd * (self.ref.obj_angvel[f] - ang), cfg.max_angular_accel)
        tau = self.body.world_inertia_times(quat, alpha)
        out = np.empty((*pos.shape[:2], 6))
        out[..., :3] = self.mass[None, :, None] * acc
        out[..., 3:] = tau
        return out

    def assistance(self, wrench: np.ndarray) -> np.ndarray:
        """(n, O) how much the controller helped, in object weights (:meth:`ObjectInertia.assistance`)."""
        return self.body.assistance(wrench)

    def xfrc(self, wrench: np.ndarray) -> np.ndarray:
        """(n, nbody * 6) ``xfrc_applied`` rows from :meth:`wrench`'s output (:meth:`ObjectInertia.xfrc`)."""
        return self.body.xfrc(wrench)


__all__ = [
    "DEFAULT_GAIN",
    "VirtualObjectConfig",
    "VirtualObjectController",
    "ObjectInertia",
    "quat_to_rotvec",
]  # config re-exported
