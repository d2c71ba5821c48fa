"""Building blocks of the synthetic hand-object scenes (``contrack synth grab|arctic``).

* analytic shapes with signed distance functions (:class:`Box`, :class:`Cylinder`, :class:`HalfSpace`)
  and subdivided box meshes;
* :func:`solve_grasp`: a small least-squares IK on the (generated) MANO hand: wrist pose and the 24
  anatomical DOFs of :func:`contrack.human.synthetic_mano.dof_basis`, so chosen finger pads lie on target
  surface points with opposing normals, no hand vertex inside the scene, the palm near a target;
* key-frame tracks: objects (smoothstep + slerp), hands (world / object-relative / follow the object /
  hold / offset keys), finger DOFs;
* the truth the generator records: per-frame, per-segment minimum signed distance from the hand
  vertices to each object part, and contact intervals at the 5 mm threshold.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from contrack.human.mano import ManoModel, mano_forward
from contrack.human.segments import N_SEGMENTS, SEGMENT_NAMES, vertex_segments
from contrack.human.synthetic_mano import (
    DISTAL_JOINT,
    DOF_NAMES,
    FINGER_ORDER,
    PAD_VERTEX_IDS,
    dof_basis,
    pad_normals_rest,
)

CONTACT_THRESHOLD = 0.005
"""Contact distance (m) used for the recorded truth, as in the paper's contact annotation."""

SDF = Callable[[np.ndarray], np.ndarray]


# ---------------------------------------------------------------------------------------------------------
# Shapes


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in its part frame: ``center`` and half extents ``half`` (m)."""

    half: tuple[float, float, float]
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def sdf(self, p: np.ndarray) -> np.ndarray:
        q = np.abs(p - np.asarray(self.center)) - np.asarray(self.half)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        return outside + np.minimum(q.max(axis=-1), 0.0)

    def mesh(self, spacing: float = 0.006) -> tuple[np.ndarray, np.ndarray]:
        """Closed, outward-wound triangle mesh with faces subdivided to about ``spacing``."""
        return box_mesh(np.asarray(self.half), np.asarray(self.center), spacing)


@dataclass(frozen=True)
class Cylinder:
    """Solid cylinder: ``axis`` (unit) through ``center``, ``radius``, ``half_length``."""

    axis: tuple[float, float, float]
    radius: float
    half_length: float
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def sdf(self, p: np.ndarray) -> np.ndarray:
        a = np.asarray(self.axis)
        d = p - np.asarray(self.center)
        h = d @ a
        r = np.linalg.norm(d - h[..., None] * a, axis=-1)
        q = np.stack([r - self.radius, np.abs(h) - self.half_length], axis=-1)
        return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


@dataclass(frozen=True)
class HalfSpace:
    """Solid below the plane ``normal . p = offset`` (e.g. a table top)."""

    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    offset: float = 0.0

    def sdf(self, p: np.ndarray) -> np.ndarray:
        return p @ np.asarray(self.normal) - self.offset


def union(*sdfs: SDF) -> SDF:
    def f(p: np.ndarray) -> np.ndarray:
        return np.min(np.stack([s(p) for s in sdfs]), axis=0)

    return f


def box_mesh(half: np.ndarray, center: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Subdivided box surface: vertices (V,3), faces (F,3), outward winding, watertight."""
    n = np.maximum(1, np.ceil(2 * half / spacing).astype(int))
    verts: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    for axis in range(3):
        u_ax, v_ax = (axis + 1) % 3, (axis + 2) % 3
        for sign in (-1.0, 1.0):
            nu, nv = n[u_ax], n[v_ax]
            uu, vv = np.meshgrid(np.linspace(-1, 1, nu + 1), np.linspace(-1, 1, nv + 1), indexing="ij")
            p = np.zeros((nu + 1, nv + 1, 3))
            p[..., axis] = sign * half[axis]
            p[..., u_ax] = uu * half[u_ax]
            p[..., v_ax] = vv * half[v_ax]
            base = sum(len(x) for x in verts)
            verts.append(p.reshape(-1, 3))
            idx = base + np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
            a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
            quads = np.stack([a, b, c, d], axis=-1).reshape(-1, 4)
            tris = np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
            faces.append(tris if sign > 0 else tris[:, [0, 2, 1]])
    V = np.vstack(verts)
    F = np.vstack(faces)
    key = np.round(V / (spacing * 1e-3)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    remap = np.empty_like(order)
    remap[order] = np.arange(len(order))
    V = V[first[order]] + center
    F = remap[inverse.reshape(-1)][F]
    return V, F


# ---------------------------------------------------------------------------------------------------------
# Hands


@dataclass
class SynthHand:
    """A generated MANO hand with a fixed personal template (the subject's shape)."""

    side: Literal["left", "right"]
    model: ManoModel
    v_template: np.ndarray
    betas: np.ndarray | None = None  # the betas that made v_template (ARCTIC stores them)
    D: np.ndarray = field(init=False)
    J0: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.D = dof_basis(self.side)
        self.J0 = self.model.J_regressor[0] @ self.v_template

    def forward(self, R: Rotation, p: np.ndarray, theta: np.ndarray):
        """MANO output for wrist rotations ``R`` (T), wrist positions ``p`` (T,3), DOFs ``theta`` (T,24)."""
        return mano_forward(
            self.model,
            global_orient=R.as_rotvec().reshape(-1, 3),
            hand_pose=np.atleast_2d(theta) @ self.D,
            transl=np.atleast_2d(p) - self.J0,
            v_template=self.v_template,
            flat_hand_mean=True,
            use_pca=False,
        )

    def palm_point_rest(self) -> np.ndarray:
        J = self.model.J_regressor @ self.v_template
        return 0.4 * J[0] + 0.6 * J[4] + np.array([0.0, -0.010, 0.0])

    def rest_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """(finger direction, palm normal) of the rest pose."""
        J = self.model.J_regressor @ self.v_template
        n = np.array([0.0, -1.0, 0.0])
        d = J[4] - J[0]
        d -= d @ n * n
        return d / np.linalg.norm(d), n


def frame_from_axes(d_rest: np.ndarray, n_rest: np.ndarray, d_world: np.ndarray, n_world: np.ndarray) -> Rotation:
    """Rotation taking the rest (finger direction, palm normal) onto the desired world pair."""

    def basis(d: np.ndarray, n: np.ndarray) -> np.ndarray:
        n = n / np.linalg.norm(n)
        d = d - d @ n * n
        d /= np.linalg.norm(d)
        return np.stack([d, n, np.cross(d, n)], axis=1)

    return Rotation.from_matrix(basis(d_world, n_world) @ basis(d_rest, n_rest).T)


@dataclass(frozen=True)
class PadContact:
    """A finger pad placed on a surface point (object frame) with the surface's outward normal."""

    finger: str
    point: tuple[float, float, float]
    normal: tuple[float, float, float]


@dataclass
class Grasp:
    """A solved grasp, in the frame the targets were given in (the object / part frame)."""

    R: Rotation
    p: np.ndarray  # wrist joint position
    theta: np.ndarray  # (24,) DOF angles
    contact_error: float  # max pad-to-target distance (m)
    penetration: float  # deepest hand vertex inside the scene (m, >= 0)


def _dof_bounds() -> tuple[np.ndarray, np.ndarray]:
    lo, hi = [], []
    for n in DOF_NAMES:
        if n.endswith("_flex"):
            lo.append(-0.4 if n.startswith("thumb") else -0.15)
            hi.append(1.6 if n.startswith("thumb") else 1.9)
        elif n.endswith("_abd"):
            lo.append(-0.5)
            hi.append(0.6)
        else:
            lo.append(-0.6)
            hi.append(0.6)
    return np.asarray(lo), np.asarray(hi)


def relaxed_theta(curl: float = 0.25, thumb: float = 0.1) -> np.ndarray:
    """A relaxed hand: fingers slightly curled, thumb slightly flexed."""
    th = np.zeros(len(DOF_NAMES))
    for i, n in enumerate(DOF_NAMES):
        if n.endswith("_flex"):
            th[i] = thumb if n.startswith("thumb") else curl
    th[DOF_NAMES.index("thumb1_abd")] = 0.25
    return th


def solve_grasp(
    hand: SynthHand,
    contacts: Sequence[PadContact],
    scene_sdf: SDF,
    *,
    palm_target: np.ndarray,
    finger_dir: np.ndarray,
    palm_normal: np.ndarray,
    theta0: np.ndarray | None = None,
    clearance: float = 0.0,
    exempt_segments: Sequence[str] = (),
    max_nfev: int = 80,
) -> Grasp:
    """Wrist pose and finger DOFs putting the named finger pads on their targets (see module doc).

    The hand's rest finger direction / palm normal are first aligned with ``finger_dir`` / ``palm_normal``
    and the palm point put at ``palm_target``; least squares then refines all 30 unknowns. Vertices keep
    ``clearance`` from the scene, except those of ``exempt_segments`` (which only must not penetrate).
    """
    theta0 = relaxed_theta(0.5, 0.3) if theta0 is None else np.asarray(theta0, float)
    d_r, n_r = hand.rest_axes()
    R0 = frame_from_axes(d_r, n_r, np.asarray(finger_dir, float), np.asarray(palm_normal, float))
    c = hand.palm_point_rest()
    p0 = np.asarray(palm_target, float) - R0.apply(c - hand.J0)
    fingers = [FINGER_ORDER.index(k.finger) for k in contacts]
    pad_ids = [PAD_VERTEX_IDS[i] for i in fingers]
    distal = [DISTAL_JOINT[k.finger] for k in contacts]
    n_rest = pad_normals_rest(hand.side)[fingers]
    targets = np.asarray([k.point for k in contacts], float)
    t_normals = np.asarray([k.normal for k in contacts], float)
    w_c, w_n, w_p, w_palm, w_rot, w_th = 10.0, 0.01, 10.0, 0.3, 0.02, 0.01
    seg = vertex_segments(hand.model)
    margin = np.full(len(seg), clearance)
    margin[np.isin(seg, [SEGMENT_NAMES.index(n) for n in exempt_segments])] = 0.0

    def unpack(X: np.ndarray) -> tuple[Rotation, np.ndarray, np.ndarray]:
        return R0 * Rotation.from_rotvec(X[:, :3]), X[:, 3:6], X[:, 6:]

    def residuals(X: np.ndarray) -> np.ndarray:
        R, p, th = unpack(X)
        out = hand.forward(R, p, th)
        v = out.vertices
        pads = v[:, pad_ids]
        normals = np.einsum("bkij,kj->bki", out.joint_rotations[:, distal], n_rest)
        pen = np.minimum(scene_sdf(v) - margin, 0.0)
        palm = R.apply(c - hand.J0) + p
        parts = [
            w_c * (pads - targets).reshape(len(X), -1),
            w_n * (normals + t_normals).reshape(len(X), -1),
            w_p * pen,
            w_palm * (palm - palm_target),
            w_rot * X[:, :3],
            w_th * (th - theta0),
        ]
        return np.concatenate(parts, axis=1)

    lo, hi = _dof_bounds()
    x0 = np.concatenate([np.zeros(3), p0, np.clip(theta0, lo, hi)])
    h = 1e-6

    def fun(x: np.ndarray) -> np.ndarray:
        return residuals(x[None])[0]

    def jac(x: np.ndarray) -> np.ndarray:
        X = np.vstack([x, x + h * np.eye(len(x))])
        r = residuals(X)
        return ((r[1:] - r[0]) / h).T

    bounds = (np.r_[np.full(6, -np.inf), lo], np.r_[np.full(6, np.inf), hi])
    sol = least_squares(
        fun, x0, jac=jac, bounds=bounds, max_nfev=max_nfev, x_scale="jac", method="trf", tr_solver="lsmr"
    )
    R, p, th = unpack(sol.x[None])
    out = hand.forward(R, p, th)
    err = float(np.linalg.norm(out.vertices[0, pad_ids] - targets, axis=1).max())
    pen = float(max(0.0, -scene_sdf(out.vertices[0]).min()))
    return Grasp(R=R[0], p=p[0].copy(), theta=th[0].copy(), contact_error=err, penetration=pen)


# ---------------------------------------------------------------------------------------------------------
# Key-frame tracks


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _segment_alpha(frames: np.ndarray, T: int) -> tuple[np.ndarray, np.ndarray]:
    f = np.arange(T)
    k = np.clip(np.searchsorted(frames, f, side="right") - 1, 0, len(frames) - 2)
    span = np.maximum(frames[k + 1] - frames[k], 1)
    return k, smoothstep((f - frames[k]) / span)


def vector_track(frames: Sequence[int], values: np.ndarray, T: int) -> np.ndarray:
    """Piecewise smoothstep interpolation of key values (K, D) -> (T, D); constant outside the keys."""
    fr = np.asarray(frames)
    vals = np.asarray(values, float)
    if len(fr) == 1:
        return np.repeat(vals, T, axis=0)
    k, a = _segment_alpha(fr, T)
    return vals[k] + a[:, None] * (vals[k + 1] - vals[k])


def rigid_track(
    frames: Sequence[int], rotations: Sequence[Rotation], positions: np.ndarray, T: int
) -> tuple[Rotation, np.ndarray]:
    """Object track: smoothstep in time, slerp for rotation, lerp for position."""
    fr = np.asarray(frames)
    R = Rotation.concatenate(list(rotations))
    P = np.asarray(positions, float)
    if len(fr) == 1:
        return Rotation.concatenate([R[0]] * T), np.repeat(P, T, axis=0)
    k, a = _segment_alpha(fr, T)
    delta = (R[k].inv() * R[k + 1]).as_rotvec()
    return R[k] * Rotation.from_rotvec(a[:, None] * delta), P[k] + a[:, None] * (P[k + 1] - P[k])


@dataclass(frozen=True)
class HandKey:
    """A key of a hand track at ``frame``.

    kind: ``world`` (R, p in the world), ``object`` (R, p relative to the object at that frame),
    ``follow`` (stay rigidly attached to the object since the previous key), ``hold`` (stay still),
    ``offset`` (move by ``p`` in the world, rotation unchanged).
    """

    frame: int
    kind: Literal["world", "object", "follow", "hold", "offset"]
    R: Rotation | None = None
    p: tuple[float, float, float] | np.ndarray | None = None


def _key_rotation(key: HandKey) -> Rotation:
    if key.R is None:
        raise ValueError(f"the {key.kind} hand key at frame {key.frame} needs a rotation R")
    return key.R


def hand_track(keys: Sequence[HandKey], obj_R: Rotation, obj_p: np.ndarray, T: int) -> tuple[Rotation, np.ndarray]:
    """Wrist rotation (T) and position (T, 3) from keys (the first one a ``world`` key)."""
    if keys[0].kind != "world":
        raise ValueError("the first hand key must be a world key")
    rv = np.zeros((T, 3))
    P = np.zeros((T, 3))
    R_cur, p_cur = _key_rotation(keys[0]), np.asarray(keys[0].p, float)
    f_prev = keys[0].frame
    rv[: f_prev + 1] = R_cur.as_rotvec()
    P[: f_prev + 1] = p_cur
    for key in keys[1:]:
        f = np.arange(f_prev + 1, key.frame + 1)
        if len(f) == 0:
            continue
        if key.kind == "follow":
            rel_R = obj_R[f_prev].inv() * R_cur
            rel_p = obj_R[f_prev].inv().apply(p_cur - obj_p[f_prev])
            Rs = obj_R[f] * rel_R
            ps = obj_R[f].apply(rel_p) + obj_p[f]
        else:
            if key.kind == "hold":
                R_t, p_t = R_cur, p_cur
            elif key.kind == "world":
                R_t, p_t = _key_rotation(key), np.asarray(key.p, float)
            elif key.kind == "object":
                R_t = obj_R[key.frame] * _key_rotation(key)
                p_t = obj_R[key.frame].apply(np.asarray(key.p, float)) + obj_p[key.frame]
            elif key.kind == "offset":
                R_t, p_t = R_cur, p_cur + np.asarray(key.p, float)
            else:
                raise ValueError(f"unknown hand key kind {key.kind}")
            a = smoothstep((f - f_prev) / (key.frame - f_prev))
            Rs = R_cur * Rotation.from_rotvec(a[:, None] * (R_cur.inv() * R_t).as_rotvec())
            ps = p_cur + a[:, None] * (p_t - p_cur)
        rv[f] = Rs.as_rotvec()
        P[f] = ps
        R_cur, p_cur, f_prev = Rs[-1], ps[-1], key.frame
    rv[f_prev + 1 :] = R_cur.as_rotvec()
    P[f_prev + 1 :] = p_cur
    return Rotation.from_rotvec(rv), P


# ---------------------------------------------------------------------------------------------------------
# Truth


def segment_min_distance(
    vertices: np.ndarray, segments: np.ndarray, part_R: Rotation, part_p: np.ndarray, sdf: SDF
) -> np.ndarray:
    """(T, 15) minimum signed distance from each segment's vertices to a part (negative = inside)."""
    T = len(vertices)
    loc = np.einsum("tba,tvb->tva", part_R.as_matrix(), vertices - part_p[:, None])  # R^T (v - p)
    d = sdf(loc)  # (T, V)
    out = np.full((T, N_SEGMENTS), np.inf)
    for s in range(N_SEGMENTS):
        sel = segments == s
        if sel.any():
            out[:, s] = d[:, sel].min(axis=1)
    return out


def runs(mask: npt.ArrayLike) -> list[list[int]]:
    """``[start, end)`` intervals where ``mask`` is true."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [[int(a), int(b)] for a, b in zip(edges[::2], edges[1::2])]


def contact_truth(min_dist: np.ndarray, threshold: float = CONTACT_THRESHOLD) -> dict[str, object]:
    """JSON-ready summary of one hand and one object part from its (T, 15) minimum distances.

    ``contact_frames``: frames where any finger segment is within ``threshold`` (a flat list);
    ``contact_intervals``: the same as ``[start, end)`` runs; ``segments``: the segments that touch at all;
    ``segment_intervals``: per touching segment, its runs; ``max_penetration_m``: deepest vertex inside.
    """
    contact = min_dist < threshold
    any_contact = contact.any(axis=1)
    touching = [s for s in range(N_SEGMENTS) if contact[:, s].any()]
    return {
        "contact_frames": np.flatnonzero(any_contact).astype(int).tolist(),
        "contact_intervals": runs(any_contact),
        "segments": [SEGMENT_NAMES[s] for s in touching],
        "segment_intervals": {SEGMENT_NAMES[s]: runs(contact[:, s]) for s in touching},
        "max_penetration_m": round(float(max(0.0, -min_dist.min())), 6),
    }


__all__ = [
    "CONTACT_THRESHOLD",
    "Box",
    "Cylinder",
    "Grasp",
    "HalfSpace",
    "HandKey",
    "PadContact",
    "SynthHand",
    "box_mesh",
    "contact_truth",
    "frame_from_axes",
    "hand_track",
    "relaxed_theta",
    "rigid_track",
    "runs",
    "segment_min_distance",
    "smoothstep",
    "solve_grasp",
    "union",
    "vector_track",
]
