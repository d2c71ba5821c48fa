"""The env's guidance bookkeeping: per-env gains of the two guidance wrenches, the wrench of the last step.

Two channels, both applied to the object bodies through ``xfrc_applied`` and summed:

* **object pose** (:class:`contrack.sim.virtual_object.VirtualObjectController`): a PD wrench pulling each
  object toward its reference pose; gains ``k_p`` (and optionally ``k_d``) per env
  (:meth:`contrack.sim.env.TrackingEnv.set_virtual_gain`);
* **contact points** (:class:`contrack.sim.contact_guidance.ContactGuidanceController`): the reference
  contact points pulled toward the robot links; stiffnesses of attached and free sites per env
  (:meth:`contrack.sim.env.TrackingEnv.set_contact_gain`).

Each controller is built on the first non-zero gain of its channel, so an env never guided pays nothing;
while every stepped env has all gains 0 the step carries no wrench at all (exactly the env without guidance).
"""

from __future__ import annotations

import numpy as np

from contrack.sim.config import VirtualObjectConfig
from contrack.sim.contact_guidance import ContactGuidanceController
from contrack.sim.reference import Reference
from contrack.sim.scene import TrackingScene
from contrack.sim.state import StateLayout
from contrack.sim.virtual_object import ObjectInertia, VirtualObjectController


def _per_env(values: np.ndarray | float, n: int, what: str) -> np.ndarray:
    v = np.broadcast_to(np.asarray(values, dtype=np.float64), (n,)).copy()
    if not np.isfinite(v).all() or (v < 0).any():
        raise ValueError(f"{what} must be finite and >= 0")
    return v


class EnvGuidance:
    """Per-env gains of both channels and the last step's total wrench (see the module docstring).

    Args:
        scene, layout, reference, config: what the controllers are built from.
        num_envs: N.
        supported: whether the physics backend applies body wrenches (``xfrc_applied``).
    """

    def __init__(
        self,
        scene: TrackingScene,
        layout: StateLayout,
        reference: Reference,
        config: VirtualObjectConfig,
        num_envs: int,
        supported: bool,
    ):
        self._build = (scene, layout, reference, config)
        self.supported = supported
        self.body = ObjectInertia(scene)
        self.controller: VirtualObjectController | None = None
        self.contact_controller: ContactGuidanceController | None = None
        self.gains = np.zeros(num_envs)
        self.damping: np.ndarray | None = None
        self.contact_attach = np.zeros(num_envs)
        self.contact_free = np.zeros(num_envs)
        self.on = False  # some env has a non-zero object-pose gain or damping
        self.contact_on = False  # some env has a non-zero contact stiffness
        self._wrench = np.zeros((num_envs, scene.num_objects, 6))
        self._wrench_set = False

    def _check_supported(self) -> None:
        if not self.supported:
            raise ValueError("this physics backend does not support body wrenches (virtual object controller)")

    def set_gain(self, gains: np.ndarray | float, damping: np.ndarray | float | None = None) -> None:
        """Object-pose channel; see :meth:`contrack.sim.env.TrackingEnv.set_virtual_gain`."""
        n = len(self.gains)
        g = _per_env(gains, n, "virtual object gains")
        d = None if damping is None else _per_env(damping, n, "virtual object damping")
        on = bool((g > 0).any() or (d is not None and (d > 0).any()))
        if on and self.controller is None:
            self._check_supported()
            self.controller = VirtualObjectController(*self._build)
        self.gains, self.damping, self.on = g, d, on

    def set_contact_gain(self, attach: np.ndarray | float, free: np.ndarray | float | None = None) -> None:
        """Contact channel; see :meth:`contrack.sim.env.TrackingEnv.set_contact_gain`."""
        n = len(self.gains)
        a = _per_env(attach, n, "contact guidance gains")
        f = a.copy() if free is None else _per_env(free, n, "contact guidance gains")
        on = bool((a > 0).any() or (f > 0).any())
        if on and self.contact_controller is None:
            self._check_supported()
            self.contact_controller = ContactGuidanceController(*self._build)
        self.contact_attach, self.contact_free, self.contact_on = a, f, on

    @property
    def wrench(self) -> np.ndarray:
        """(N, O, 6) the wrench each env received in the last step (zeros for envs not stepped or without gain)."""
        return self._wrench.copy()

    def assistance(self) -> np.ndarray:
        """(N, O) :meth:`ObjectInertia.assistance` of the last step's wrench (zeros when never guided)."""
        return self.body.assistance(self._wrench)

    def xfrc(
        self, states: np.ndarray, frames: np.ndarray, ids: np.ndarray | None, link_pos: np.ndarray
    ) -> np.ndarray | None:
        """``xfrc_applied`` rows for the envs about to step (``ids``, None = all; ``states`` and ``link_pos``
        (N, H, L, 3) of all N envs, before the step; ``frames`` theirs), or None when none of them has a gain.
        Records the wrench."""
        if self._wrench_set:
            self._wrench.fill(0.0)
            self._wrench_set = False
        sel = slice(None) if ids is None else ids
        total: np.ndarray | None = None
        if self.on and self.controller is not None:
            g = self.gains[sel]
            d = None if self.damping is None else self.damping[sel]
            active = (g > 0) if d is None else ((g > 0) | (d > 0))
            if active.any():
                total = self.controller.wrench(states[sel], frames, g, d)
                total[~active] = 0.0
        if self.contact_on and self.contact_controller is not None:
            a, f = self.contact_attach[sel], self.contact_free[sel]
            if ((a > 0) | (f > 0)).any():
                w = self.contact_controller.wrench(states[sel], link_pos[sel], frames, a, f)
                total = w if total is None else total + w
        if total is None:
            return None
        self._wrench[sel] = total
        self._wrench_set = True
        return self.body.xfrc(total)


__all__ = ["EnvGuidance"]
