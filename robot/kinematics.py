"""Forward kinematics of a clip's robot: palm pose and fingertip positions in world coordinates.

:class:`RobotKinematics` compiles the robot scene of :mod:`contrack.robot.scene` (no objects, no ground)
once and evaluates ``mj_kinematics`` per frame::

    kin = RobotKinematics(is_rhand, base_translation)
    out = kin.fk(qpos)             # qpos (T, H, 19), clip order
    out.tips[:, h, FINGERS.index("index")]   # (T, 3)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from contrack.robot.mjcf import RobotModelConfig
from contrack.robot.scene import BoundLayout, build_robot_spec
from contrack.robot.spec import N_ARM_HAND


@dataclass(frozen=True)
class FKResult:
    """World-frame hand frames for T frames and H hands (file order).

    Attributes:
        palm_pos: (T, H, 3) origin of ``{side}_hand_link`` (the palm's wrist face).
        palm_rot: (T, H, 3, 3) its rotation matrix (columns = palm axes in world coordinates).
        tips: (T, H, 5, 3) fingertip frame origins, :data:`contrack.robot.spec.FINGERS` order.
    """

    palm_pos: np.ndarray
    palm_rot: np.ndarray
    tips: np.ndarray


class RobotKinematics:
    """Forward kinematics of the arms + hands described by ``is_rhand`` and ``base_translation``."""

    def __init__(
        self,
        is_rhand: Sequence[int] | np.ndarray,
        base_translation: np.ndarray,
        config: RobotModelConfig | None = None,
    ):
        spec, self.layout = build_robot_spec(is_rhand, base_translation, config=config, ground=False)
        self.model: mujoco.MjModel = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.ids: BoundLayout = self.layout.bind(self.model)

    @property
    def n_hands(self) -> int:
        return self.layout.n_hands

    def fk(self, qpos: np.ndarray) -> FKResult:
        """Palm pose and fingertips for ``qpos`` of shape (T, H, 19) (or (H, 19) for one frame -> T = 1)."""
        q = np.asarray(qpos, dtype=np.float64)
        if q.ndim == 2:
            q = q[None]
        if q.ndim != 3 or q.shape[1:] != (self.n_hands, N_ARM_HAND):
            raise ValueError(f"qpos shape {np.shape(qpos)}, expected (T, {self.n_hands}, {N_ARM_HAND})")
        m, d, ids = self.model, self.data, self.ids
        n_frames = q.shape[0]
        qfull = np.tile(m.qpos0, (n_frames, 1))
        qfull[:, ids.qpos_adr.reshape(-1)] = q.reshape(n_frames, -1)

        palm, tips = ids.palm_body, ids.tip_site.reshape(-1)
        xpos = np.empty((n_frames, self.n_hands, 3))
        xmat = np.empty((n_frames, self.n_hands, 9))
        tip_pos = np.empty((n_frames, tips.size, 3))
        for t in range(n_frames):
            d.qpos[:] = qfull[t]
            mujoco.mj_kinematics(m, d)
            xpos[t] = d.xpos[palm]
            xmat[t] = d.xmat[palm]
            tip_pos[t] = d.site_xpos[tips]
        return FKResult(
            palm_pos=xpos,
            palm_rot=xmat.reshape(n_frames, self.n_hands, 3, 3),
            tips=tip_pos.reshape(n_frames, self.n_hands, -1, 3),
        )
