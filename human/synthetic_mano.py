"""A procedurally generated hand model in the MANO file format (``contrack synth mano-model``).

Every code path that takes the licensed ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` runs on this model: same
keys, shapes, dtypes and kinematic tree, a plausible hand geometry, and the MANO conventions (rest pose
with the fingers along -x for the right hand, thumb towards +z, palm facing -y; left = mirror in x).

Geometry. A skeleton with anatomical proportions (hand length 18.5 cm) carries five finger tubes
(octagonal rings, 12 per finger, a dome cap ending in one apex vertex) and a palm lofted from the wrist
ring (16 vertices, left open like MANO's) to one loop that runs over all five finger base rings, joined
by short webs between the fingers and a three-vertex web between thumb and index. The surface is a
manifold disk: 778 vertices, 1538 faces (``F = 2V - 2 - 16`` for a 16-edge boundary), outward normals.
Vertex ids are permuted so that the fingertip apexes sit at the smplx tip ids (744, 320, 443, 554, 671),
the manopth / HO3D tip ids at neighbouring cap vertices and the ManipTrans "re-selected tip" ids
(766, 353, 467, 576, 695) at the finger pads (:data:`PAD_VERTEX_IDS`).

Rig. ``J_regressor`` (sparse, rows sum to 1) reproduces the designed joints: the mean of the ring at each
finger joint, of the wrist ring for the wrist, a non-negative fit for the thumb CMC inside the palm.
Skinning weights blend smoothly across each joint (full weight on one bone between blend zones, so each
phalanx has vertices moved rigidly by its joint). ``posedirs`` are small joint-local correctives in the
blend zones, ``shapedirs`` ten smooth shape directions (scale, finger length, palm width, thickness,
finger girth, five seeded smooth fields). ``hands_components`` is an orthonormal 45 x 45 basis whose
first 24 rows span 24 anatomical degrees of freedom (:func:`dof_basis`: 15 flexions, 6 abductions,
3 twists), mixed into synergies (overall curl, thumb opposition, spread, then seeded mixtures), so
24-component PCA poses (GRAB's) reach every designed finger motion exactly.

Left model: the mirror image (x -> -x, faces re-wound, axis-angle (x, y, z) -> (x, -y, -z)), except that
``shapedirs`` keeps the right model's x-sign, as in the released MANO_LEFT.pkl (so the left-hand
shapedirs fix of :func:`contrack.human.mano.fix_left_shapedirs` applies to it as it does to the real file).
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.optimize import nnls

from contrack.core.atomic import atomic_path
from contrack.core.errors import field_error
from contrack.human.mano import (
    N_FACES,
    N_MANO_JOINTS,
    N_POSE,
    N_VERTICES,
    PARENTS,
    TIP_VERTEX_IDS,
    ManoModel,
    Side,
    mano_model_from_dict,
)

PAD_VERTEX_IDS: tuple[int, ...] = (766, 353, 467, 576, 695)
"""Finger-pad vertex of the generated model (thumb, index, middle, ring, pinky), on the palmar side of
the distal phalanx at about 3/4 of its length."""

FINGER_ORDER: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
"""Order of :data:`PAD_VERTEX_IDS` and of the fingertips."""

DISTAL_JOINT: dict[str, int] = {"thumb": 15, "index": 3, "middle": 6, "ring": 12, "pinky": 9}

_RING_N = 8
_WRIST_N = 16
_CHAIN_N = 3
_PALM_RINGS = 7

# Other conventions' fingertip ids, placed on cap vertices next to the apex (apex = TIP_VERTEX_IDS).
_CAP_IDS: dict[str, tuple[int, ...]] = {
    "thumb": (745,),
    "index": (317, 333),
    "middle": (444, 445),
    "ring": (556, 555),
    "pinky": (673, 672),
}


@dataclass(frozen=True)
class _Finger:
    name: str
    joints: tuple[int, int, int]
    base: tuple[float, float, float]
    direction: tuple[float, float, float]
    lengths: tuple[float, float, float]
    r_base: tuple[float, float]  # (lateral, second axis) half-widths at the base ring
    r_tip: tuple[float, float]
    rings: tuple[int, int, int]  # rings per bone span
    base_offset: float = 0.0  # base ring position along the first bone


def _spread(angle: float) -> tuple[float, float, float]:
    return (-float(np.cos(angle)), 0.0, float(np.sin(angle)))


_WRIST = np.array([0.090, 0.004, 0.000])
_WRIST_HALF = (0.029, 0.0165)  # (z half-width, y half-thickness) of the wrist ring
_THUMB_DIR = tuple(np.array([-0.62, -0.22, 0.75]) / np.linalg.norm([-0.62, -0.22, 0.75]))

# One finger per row pair, columns aligned by hand (the formatter would put each field on a line of its own).
# fmt: off
_FINGERS: tuple[_Finger, ...] = (
    #       name      joints        base                    direction        lengths
    #       r_base              r_tip               rings      base_offset
    _Finger("index",  (1, 2, 3),    (0.002, 0.004, 0.026),  _spread(0.10),   (0.040, 0.024, 0.022),
            (0.0090, 0.0085),   (0.0070, 0.0062),   (5, 4, 3)),
    _Finger("middle", (4, 5, 6),    (-0.002, 0.005, 0.005), _spread(0.0),    (0.044, 0.028, 0.023),
            (0.0093, 0.0088),   (0.0073, 0.0064),   (5, 4, 3)),
    _Finger("ring",   (10, 11, 12), (0.004, 0.003, -0.015), _spread(-0.10),  (0.041, 0.026, 0.022),
            (0.0088, 0.0082),   (0.0069, 0.0060),   (5, 4, 3)),
    _Finger("pinky",  (7, 8, 9),    (0.014, 0.000, -0.033), _spread(-0.22),  (0.032, 0.020, 0.020),
            (0.0078, 0.0072),   (0.0061, 0.0054),   (5, 4, 3)),
    _Finger("thumb",  (13, 14, 15), (0.066, -0.008, 0.024), _THUMB_DIR,      (0.040, 0.032, 0.027),
            (0.0115, 0.0105),   (0.0085, 0.0075),   (3, 5, 4), 0.016),
)
# fmt: on
_BY_NAME = {f.name: f for f in _FINGERS}


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _finger_frame(f: _Finger) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, d): ring axes and the finger direction, right-handed (a x b = d).

    Fingers: a lateral (+z side), b dorsal (+y). Thumb: a towards the index base, b palmar.
    """
    d = np.asarray(f.direction)
    if f.name != "thumb":
        a = _unit(np.array([0.0, 0.0, 1.0]) - d[2] * d)
        return a, np.cross(d, a), d
    to_index = np.asarray(_BY_NAME["index"].base) - np.asarray(f.base)
    a = _unit(to_index - to_index @ d * d)
    return a, np.cross(d, a), d


def _pad_direction(f: _Finger) -> np.ndarray:
    """Outward normal of the finger pad in the rest pose."""
    a, b, _ = _finger_frame(f)
    if f.name == "thumb":
        return _unit(np.cos(np.deg2rad(35)) * b + np.sin(np.deg2rad(35)) * a)
    return -b


def rest_joints_design() -> np.ndarray:
    """The designed rest joints (16, 3) of the right model (the regressor reproduces them)."""
    J = np.zeros((N_MANO_JOINTS, 3))
    J[0] = _WRIST
    for f in _FINGERS:
        p = np.asarray(f.base, float)
        d = np.asarray(f.direction)
        J[f.joints[0]] = p
        J[f.joints[1]] = p + f.lengths[0] * d
        J[f.joints[2]] = p + (f.lengths[0] + f.lengths[1]) * d
    return J


# ---------------------------------------------------------------------------------------------------------
# Mesh construction


@dataclass
class _Builder:
    verts: list[np.ndarray]
    faces: list[tuple[int, int, int]]
    # per-vertex rigging info: ("wrist"|"palm"|"chain"|finger name, parameter)
    kind: list[str]
    param: list[float]
    param2: list[float]

    def add(
        self, pts: np.ndarray, kind: str, param: float | np.ndarray, param2: float | np.ndarray = 0.0
    ) -> np.ndarray:
        pts = np.atleast_2d(pts)
        start = len(self.verts)
        self.verts.extend(pts)
        self.kind.extend([kind] * len(pts))
        self.param.extend(np.broadcast_to(param, len(pts)).tolist())
        self.param2.extend(np.broadcast_to(param2, len(pts)).tolist())
        return np.arange(start, start + len(pts))

    def tube(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """Quads between two rings of equal size (index arrays), outward for right-handed rings."""
        n = len(lower)
        for m in range(n):
            a, b = lower[m], lower[(m + 1) % n]
            c, d = upper[(m + 1) % n], upper[m]
            self.faces += [(a, b, c), (a, c, d)]

    def zipper(self, lower: np.ndarray, lower_u: np.ndarray, upper: np.ndarray, upper_u: np.ndarray) -> None:
        """Triangulate between two closed loops of any sizes by their (increasing, periodic) parameters."""
        na, nb = len(lower), len(upper)
        ua = np.append(lower_u, lower_u[0] + 1.0)
        ub = np.append(upper_u, upper_u[0] + 1.0)
        i = j = 0
        while i < na or j < nb:
            advance_lower = j >= nb or (i < na and ua[i + 1] <= ub[j + 1])
            if advance_lower:
                self.faces.append((lower[i % na], lower[(i + 1) % na], upper[j % nb]))
                i += 1
            else:
                self.faces.append((lower[i % na], upper[(j + 1) % nb], upper[j % nb]))
                j += 1


def _finger_geometry(b: _Builder, f: _Finger) -> dict[str, Any]:
    a_ax, b_ax, d = _finger_frame(f)
    base = np.asarray(f.base, float)
    L1, L2, L3 = f.lengths
    t_joint = (0.0, L1, L1 + L2)
    t_tip = L1 + L2 + L3
    t_last = t_tip - 0.75 * f.r_tip[0]
    spans = [(f.base_offset, L1), (L1, L1 + L2), (L1 + L2, t_last)]
    ts: list[float] = []
    for k, ((s0, s1), n) in enumerate(zip(spans, f.rings)):
        ts += list(np.linspace(s0, s1, n, endpoint=(k == 2)))
    ts_arr = np.asarray(ts)
    theta = 2 * np.pi * np.arange(_RING_N) / _RING_N
    frac = (ts_arr - f.base_offset) / (t_last - f.base_offset)
    rl = f.r_base[0] + (f.r_tip[0] - f.r_base[0]) * frac
    rd = f.r_base[1] + (f.r_tip[1] - f.r_base[1]) * frac
    rings = []
    for k, t in enumerate(ts_arr):
        pts = base + t * d + np.outer(rl[k] * np.cos(theta), a_ax) + np.outer(rd[k] * np.sin(theta), b_ax)
        rings.append(b.add(pts, f.name, t))
    for lo, hi in zip(rings[:-1], rings[1:]):
        b.tube(lo, hi)
    t_cap = t_tip - 0.3 * f.r_tip[0]
    cap_pts = (
        base + t_cap * d + np.outer(0.72 * rl[-1] * np.cos(theta), a_ax) + np.outer(0.72 * rd[-1] * np.sin(theta), b_ax)
    )
    cap = b.add(cap_pts, f.name, t_cap)
    b.tube(rings[-1], cap)
    apex = b.add(base + t_tip * d, f.name, t_tip)[0]
    for m in range(_RING_N):
        b.faces.append((cap[m], cap[(m + 1) % _RING_N], apex))
    pad_dir = _pad_direction(f)
    offs = np.asarray([b.verts[i] for i in rings[-1]]) - (base + t_last * d)
    pad = int(rings[-1][int(np.argmax(offs @ pad_dir))])
    cap_offs = np.asarray([b.verts[i] for i in cap]) - (base + t_cap * d)
    cap_order = cap[np.argsort(-(cap_offs @ pad_dir))]
    joint_rings = {f.joints[1]: rings[f.rings[0]], f.joints[2]: rings[f.rings[0] + f.rings[1]]}
    if f.base_offset == 0.0:
        joint_rings[f.joints[0]] = rings[0]
    return {
        "base_ring": rings[0],
        "apex": int(apex),
        "pad": pad,
        "cap_order": cap_order,
        "joint_rings": joint_rings,
        "t_joint": t_joint,
    }


def _build_mesh() -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    b = _Builder([], [], [], [], [])
    info: dict[str, Any] = {}
    wrist_ids = b.add(np.zeros((_WRIST_N, 3)), "wrist", 0.0)  # positions set below
    fingers = {f.name: _finger_geometry(b, f) for f in _FINGERS}
    info["fingers"] = fingers

    # Thumb-index web chain: from the index's lateral base vertex to the thumb ring's vertex 0.
    idx0 = fingers["index"]["base_ring"][0]
    th0 = fingers["thumb"]["base_ring"][0]
    p_idx, p_th = np.asarray(b.verts[idx0]), np.asarray(b.verts[th0])
    cs = np.arange(1, _CHAIN_N + 1) / (_CHAIN_N + 1)
    chain_pts = p_idx + np.outer(cs, p_th - p_idx) + np.outer(np.sin(np.pi * cs), [0.004, 0.0, 0.006])
    chain = b.add(chain_pts, "chain", cs)

    # The top loop over all base rings (see module doc): (vertex id, pass) with pass d / p / t.
    loop: list[tuple[int, str]] = []
    ring_of = {n: fingers[n]["base_ring"] for n in FINGER_ORDER}
    for n in ("index", "middle", "ring"):
        loop += [(int(v), "d") for v in ring_of[n][0:5]]
    loop += [(int(v), "d") for v in ring_of["pinky"][0:5]]
    loop += [(int(v), "p") for v in ring_of["pinky"][5:8]] + [(int(ring_of["pinky"][0]), "p")]
    for n in ("ring", "middle", "index"):
        loop += [(int(v), "p") for v in ring_of[n][4:8]] + [(int(ring_of[n][0]), "p")]
    loop += [(int(v), "t") for v in chain]
    loop += [(int(v), "t") for v in ring_of["thumb"]] + [(int(ring_of["thumb"][0]), "t")]
    loop += [(int(v), "t") for v in chain[::-1]]
    top_ids = np.array([v for v, _ in loop])
    top_pts = np.asarray([b.verts[v] for v in top_ids])
    passes = np.array([p for _, p in loop])

    # Wrist-ellipse angle psi of each loop position: dorsal / palmar passes by z, turn region by arc length.
    psi_a = 0.6
    z0, z1 = top_pts[0, 2], b.verts[ring_of["pinky"][4]][2]
    lin = (z0 - top_pts[:, 2]) / (z0 - z1)
    psi = np.where(passes == "d", psi_a + (np.pi - psi_a) * lin, 2 * np.pi - (psi_a + (np.pi - psi_a) * lin))
    turn = np.flatnonzero(passes == "t")
    seg = np.linalg.norm(np.diff(top_pts[np.r_[turn[0] - 1, turn, 0]], axis=0), axis=1)
    cum = np.cumsum(seg)[:-1] / seg.sum()
    psi[turn] = 2 * np.pi - psi_a + 2 * psi_a * cum
    psi[np.flatnonzero(passes == "d")[-1]] = np.pi  # the pinky's far side (dorsal end == palmar start)
    u_top = (psi - psi[0]) / (2 * np.pi)  # 0 at the loop start, increasing
    u_top = np.mod(u_top, 1.0)
    u_top[0] = 0.0

    def top_at(u: np.ndarray) -> np.ndarray:
        uu = np.append(u_top, 1.0)
        pp = np.vstack([top_pts, top_pts[:1]])
        return np.stack([np.interp(u, uu, pp[:, k]) for k in range(3)], axis=1)

    def wrist_at(u: np.ndarray) -> np.ndarray:
        ang = psi[0] + 2 * np.pi * u
        hz, hy = _WRIST_HALF
        return np.stack(
            [np.full_like(ang, _WRIST[0]), _WRIST[1] + hy * np.sin(ang), _WRIST[2] + hz * np.cos(ang)], axis=1
        )

    u_w = np.arange(_WRIST_N) / _WRIST_N
    for i, p in zip(wrist_ids, wrist_at(u_w)):
        b.verts[i] = p

    # Palm rings: sizes grow from the wrist to the loop, counts fixed so the mesh has exactly 778 vertices.
    n_fixed = len(b.verts)
    n_palm = N_VERTICES - n_fixed
    raw = np.linspace(_WRIST_N, len(loop), _PALM_RINGS + 2)[1:-1]
    raw *= n_palm / raw.sum()
    sizes = np.floor(raw).astype(int)
    sizes[np.argsort(raw - sizes)[::-1][: n_palm - sizes.sum()]] += 1

    # Arc-length parameter of the top loop, for blending the ring sampling towards its density.
    seglen = np.linalg.norm(np.diff(np.vstack([top_pts, top_pts[:1]]), axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seglen)[:-1]]) / seglen.sum()

    lower, lower_u = wrist_ids, u_w
    for r, n in enumerate(sizes):
        s = (r + 1) / (_PALM_RINGS + 1)
        t = np.arange(n) / n
        u_dense = np.interp(t, np.append(arc, 1.0), np.append(u_top, 1.0))
        u = (1 - s) * t + s * u_dense
        pts = (1 - s) * wrist_at(u) + s * top_at(u)
        bulge = 4 * s * (1 - s) * 0.005 * np.sin(psi[0] + 2 * np.pi * u)
        pts[:, 1] += bulge
        ids = b.add(pts, "palm", s, u)
        b.zipper(lower, lower_u, ids, u)
        lower, lower_u = ids, u
    b.zipper(lower, lower_u, top_ids, u_top)

    info.update(wrist_ids=wrist_ids, chain=chain, top_ids=top_ids, u_top=u_top, psi=psi)
    verts = np.asarray(b.verts)
    faces = np.asarray(b.faces, dtype=np.int64)
    info["kind"] = np.asarray(b.kind)
    info["param"] = np.asarray(b.param)
    info["param2"] = np.asarray(b.param2)
    return verts, faces, info


# ---------------------------------------------------------------------------------------------------------
# Rig


def _skinning_weights(verts: np.ndarray, info: dict[str, Any]) -> np.ndarray:
    V = len(verts)
    W = np.zeros((V, N_MANO_JOINTS))
    kind, t = info["kind"], info["param"]
    W[kind == "wrist", 0] = 1.0
    # Owner weights along the top loop: finger base rings -> their first joint; chain -> index/thumb blend.
    top_ids, u_top = info["top_ids"], info["u_top"]
    owner = np.zeros((len(top_ids), N_MANO_JOINTS))
    for k, v in enumerate(top_ids):
        if kind[v] == "chain":
            owner[k, 1], owner[k, 13] = 1.0 - t[v], t[v]
        else:
            owner[k, _BY_NAME[kind[v]].joints[0]] = 1.0
    for f in _FINGERS:
        sel = kind == f.name
        tt = t[sel]
        L1, L2, _ = f.lengths
        d0 = 0.008
        on_finger = 0.5 + 0.5 * _smoothstep((tt - f.base_offset) / d0)
        d2 = 0.25 * min(L1 - f.base_offset, L2)
        d3 = 0.25 * min(L2, f.lengths[2])
        s2 = _smoothstep((tt - (L1 - d2)) / (2 * d2))
        s3 = _smoothstep((tt - (L1 + L2 - d3)) / (2 * d3))
        w = np.zeros((sel.sum(), N_MANO_JOINTS))
        w[:, 0] = 1.0 - on_finger
        w[:, f.joints[0]] = on_finger * (1.0 - s2)
        w[:, f.joints[1]] = on_finger * (s2 - s3)
        w[:, f.joints[2]] = on_finger * s3
        W[sel] = w
    sel = kind == "chain"
    for v in np.flatnonzero(sel):  # each chain vertex appears twice in the loop, with the same owner
        k = int(np.flatnonzero(top_ids == v)[0])
        W[v] = 0.5 * np.eye(N_MANO_JOINTS)[0] + 0.5 * owner[k]
    sel = kind == "palm"
    s, u = info["param"][sel], info["param2"][sel]
    share = 0.5 * _smoothstep((s - 0.45) / 0.55)
    uu = np.append(u_top, 1.0)
    oo = np.vstack([owner, owner[:1]])
    own = np.stack([np.interp(u, uu, oo[:, j]) for j in range(N_MANO_JOINTS)], axis=1)
    own /= own.sum(axis=1, keepdims=True)
    W[sel] = (1.0 - share)[:, None] * np.eye(N_MANO_JOINTS)[0] + share[:, None] * own
    W[W < 1e-6] = 0.0
    return W / W.sum(axis=1, keepdims=True)


def _joint_regressor(verts: np.ndarray, info: dict[str, Any], J_design: np.ndarray) -> np.ndarray:
    R = np.zeros((N_MANO_JOINTS, len(verts)))
    R[0, info["wrist_ids"]] = 1.0 / _WRIST_N
    for g in info["fingers"].values():
        for j, ring in g["joint_rings"].items():
            R[j, ring] = 1.0 / len(ring)
    for j in range(N_MANO_JOINTS):
        if R[j].sum() > 0:
            continue
        near = np.argsort(np.linalg.norm(verts - J_design[j], axis=1))[:40]
        lam = 10.0
        A = np.vstack([verts[near].T, lam * np.ones(len(near))])
        w, _ = nnls(A, np.append(J_design[j], lam))
        R[j, near] = w / w.sum()
    return R


def _pose_axes(f: _Finger) -> dict[str, np.ndarray]:
    """Rest-frame rotation axes of a finger's joints: flexion, abduction, twist (right hand)."""
    d = np.asarray(f.direction)
    if f.name == "thumb":
        p = _pad_direction(f)
        return {"flex": _unit(np.cross(d, p)), "abd": -p, "twist": d}
    palm_normal = np.array([0.0, -1.0, 0.0])
    flex = _unit(np.cross(d, palm_normal))
    abd = np.array([0.0, 1.0, 0.0]) if f.name in ("index", "middle") else np.array([0.0, -1.0, 0.0])
    return {"flex": flex, "abd": abd, "twist": d}


DOF_NAMES: tuple[str, ...] = tuple(
    [f"{n}{k}_flex" for n in ("index", "middle", "pinky", "ring", "thumb") for k in (1, 2, 3)]
    + ["index1_abd", "middle1_abd", "ring1_abd", "pinky1_abd", "thumb1_abd", "thumb2_abd"]
    + ["thumb1_twist", "index1_twist", "pinky1_twist"]
)
"""The 24 anatomical degrees of freedom spanned by the first 24 PCA components."""


def dof_basis(side: Side = "right") -> np.ndarray:
    """(24, 45) orthonormal rows: each anatomical DOF of :data:`DOF_NAMES` as a hand pose direction.

    A full pose (flat-mean convention) is ``theta @ dof_basis(side)`` for DOF angles ``theta`` (rad).
    """
    joint_of = {
        "index": (1, 2, 3),
        "middle": (4, 5, 6),
        "pinky": (7, 8, 9),
        "ring": (10, 11, 12),
        "thumb": (13, 14, 15),
    }
    rows = []
    for name in DOF_NAMES:
        finger_k, kind = name.split("_")
        finger, k = finger_k[:-1], int(finger_k[-1])
        axis = _pose_axes(_BY_NAME[finger])[kind]
        row = np.zeros(N_POSE)
        j = joint_of[finger][k - 1]
        row[3 * (j - 1) : 3 * j] = axis
        rows.append(row)
    D = np.asarray(rows)
    return _mirror_pose(D) if side == "left" else D


def _mirror_pose(pose: np.ndarray) -> np.ndarray:
    """Mirror axis-angle vectors in x: (x, y, z) -> (x, -y, -z), on the last axis grouped by 3."""
    p = np.array(pose, dtype=np.float64, copy=True)
    shape = p.shape
    p = p.reshape(*shape[:-1], -1, 3)
    p[..., 1:] *= -1.0
    return p.reshape(shape)


def _hands_components(rng: np.random.Generator) -> np.ndarray:
    D = dof_basis("right")
    names = list(DOF_NAMES)
    synergies = []
    curl = np.array([1.0 if n.endswith("_flex") and not n.startswith("thumb") else 0.0 for n in names])
    curl[[names.index(n) for n in ("thumb1_flex", "thumb2_flex", "thumb3_flex")]] = 0.5
    synergies.append(curl)
    opp = np.zeros(24)
    for n, v in (("thumb1_flex", 1.0), ("thumb1_abd", 0.8), ("thumb1_twist", 0.6), ("thumb2_flex", 0.5)):
        opp[names.index(n)] = v
    synergies.append(opp)
    spread = np.array([1.0 if n.endswith("_abd") and not n.startswith("thumb") else 0.0 for n in names])
    synergies.append(spread)
    X = np.vstack(synergies + [rng.normal(size=(24 - len(synergies), 24))])
    Q, R = np.linalg.qr(X.T)  # Gram-Schmidt of the synergies, in order
    M = (Q * np.sign(np.diag(R))).T
    first = M @ D
    # Orthonormal complement of the DOF span for components 25..45.
    comp = rng.normal(size=(N_POSE, N_POSE - 24))
    comp -= D.T @ (D @ comp)
    Q, _ = np.linalg.qr(comp)
    return np.vstack([first, Q.T])


def _hands_mean() -> np.ndarray:
    theta = np.zeros(len(DOF_NAMES))
    for n in DOF_NAMES:
        if n.endswith("_flex"):
            k = int(n.split("_")[0][-1])
            theta[DOF_NAMES.index(n)] = {1: 0.25, 2: 0.35, 3: 0.2}[k] if not n.startswith("thumb") else 0.15
    theta[DOF_NAMES.index("thumb1_abd")] = 0.1
    return theta @ dof_basis("right")


def _shapedirs(verts: np.ndarray, info: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
    V = len(verts)
    S = np.zeros((V, 3, 10))
    kind, t = info["kind"], info["param"]
    S[:, :, 0] = 0.02 * (verts - _WRIST)
    center = verts.mean(axis=0)
    for f in _FINGERS:
        sel = kind == f.name
        d = np.asarray(f.direction)
        tt = np.clip(t[sel] - f.base_offset, 0.0, None)
        S[sel, :, 1] = 0.05 * tt[:, None] * d
        axis_pt = np.asarray(f.base) + t[sel][:, None] * d
        radial = verts[sel] - axis_pt
        radial -= (radial @ d)[:, None] * d
        S[sel, :, 4] = 0.08 * _smoothstep(tt / 0.008)[:, None] * radial
    S[:, 2, 2] = 0.04 * (verts[:, 2] - center[2])
    S[:, 1, 3] = 0.06 * (verts[:, 1] - center[1])
    for k in range(5, 10):
        field = np.zeros((V, 3))
        for _ in range(4):
            c = verts[rng.integers(V)]
            amp = rng.normal(size=3) * 0.0015
            field += np.exp(-np.sum((verts - c) ** 2, axis=1) / (2 * 0.025**2))[:, None] * amp
        S[:, :, k] = field
    return S


def _posedirs(verts: np.ndarray, W: np.ndarray, J: np.ndarray) -> np.ndarray:
    V = len(verts)
    P = np.zeros((V, 3, 9 * (N_MANO_JOINTS - 1)))
    kappa = 0.15
    for j in range(1, N_MANO_JOINTS):
        bump = 4.0 * W[:, j] * W[:, PARENTS[j]]
        rel = verts - J[j]
        for row in range(3):
            for col in range(3):
                P[:, row, 9 * (j - 1) + 3 * row + col] = kappa * bump * rel[:, col]
    return P


def _vertex_permutation(info: dict[str, Any]) -> np.ndarray:
    """``order[new_id] = old_id`` putting apexes, cap and pad vertices at the conventional ids."""
    fixed: dict[int, int] = {}
    for i, name in enumerate(FINGER_ORDER):
        g = info["fingers"][name]
        fixed[TIP_VERTEX_IDS[i]] = g["apex"]
        fixed[PAD_VERTEX_IDS[i]] = g["pad"]
        for new_id, old in zip(_CAP_IDS[name], g["cap_order"]):
            fixed[new_id] = int(old)
    taken = set(fixed.values())
    rest = iter(v for v in range(N_VERTICES) if v not in taken)
    return np.array([fixed[i] if i in fixed else next(rest) for i in range(N_VERTICES)])


# ---------------------------------------------------------------------------------------------------------
# Public API


def generate_mano_dicts(seed: int = 0) -> dict[Side, dict[str, Any]]:
    """The right and left model dicts, in the layout of the MANO pickles (deterministic for a seed)."""
    rng = np.random.default_rng(seed)
    verts, faces, info = _build_mesh()
    if len(verts) != N_VERTICES or len(faces) != N_FACES:
        raise RuntimeError(f"synthetic MANO mesh has {len(verts)} vertices / {len(faces)} faces")
    J_design = rest_joints_design()
    W = _skinning_weights(verts, info)
    Jreg = _joint_regressor(verts, info, J_design)
    J = Jreg @ verts
    shapedirs = _shapedirs(verts, info, rng)
    posedirs = _posedirs(verts, W, J)
    comps = _hands_components(rng)
    mean = _hands_mean()
    coeffs = rng.normal(size=(1554, N_POSE)) * np.r_[np.linspace(0.9, 0.2, 24), np.full(N_POSE - 24, 0.01)]

    order = _vertex_permutation(info)
    inv = np.empty_like(order)
    inv[order] = np.arange(N_VERTICES)
    verts, W, Jreg, shapedirs, posedirs = verts[order], W[order], Jreg[:, order], shapedirs[order], posedirs[order]
    faces = inv[faces]

    kintree = np.vstack([np.array(PARENTS, dtype=np.int64), np.arange(N_MANO_JOINTS, dtype=np.int64)])
    kintree[0, 0] = 4294967295  # as in the released files (uint32 -1)
    right = {
        "v_template": verts,
        "f": faces.astype(np.uint32),
        "weights": W,
        "J_regressor": sp.csc_matrix(Jreg),
        "kintree_table": kintree,
        "J": J,
        "shapedirs": shapedirs,
        "posedirs": posedirs,
        "hands_components": comps,
        "hands_mean": mean,
        "hands_coeffs": coeffs,
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }
    return {"right": right, "left": mirror_model_dict(right)}


def mirror_model_dict(right: dict[str, Any]) -> dict[str, Any]:
    """Left model dict from a right one: mirror in x, keeping shapedirs' x-sign like the released file."""
    s = np.array([-1.0, 1.0, 1.0])
    left = dict(right)
    left["v_template"] = right["v_template"] * s
    left["J"] = right["J"] * s
    left["f"] = right["f"][:, [0, 2, 1]].copy()
    left["shapedirs"] = right["shapedirs"].copy()  # not mirrored: reproduces the MANO_LEFT quirk
    P = right["posedirs"].reshape(N_VERTICES, 3, N_MANO_JOINTS - 1, 3, 3)
    sign = s[None, :, None, None, None] * s[None, None, None, :, None] * s[None, None, None, None, :]
    left["posedirs"] = (P * sign).reshape(N_VERTICES, 3, -1)
    left["hands_components"] = _mirror_pose(right["hands_components"])
    left["hands_mean"] = _mirror_pose(right["hands_mean"])
    left["hands_coeffs"] = right["hands_coeffs"].copy()
    return left


@lru_cache(maxsize=8)
def _cached_models(seed: int) -> tuple[ManoModel, ManoModel]:
    d = generate_mano_dicts(seed)
    return mano_model_from_dict(d["right"], "right"), mano_model_from_dict(d["left"], "left")


def synthetic_mano(side: Side = "right", seed: int = 0) -> ManoModel:
    """The generated model as a :class:`ManoModel` (cached per seed)."""
    right, left = _cached_models(seed)
    return right if side == "right" else left


def write_mano_model(folder: str | Path, seed: int = 0, *, overwrite: bool = True) -> dict[Side, Path]:
    """Write ``MANO_RIGHT.pkl`` and ``MANO_LEFT.pkl`` (plain numpy / scipy pickles) into ``folder``.

    Each file is written atomically. With ``overwrite=False`` an existing model file (perhaps the user's
    licensed one) is an error.
    """
    folder = Path(folder)
    targets = {side: folder / f"MANO_{side.upper()}.pkl" for side in ("right", "left")}
    if not overwrite:
        for path in targets.values():
            if path.exists():
                raise field_error(
                    path, "--out", "a MANO model file is already there", "a folder without MANO_*.pkl, or --force"
                )
    for side, data in generate_mano_dicts(seed).items():
        with atomic_path(targets[side]) as tmp:
            with tmp.open("wb") as fh:
                pickle.dump(data, fh, protocol=2)
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(tmp, 0o666 & ~mask)  # the temporary file is private; give it the usual file mode
    return targets  # type: ignore[return-value]


def pad_normals_rest(side: Side = "right") -> np.ndarray:
    """(5, 3) outward pad normals in the rest pose (thumb, index, middle, ring, pinky)."""
    n = np.asarray([_pad_direction(_BY_NAME[name]) for name in FINGER_ORDER])
    return n * np.array([-1.0, 1.0, 1.0]) if side == "left" else n


__all__ = [
    "DISTAL_JOINT",
    "DOF_NAMES",
    "FINGER_ORDER",
    "PAD_VERTEX_IDS",
    "dof_basis",
    "generate_mano_dicts",
    "mirror_model_dict",
    "pad_normals_rest",
    "rest_joints_design",
    "synthetic_mano",
    "write_mano_model",
]
