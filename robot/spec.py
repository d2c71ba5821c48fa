"""The xArm7 + XHAND1 embodiment as data: joint names and order, limits, frames, link groups.

Pure data (no MuJoCo import), so every stage can use it: the clip validator checks ``qpos`` against
:func:`joint_limits`, the model builder in :mod:`contrack.robot.mjcf` builds from it, and the exporter
checks velocities and efforts against it.

Numbers are those of the release URDFs the reference clips were made with (``xarm_xhand_{left,right}.urdf``:
xArm7 from UFACTORY xarm_ros, XHAND1 revision "XH-B"); see ``docs/robot.md#sources``.
A test compares every value here with those URDFs.

Joint order per hand (the clip's ``qpos[..., h, :]``): 7 arm joints, then 12 hand joints.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Side = Literal["left", "right"]
SIDES: tuple[Side, Side] = ("left", "right")

TWO_PI = 6.28318530718

ARM_JOINT_NAMES: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 8))
"""xArm7 joints as named in the release URDF (no side prefix there: one arm per file)."""

HAND_JOINT_SUFFIXES: tuple[str, ...] = (
    "thumb_bend_joint",
    "thumb_rota_joint1",
    "thumb_rota_joint2",
    "index_bend_joint",
    "index_joint1",
    "index_joint2",
    "mid_joint1",
    "mid_joint2",
    "ring_joint1",
    "ring_joint2",
    "pinky_joint1",
    "pinky_joint2",
)
"""XHAND1 joints in clip order; the URDF name is ``{side}_hand_{suffix}``."""

N_ARM = len(ARM_JOINT_NAMES)
N_HAND = len(HAND_JOINT_SUFFIXES)
N_ARM_HAND = N_ARM + N_HAND  # 19: one arm and its hand, the joints of ``qpos[..., h, :]``
ARM_SLICE = slice(0, N_ARM)
HAND_SLICE = slice(N_ARM, N_ARM_HAND)

# (lower, upper, effort N m, velocity rad/s), clip order.
_ARM_LIMITS = (
    (-TWO_PI, TWO_PI, 50.0, 3.14),
    (-2.059, 2.0944, 50.0, 3.14),
    (-TWO_PI, TWO_PI, 30.0, 3.14),
    (-0.19198, 3.927, 30.0, 3.14),
    (-TWO_PI, TWO_PI, 30.0, 3.14),
    (-1.69297, 3.14159265359, 20.0, 3.14),
    (-TWO_PI, TWO_PI, 20.0, 3.14),
)
_HAND_LIMITS = (
    (0.0, 1.832, 1.1, 8.63),
    (-0.698, 1.745, 1.1, 8.63),
    (0.0, 1.745, 0.4, 14.38),
    (-0.174, 0.174, 0.4, 14.38),
    (0.0, 1.919, 1.1, 8.63),
    (0.0, 1.919, 0.4, 14.38),
    (0.0, 1.919, 1.1, 8.63),
    (0.0, 1.919, 0.4, 14.38),
    (0.0, 1.919, 1.1, 8.63),
    (0.0, 1.919, 0.4, 14.38),
    (0.0, 1.919, 1.1, 8.63),
    (0.0, 1.919, 0.4, 14.38),
)
# The release right-hand URDF gives pinky_joint2 an effort of 1.4 N m (every other distal joint 0.4,
# probably a typo in the source); we keep the file's value so limits agree with the URDF.
_RIGHT_PINKY2_EFFORT = 1.4


def hand_joint_names(side: Side) -> list[str]:
    """The 12 XHAND1 joint names of one side, in clip order."""
    return [f"{side}_hand_{s}" for s in HAND_JOINT_SUFFIXES]


def urdf_joint_names(side: Side) -> list[str]:
    """The 19 joint names of the release URDF of one side, in clip order."""
    return list(ARM_JOINT_NAMES) + hand_joint_names(side)


def model_joint_names(side: Side) -> list[str]:
    """The 19 joint names in our MuJoCo model: arm joints get a side prefix so two arms can coexist."""
    return [f"{side}_{n}" for n in ARM_JOINT_NAMES] + hand_joint_names(side)


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits of one side, each an array of shape (19,), clip order."""

    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity: np.ndarray


def joint_limits(side: Side) -> JointLimits:
    """Position, effort and velocity limits of one arm + hand, as in the release URDF."""
    table = np.array(_ARM_LIMITS + _HAND_LIMITS, dtype=np.float64)
    if side == "right":
        table[N_ARM + HAND_JOINT_SUFFIXES.index("pinky_joint2"), 2] = _RIGHT_PINKY2_EFFORT
    return JointLimits(table[:, 0].copy(), table[:, 1].copy(), table[:, 2].copy(), table[:, 3].copy())


def side_of(is_rhand: int | bool) -> Side:
    return "right" if int(is_rhand) else "left"


def clip_urdf_name(side: Side) -> str:
    """The ``urdf_name`` a clip stores for one arm + hand of this embodiment (as the release clips do)."""
    return f"xarm7_xhand_{side}_hand.urdf"


CLIP_URDF_NAMES: dict[str, Side] = {clip_urdf_name(s): s for s in SIDES}
"""Every ``urdf_name`` we have a model for, and its side: the release's ``xarm7_xhand_{right,left}_hand.urdf``."""


# ---- frames ---------------------------------------------------------------------------------------

PALM_LINK = "{side}_hand_link"
"""Palm frame: origin on the wrist (mounting) face, -z toward the fingertips, +x to the thumb side."""

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
TIP_LINKS: dict[str, str] = {
    "thumb": "{side}_hand_thumb_rota_tip",
    "index": "{side}_hand_index_rota_tip",
    "middle": "{side}_hand_mid_tip",
    "ring": "{side}_hand_ring_tip",
    "pinky": "{side}_hand_pinky_tip",
}
"""Fingertip frames of the release URDF (fixed marker links at the distal end of each finger)."""

# Mount of the hand on the xArm7 flange (link7), as in the release URDF: xyz 0 0 0.007, rpy 3.14 0 +-1.57.
# The release writes 3.14 / 1.57 (not exact pi, pi/2); we use the same numbers so that its clips drive
# our model to the same hand poses.
MOUNT_XYZ = (0.0, 0.0, 0.007)
MOUNT_RPY: dict[str, tuple[float, float, float]] = {"right": (3.14, 0.0, 1.57), "left": (3.14, 0.0, -1.57)}

DEFAULT_BASE_Y = 0.4
"""Bimanual clips put the right arm base at (0, -0.4, 0) and the left at (0, +0.4, 0)."""

# ---- collision and contact links ------------------------------------------------------------------

COLLISION_LINK_SUFFIXES: tuple[str, ...] = (
    "hand_link",
    "hand_index_bend_link",
    "hand_thumb_rota_link1",
    "hand_thumb_rota_link2",
    "hand_index_rota_link1",
    "hand_index_rota_link2",
    "hand_mid_link1",
    "hand_mid_link2",
    "hand_ring_link1",
    "hand_ring_link2",
    "hand_pinky_link1",
    "hand_pinky_link2",
)
"""The 12 hand links per side that collide (as in the release); the arm and the rest do not."""

# ---- actuators (docs/robot.md#actuators) ----------------------------------------------------------

ARM_KP, ARM_KD, ARM_EFFORT = 1000.0, 50.0, 50.0
HAND_KP, HAND_KD, HAND_EFFORT = 100.0, 10.0, 1.0
