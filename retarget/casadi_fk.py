"""Symbolic forward kinematics of one xArm7 + XHAND1 in casadi, from the joint table of
:mod:`contrack.robot.model_data`.

A small chain of homogeneous transforms, the same tree as the MuJoCo model of :mod:`contrack.robot.mjcf`:
arm base at ``base`` (identity orientation) -> 7 arm joints (origin ``xyz``/``rpy``, then a rotation about
``axis`` by the joint angle) -> the release mount on ``link7`` -> the palm -> 12 hand joints -> the five
fingertip offsets. :func:`hand_fk_function` returns a casadi ``Function`` ``q (19) -> palm_pos (3),
palm_rot (3, 3), tips (3, 5)`` (tips as columns, :data:`contrack.robot.spec.FINGERS` order), with which the
whole-clip smoothing program (:mod:`contrack.retarget.smooth`) is written. A test checks it against the
MuJoCo forward kinematics.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from contrack.robot import model_data as md
from contrack.robot.spec import FINGERS, MOUNT_RPY, MOUNT_XYZ, N_ARM, N_ARM_HAND, Side


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw as a rotation matrix, ``Rz(y) Ry(p) Rx(r)``."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _origin(xyz: Sequence[float], rpy: Sequence[float]) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rpy_matrix(rpy)
    out[:3, 3] = xyz
    return out


def _axis_rotation(axis: Sequence[float], angle: ca.SX) -> ca.SX:
    """4x4 rotation about a unit ``axis`` by ``angle`` (Rodrigues), symbolic."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    rot = ca.DM(np.eye(3)) + ca.sin(angle) * ca.DM(k) + (1.0 - ca.cos(angle)) * ca.DM(k @ k)
    out = ca.SX.eye(4)
    out[:3, :3] = rot
    return out


def _joint(parent: ca.SX, jd: md.JointData, angle: ca.SX) -> ca.SX:
    return ca.mtimes(ca.mtimes(parent, ca.DM(_origin(jd.xyz, jd.rpy))), _axis_rotation(jd.axis, angle))


def hand_fk_function(side: Side, base: Sequence[float] = (0.0, 0.0, 0.0), name: str | None = None) -> ca.Function:
    """casadi ``Function(q[19]) -> (palm_pos[3], palm_rot[3x3], tips[3x5])`` for one arm + hand.

    ``q`` is in clip order (7 arm joints, then the 12 hand joints); results are in the world frame with
    the arm base at ``base``.
    """
    q = ca.SX.sym("q", N_ARM_HAND)
    frame = ca.SX.eye(4)
    frame[:3, 3] = ca.DM(np.asarray(base, dtype=np.float64))
    for i, jd in enumerate(md.ARM_JOINTS):
        frame = _joint(frame, jd, q[i])
    palm = ca.mtimes(frame, ca.DM(_origin(MOUNT_XYZ, MOUNT_RPY[side])))
    links = {md.PALM: palm}
    for k, jd in enumerate(md.HAND_JOINTS[side]):
        links[jd.child] = _joint(links[jd.parent], jd, q[N_ARM + k])
    tips = []
    for finger in FINGERS:
        offset = ca.DM(np.r_[md.TIP_OFFSETS[side][finger], 1.0])
        tips.append(ca.mtimes(links[md.TIP_PARENTS[finger]], offset)[:3])
    return ca.Function(
        name or f"fk_{side}",
        [q],
        [palm[:3, 3], palm[:3, :3], ca.horzcat(*tips)],
        ["q"],
        ["palm_pos", "palm_rot", "tips"],
    )


def hand_links_function(side: Side, links: Sequence[str], base: Sequence[float] = (0.0, 0.0, 0.0)) -> ca.Function:
    """casadi ``Function(q[19]) -> (pos[3xn], rx[3xn], ry[3xn], rz[3xn])``: world position and rotation
    columns of the hand links ``links`` (keys of :data:`contrack.robot.model_data.HAND_JOINTS` children or
    :data:`contrack.robot.model_data.PALM`, e.g. ``"hand_index_rota_link1"``), same chain as
    :func:`hand_fk_function`."""
    q = ca.SX.sym("q", N_ARM_HAND)
    frame = ca.SX.eye(4)
    frame[:3, 3] = ca.DM(np.asarray(base, dtype=np.float64))
    for i, jd in enumerate(md.ARM_JOINTS):
        frame = _joint(frame, jd, q[i])
    frames = {md.PALM: ca.mtimes(frame, ca.DM(_origin(MOUNT_XYZ, MOUNT_RPY[side])))}
    for k, jd in enumerate(md.HAND_JOINTS[side]):
        frames[jd.child] = _joint(frames[jd.parent], jd, q[N_ARM + k])
    chosen = [frames[name] for name in links]
    outs = [ca.horzcat(*[f[:3, c] for f in chosen]) for c in (3, 0, 1, 2)]
    return ca.Function(f"links_{side}", [q], outs, ["q"], ["pos", "rx", "ry", "rz"])


def evaluate_fk(fn: ca.Function, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate :func:`hand_fk_function` on (T, 19) postures: (T, 3), (T, 3, 3), (T, 5, 3)."""
    q = np.asarray(qpos, dtype=np.float64).reshape(-1, N_ARM_HAND)
    mapped = fn.map(len(q))
    pos, rot, tips = mapped(q.T)
    T = len(q)
    pos = np.asarray(pos).T.reshape(T, 3)
    rot = np.asarray(rot).reshape(3, T, 3).transpose(1, 0, 2)  # map stacks 3x3 blocks horizontally
    tips = np.asarray(tips).reshape(3, T, 5).transpose(1, 2, 0)
    return pos, rot, tips
