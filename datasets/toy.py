"""A tiny generated clip: one right xArm7 + XHAND1 carrying a box. No data files needed.

Used as a fast fixture by tests and as the smallest input the stages accept. The arm sweeps a smooth
arc from the release's default pose while the fingers hold a partial grasp; the box is rigidly attached
below the palm, so the object track is exactly what the robot reference implies.
"""

from __future__ import annotations

import numpy as np

from contrack.core.rotations import matrix_to_quat
from contrack.datasets.clip import Clip, ClipMeta, ObjectTrack
from contrack.robot.kinematics import RobotKinematics
from contrack.robot.spec import HAND_JOINT_SUFFIXES, N_ARM, N_ARM_HAND, joint_limits

HOME_ARM = np.array([0.0, 0.0, 0.0, 0.22, 3.14, 1.33, 0.0])
"""The release's default arm pose: palm facing down, fingers along +x, palm about 0.17 m above the base."""


def box_mesh(half: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and outward-wound triangles (12, 3) of a cube with half-extent ``half``."""
    v = np.array([[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)], np.float32)
    f = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ],
        np.uint32,
    )
    return v, f


def make_toy_clip(seconds: float = 2.0, fps: float = 30.0, box_half: float = 0.03) -> Clip:
    """One arm moving a box held under its palm.

    Args:
        seconds: clip duration.
        fps: raw frame rate.
        box_half: half-extent of the cube (m).
    """
    T = int(round(seconds * fps))
    t = np.arange(T) / fps
    phase = 0.5 * (1.0 - np.cos(np.pi * t / seconds))  # 0 -> 1, smooth at both ends
    qpos = np.zeros((T, 1, N_ARM_HAND))
    qpos[:, 0, :N_ARM] = HOME_ARM
    qpos[:, 0, 0] += 0.35 * np.sin(2.0 * np.pi * phase)  # sweep the base joint
    qpos[:, 0, 1] += 0.15 * np.sin(np.pi * phase)  # lift a little in the middle
    grasp = {
        "thumb_rota_joint1": 0.6,
        "thumb_rota_joint2": 0.3,
        "index_joint1": 0.5,
        "index_joint2": 0.4,
        "mid_joint1": 0.5,
        "mid_joint2": 0.4,
        "ring_joint1": 0.5,
        "ring_joint2": 0.4,
        "pinky_joint1": 0.5,
        "pinky_joint2": 0.4,
    }
    for name, value in grasp.items():
        qpos[:, 0, N_ARM + HAND_JOINT_SUFFIXES.index(name)] = value
    lim = joint_limits("right")
    qpos = np.clip(qpos, lim.lower, lim.upper)

    base = np.zeros((1, 3))
    fk = RobotKinematics([1], base).fk(qpos)
    palm_pos, palm_rot = fk.palm_pos[:, 0], fk.palm_rot[:, 0]
    # Box centre: along the palm normal (+y of the right palm) and toward the fingers (-z of the palm).
    offset = np.array([0.0, box_half + 0.025, -0.07])
    centre = palm_pos + np.einsum("tij,j->ti", palm_rot, offset)
    v, f = box_mesh(box_half)
    track = ObjectTrack(centre, matrix_to_quat(palm_rot), v, f, "object/toy_box")
    return Clip(
        qpos=qpos,
        base_translation=base,
        is_rhand=np.array([1]),
        fps=np.array([fps]),
        objects=[track],
        meta=ClipMeta(source_dataset="toy", sequence_id="toy_box_carry", frame_range=(0, T)),
    ).with_stage("toy", {"seconds": seconds, "fps": fps, "box_half": box_half})
