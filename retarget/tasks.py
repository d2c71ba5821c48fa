"""A mink task for many point targets at once: the fingertips of every hand in one residual.

:class:`SitePositionsTask` is what N position-only :class:`mink.FrameTask` objects on sites would be
(identical minimiser), stacked into one ``3N`` residual: the error is ``site_xpos - target`` in world
coordinates and the Jacobian is MuJoCo's ``mj_jacSite`` translational part. One task instead of ten keeps
the per-iteration Python overhead of the bimanual IK small; targets are written in place
(:attr:`targets`), so nothing is allocated per frame.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np


class SitePositionsTask(mink.Task):
    """Drive the world positions of ``site_ids`` to :attr:`targets` (N, 3).

    Args:
        model: the MuJoCo model.
        site_ids: (N,) site ids.
        cost: weight per metre, a scalar or one value per site (N,).
        gain, lm_damping: as in :class:`mink.Task`.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        site_ids: np.ndarray,
        cost: float | np.ndarray,
        gain: float = 1.0,
        lm_damping: float = 0.0,
    ):
        self.site_ids = np.asarray(site_ids, dtype=int).reshape(-1)
        n = self.site_ids.size
        per_site = np.broadcast_to(np.asarray(cost, dtype=np.float64), (n,))
        super().__init__(cost=np.repeat(per_site, 3), gain=gain, lm_damping=lm_damping)
        self.k = 3 * n
        self.targets = np.zeros((n, 3))
        self._jac = np.zeros((self.k, model.nv))

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        return (configuration.data.site_xpos[self.site_ids] - self.targets).reshape(-1)

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        model, data, jac = configuration.model, configuration.data, self._jac
        for i, site in enumerate(self.site_ids):
            mujoco.mj_jacSite(model, data, jac[3 * i : 3 * i + 3], None, int(site))
        return jac

    def distances(self, configuration: mink.Configuration) -> np.ndarray:
        """(N,) current distance of each site from its target (m)."""
        return np.linalg.norm(configuration.data.site_xpos[self.site_ids] - self.targets, axis=1)
