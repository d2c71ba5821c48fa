"""Virtual contact guidance: the clip's reference contact points on each object pulled toward the robot links.

SPIDER's guidance (docs/baselines.md#virtual-contact-guidance): every reference contact point of an object
is a *site* on the object; while the reference says its link touches the object, the site is pulled toward
that robot link, otherwise toward where the site is under the reference object pose; the strength is annealed
to zero over the optimiser iterations by the driver (:mod:`contrack.baselines.spider`). SPIDER attaches the
sites with soft equality constraints to mocap bodies (a kinematic target, so the robot feels nothing); here
each site gets a damped spring force on the object alone, applied with the object-pose controller's
``xfrc_applied`` channel (:mod:`contrack.sim.guidance`).

Sites: the (hand ``h``, link ``l``) pairs that touch object ``o`` in some frame of the reference
(``S_o`` of them). A site's object-frame point ``y`` is the reference contact point of the frame while that
link is in contact, and the mean of its contact points over the clip otherwise (SPIDER's site position: the
mean contact point). Per env, at the step scored against reference frame ``f`` (computed from the pre-step
state, held over the physics sub-steps)::

    p_i = x_o + R_o y_i                              the site in the world, at the object's current pose
    target_i = s_{h,l}                               the link's collision-primitive centre (attached site)
             = x_o* + R_o* y_i                       the site at the reference pose (free site)
    F_i = (m_o / S_o) (k (target_i - p_i) + k_d (u_i - v_i)),   k = k_attach or k_free
    F = sum_i F_i,   tau = sum_i (p_i - c_o) x F_i  (about the centre of mass c_o)

with ``v_i`` the site's velocity and ``u_i`` its velocity under the reference motion, ``k_d = 2 zeta sqrt(k)``
(``zeta`` = :attr:`~contrack.sim.config.VirtualObjectConfig.damping_ratio`); the force and the angular
acceleration it commands are capped like the object-pose controller's (``max_linear_accel``,
``max_angular_accel``, by scaling the whole wrench). Gains are per unit mass (1/s^2) and split over the
sites, so when every site agrees the object feels the stiffness ``k`` of the object-pose controller. The link
positions are the ``framepos`` sensors of the scene (:mod:`contrack.sim.scene`), read at the last physics
sub-step of the previous action step (half a physics step, 1/120 s, before the state the wrench is computed
from).
"""

from __future__ import annotations

import numpy as np

from contrack.core.rotations import cross, quat_rotate
from contrack.sim.config import VirtualObjectConfig
from contrack.sim.reference import Reference
from contrack.sim.scene import TrackingScene
from contrack.sim.state import StateLayout
from contrack.sim.virtual_object import ObjectInertia


class ContactGuidanceController:
    """Computes the contact-guidance wrenches of the module docstring for a batch of states.

    Args:
        scene: the compiled clip scene (object bodies, link position sensors).
        layout: its state layout.
        reference: the 60 Hz reference (contact flags and object-frame points, object poses).
        config: damping ratio and caps.
    """

    def __init__(
        self, scene: TrackingScene, layout: StateLayout, reference: Reference, config: VirtualObjectConfig | None = None
    ):
        self.config = config or VirtualObjectConfig()
        self.layout = layout
        self.body = ObjectInertia(scene)
        self.ref = reference
        c = reference.contact  # (T, O, H, L)
        self.sites: np.ndarray = np.asarray(c.any(axis=0))  # (O, H, L)
        count = c.sum(axis=0)
        mean = reference.contact_points.sum(axis=0) / np.maximum(count, 1)[..., None]
        self.mean_point = np.where(self.sites[..., None], mean, 0.0)  # (O, H, L, 3)
        self.num_sites = self.sites.sum(axis=(1, 2))  # (O,)
        self.link_pos_index = scene.link_pos_adr[..., None] + np.arange(3)  # (H, L, 3) into sensordata

    def link_positions(self, sensordata: np.ndarray) -> np.ndarray:
        """(n, H, L, 3) the link positions in ``sensordata`` (n, nsensordata)."""
        return sensordata[:, self.link_pos_index]

    def wrench(
        self, states: np.ndarray, link_pos: np.ndarray, frames: np.ndarray, attach: np.ndarray, free: np.ndarray
    ) -> np.ndarray:
        """(n, O, 6) world-frame ``[force, torque]`` at each object's centre of mass.

        Args:
            states: (n, nstate) pre-step physics states.
            link_pos: (n, H, L, 3) world positions of the links (:meth:`link_positions`).
            frames: (n,) the reference frame of the step.
            attach: (n,) stiffness of the sites whose link is in contact (1/s^2).
            free: (n,) stiffness of the other sites (1/s^2).
        """
        cfg, ref, body = self.config, self.ref, self.body
        f = np.asarray(frames, dtype=np.int64)
        pos, quat, lin, ang = self.layout.object_state(states)  # (n, O, ...)
        in_contact = ref.contact[f]  # (n, O, H, L)
        y = np.where(in_contact[..., None], ref.contact_points[f], self.mean_point[None])  # (n, O, H, L, 3)
        k = np.where(in_contact, attach[:, None, None, None], free[:, None, None, None]) * self.sites[None]
        kd = 2.0 * cfg.damping_ratio * np.sqrt(k)
        q = quat[:, :, None, None, :]
        arm = quat_rotate(np.broadcast_to(q, (*y.shape[:-1], 4)), y)  # R_o y
        p = pos[:, :, None, None, :] + arm
        v = lin[:, :, None, None, :] + cross(np.broadcast_to(ang[:, :, None, None, :], arm.shape), arm)
        q_ref = np.broadcast_to(ref.obj_quat[f][:, :, None, None, :], (*y.shape[:-1], 4))
        arm_ref = quat_rotate(q_ref, y)
        w_ref = np.broadcast_to(ref.obj_angvel[f][:, :, None, None, :], arm_ref.shape)
        u = ref.obj_linvel[f][:, :, None, None, :] + cross(w_ref, arm_ref)
        target = np.where(
            in_contact[..., None], link_pos[:, None], ref.obj_pos[f][:, :, None, None, :] + arm_ref
        )  # (n, O, H, L, 3)
        per_site = (body.mass / np.maximum(self.num_sites, 1))[None, :, None, None, None]
        force_i = per_site * (k[..., None] * (target - p) + kd[..., None] * (u - v))
        com = pos + quat_rotate(quat, np.broadcast_to(body.ipos, pos.shape))
        force = force_i.sum(axis=(2, 3))  # (n, O, 3)
        torque = cross(p - com[:, :, None, None, :], force_i).sum(axis=(2, 3))
        # caps: scale the whole wrench so |F| / m and |I_w^-1 tau| stay within the controller's limits
        acc = np.linalg.norm(force, axis=-1) / body.mass[None]
        alpha = np.linalg.norm(body.world_inverse_inertia_times(quat, torque), axis=-1)
        scale = np.minimum(
            1.0,
            np.minimum(
                cfg.max_linear_accel / np.maximum(acc, 1e-300), cfg.max_angular_accel / np.maximum(alpha, 1e-300)
            ),
        )[..., None]
        out = np.empty((*pos.shape[:2], 6))
        out[..., :3] = force * scale
        out[..., 3:] = torque * scale
        return out
