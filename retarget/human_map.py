"""From a human hand to robot targets: the palm alignment, the hand scale and the fingertip targets.

Human input per hand (world frame, T frames): the 21 keypoints of :mod:`contrack.human.mano` (16 MANO
joints, then the thumb, index, middle, ring and pinky tips), the wrist position (MANO joint 0) and the
wrist rotation (the MANO global orientation as a matrix: the wrist frame is the MANO canonical frame
carried by the hand).

**Alignment (human wrist frame -> robot palm frame).** The robot palm frame ``{side}_hand_link`` has -z
from the wrist toward the fingertips, +x toward the thumb/index side, y = z x x (the palm normal for the
right hand, the back of the hand for the left; docs/robot.md#frames). The same axes are built
from the human hand's rest MCP joints, expressed in its wrist frame:

* finger axis ``f`` = unit(mean of the index, middle, ring and pinky MCP joints - wrist)  -> robot -z;
* across-palm axis ``a`` = index MCP - pinky MCP, made orthogonal to ``f``, unit            -> robot +x;
* robot +y = (-f) x a.

``R_align = [a, (-f) x a, -f]`` (columns, in wrist coordinates) is fixed per side and subject, and the
robot palm target is ``R_palm = R_wrist R_align``. In the MANO canonical frame (right hand: fingers -x,
thumb +z, palm facing -y; the left hand mirrored in x) this is close to ``[[0, 0, 1], [0, -1, 0], [1, 0, 0]]``
for the right hand and ``[[0, 0, -1], [0, 1, 0], [1, 0, 0]]`` for the left (:data:`MANO_CANONICAL_ALIGNMENT`);
the computed one includes the subject's MCP arc. The MCP joints are children of the wrist in MANO, so
their wrist-frame coordinates are the same in every frame: computing ``R_align`` from the posed keypoints
(:func:`palm_alignment`, chordal mean over frames) gives the rest-pose value for MANO data and a
consistent fixed alignment for keypoint files whose wrist rotation follows another convention.

**Offset.** The robot palm origin (the wrist face) is placed at the human wrist joint plus
``R_palm @ palm_offset`` (default 0: with the hand scale below, the robot's MCP row then lands within
about 5 mm of the scaled human one).

**Scale.** ``s`` = robot / human finger chain length (wrist -> MCP -> PIP -> DIP -> tip, summed over
index, middle, ring and pinky; bone lengths are pose invariant, the median over frames and hands is used),
per subject, unless given. The fingertip targets are the human tips scaled about the human wrist and
moved with the palm offset: ``tip* = p_palm + s (tip - wrist)`` with ``p_palm = wrist + R_palm palm_offset``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from contrack.core.errors import field_error
from contrack.retarget.targets import HandTargets
from contrack.robot import model_data as md

WRIST = 0
MCP = {"index": 1, "middle": 4, "pinky": 7, "ring": 10, "thumb": 13}
"""MANO joint index of each finger's proximal joint (MCP; CMC for the thumb)."""
FINGER_CHAINS = {
    "index": (0, 1, 2, 3, 17),
    "middle": (0, 4, 5, 6, 18),
    "ring": (0, 10, 11, 12, 19),
    "pinky": (0, 7, 8, 9, 20),
}
"""Keypoint chains wrist -> MCP -> PIP -> DIP -> tip of the four fingers (21-keypoint order)."""
TIP_KEYPOINTS = (16, 17, 18, 19, 20)
"""Fingertip keypoints in robot finger order: thumb, index, middle, ring, pinky."""

MANO_CANONICAL_ALIGNMENT = {
    "right": np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]]),
    "left": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
}
"""The idealised alignment for MANO's canonical axes (columns: robot x, y, z in wrist coordinates)."""

_ROBOT_CHAIN_FINGERS = {"index": "hand_index", "middle": "hand_mid", "ring": "hand_ring", "pinky": "hand_pinky"}


def robot_finger_chain_length(side: str = "right") -> float:
    """Sum over index, middle, ring, pinky of |palm origin -> MCP| + proximal + distal length (m), at q = 0."""
    by_child = {j.child: j for j in md.HAND_JOINTS[side]}
    total = 0.0
    for finger, prefix in _ROBOT_CHAIN_FINGERS.items():
        chain = [j for j in md.HAND_JOINTS[side] if j.name.startswith(prefix)]
        mcp = np.zeros(3)
        joint: md.JointData | None = chain[-2]  # joint1, the MCP flexion joint
        while joint is not None:  # finger joint origins have zero rpy: origins add up at q = 0
            mcp += joint.xyz
            joint = by_child.get(joint.parent)
        distal = np.linalg.norm(chain[-1].xyz) + np.linalg.norm(md.TIP_OFFSETS[side][finger])
        total += float(np.linalg.norm(mcp) + distal)
    return total


def human_finger_chain_length(keypoints: np.ndarray) -> np.ndarray:
    """(T,) summed wrist -> tip chain length of index, middle, ring, pinky for keypoints (T, 21, 3)."""
    k = np.asarray(keypoints, dtype=np.float64)
    total = np.zeros(k.shape[0])
    for chain in FINGER_CHAINS.values():
        pts = k[:, list(chain)]
        total += np.linalg.norm(np.diff(pts, axis=1), axis=-1).sum(axis=1)
    return total


def estimate_hand_scale(keypoints: Sequence[np.ndarray], side: str = "right") -> float:
    """Robot / human hand size from the finger chains of every hand of one subject (median over frames)."""
    lengths = np.concatenate([human_finger_chain_length(k) for k in keypoints])
    human = float(np.median(lengths))
    if not np.isfinite(human) or human <= 1e-3:
        raise ValueError(f"cannot estimate the hand scale: human finger chains measure {human:.4f} m")
    return robot_finger_chain_length(side) / human


def palm_axes(keypoints: np.ndarray) -> np.ndarray:
    """(T, 3, 3) robot-palm-like axes (columns x, y, z) from keypoints (T, 21, 3) (module docstring)."""
    k = np.asarray(keypoints, dtype=np.float64)
    wrist = k[:, WRIST]
    mcps = k[:, [MCP["index"], MCP["middle"], MCP["ring"], MCP["pinky"]]]
    f = mcps.mean(axis=1) - wrist
    f /= np.linalg.norm(f, axis=-1, keepdims=True)
    a = k[:, MCP["index"]] - k[:, MCP["pinky"]]
    a -= np.sum(a * f, axis=-1, keepdims=True) * f
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    z = -f
    y = np.cross(z, a)
    return np.stack([a, y, z], axis=-1)


def project_to_rotation(m: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``m`` (3, 3) in the Frobenius norm (SVD)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def palm_alignment(keypoints: np.ndarray, wrist_rot: np.ndarray) -> np.ndarray:
    """``R_align`` (3, 3): the fixed rotation with ``palm_axes(keypoints) ~ wrist_rot @ R_align`` (chordal mean)."""
    rel = np.einsum("tji,tjk->tik", np.asarray(wrist_rot, float), palm_axes(keypoints))
    return project_to_rotation(rel.mean(axis=0))


def targets_from_human(
    keypoints: Sequence[np.ndarray],
    wrist_pos: Sequence[np.ndarray],
    wrist_rot: Sequence[np.ndarray],
    hand_scale: float,
    palm_offset: Sequence[float] = (0.0, 0.0, 0.0),
    alignment: Sequence[np.ndarray] | None = None,
) -> HandTargets:
    """Robot targets for H human hands (file order), each with (T, 21, 3), (T, 3), (T, 3, 3) arrays.

    Args:
        keypoints, wrist_pos, wrist_rot: per hand.
        hand_scale: robot / human size (:func:`estimate_hand_scale`).
        palm_offset: robot palm origin relative to the human wrist joint, in the robot palm frame (m).
        alignment: per hand ``R_align`` (default :func:`palm_alignment` of that hand's keypoints).
    """
    offset = np.asarray(palm_offset, dtype=np.float64)
    palm_pos, palm_rot, tips = [], [], []
    for h, (k, p, r) in enumerate(zip(keypoints, wrist_pos, wrist_rot)):
        k, p, r = (np.asarray(a, dtype=np.float64) for a in (k, p, r))
        align = palm_alignment(k, r) if alignment is None else np.asarray(alignment[h], float)
        rot = r @ align
        pos = p + rot @ offset
        palm_pos.append(pos)
        palm_rot.append(rot)
        tips.append(pos[:, None] + hand_scale * (k[:, list(TIP_KEYPOINTS)] - p[:, None]))
    return HandTargets(np.stack(palm_pos, 1), np.stack(palm_rot, 1), np.stack(tips, 1))


def check_human_hand(name: str, keypoints: np.ndarray, wrist_pos: np.ndarray, wrist_rot: np.ndarray) -> None:
    """One clear :class:`UserError` for a malformed or non-finite human hand."""
    k, p, r = (np.asarray(a) for a in (keypoints, wrist_pos, wrist_rot))
    if k.ndim != 3 or k.shape[1:] != (21, 3):
        raise field_error(name, "keypoints", f"shape {k.shape}", "(T, 21, 3)")
    T = k.shape[0]
    for field, a, shape in (("wrist_pos", p, (T, 3)), ("wrist_rot", r, (T, 3, 3))):
        if a.shape != shape:
            raise field_error(name, field, f"shape {a.shape}", str(shape))
    for field, a in (("keypoints", k), ("wrist_pos", p), ("wrist_rot", r)):
        bad = ~np.isfinite(a.reshape(T, -1)).all(axis=1)
        if bad.any():
            frames = np.flatnonzero(bad)
            raise field_error(
                name,
                field,
                f"NaN/Inf on {len(frames)} frames, first frame {int(frames[0])}",
                "finite values on every frame",
            )
