"""The clip's reference at the action rate (60 Hz), as the environment consumes it.

Resampling (release, docs/simulation.md#reference-resampling): ``T_act = floor((T - 1) f_act /
f_raw) + 1`` frames at times ``t_k = k f_raw / f_act`` (raw-frame units, exact rational arithmetic), with
``i0 = floor(t_k)``, ``i1 = min(i0 + 1, T - 1)``, ``w = t_k - i0``:

* joints, object translations, articulation angles: linear interpolation;
* object quaternions: a sign-continuity fix on the raw track first, then nlerp (q1 moved into q0's
  hemisphere, blended linearly, renormalised);
* contact flags and points: nearest neighbour (:func:`contrack.contacts.link_groups.resample_nearest`).

Link-group contacts come from the clip's ``link_contacts`` when present, else they are aggregated from
its segment ``contacts`` (:func:`contrack.contacts.link_groups.link_contacts`); a clip with neither has no
contact targets (all zero).

Reference velocities (for the reference physics states the reset library starts from,
docs/simulation.md#reference-states): finite differences at 60 Hz, central inside and one-sided at the
ends; angular velocity is the rotation vector of ``q_{k+1} q_{k-1}^{-1}`` over ``2 dt`` (world frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from scipy.spatial.transform import Rotation

from contrack.contacts.link_groups import link_contacts, link_names, resample_nearest
from contrack.core.errors import field_error
from contrack.core.rotations import nlerp, sign_continuous
from contrack.datasets.clip import Clip

ACTION_RATE_HZ = 60.0


def _rational(rate: float) -> Fraction:
    if not np.isfinite(rate) or rate <= 0:
        raise ValueError(f"frame rate {rate!r} (expected a positive number)")
    return Fraction(float(rate)).limit_denominator(10_000)


def resample_times(
    num_frames: int, src_fps: float, dst_fps: float = ACTION_RATE_HZ
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(i0, i1, w)`` per destination frame: raw neighbours and the weight of ``i1`` (linear resampling)."""
    ratio = _rational(src_fps) / _rational(dst_fps)  # raw frames per destination frame, p / q
    p, q = ratio.numerator, ratio.denominator
    n = int((num_frames - 1) * q // p) + 1
    k = np.arange(n, dtype=np.int64)
    i0 = (k * p) // q
    w = (k * p - i0 * q) / q
    i0 = np.minimum(i0, num_frames - 1)
    i1 = np.minimum(i0 + 1, num_frames - 1)
    return i0, i1, w.astype(np.float64)


def resample_linear(x: np.ndarray, src_fps: float, dst_fps: float = ACTION_RATE_HZ) -> np.ndarray:
    """Linear interpolation of ``x`` (T, ...) along axis 0 to ``dst_fps`` (float64)."""
    x = np.asarray(x, dtype=np.float64)
    i0, i1, w = resample_times(len(x), src_fps, dst_fps)
    w = w.reshape(-1, *([1] * (x.ndim - 1)))
    return (1.0 - w) * x[i0] + w * x[i1]


def resample_quat(q_xyzw: np.ndarray, src_fps: float, dst_fps: float = ACTION_RATE_HZ) -> np.ndarray:
    """Sign-continuity fix, then nlerp of (T, 4) xyzw quaternions to ``dst_fps``."""
    q = sign_continuous(np.asarray(q_xyzw, dtype=np.float64), axis=0)
    i0, i1, w = resample_times(len(q), src_fps, dst_fps)
    return nlerp(q[i0], q[i1], w)


def finite_difference(x: np.ndarray, dt: float) -> np.ndarray:
    """Central differences along axis 0, one-sided at the ends (zeros for a single frame)."""
    x = np.asarray(x, dtype=np.float64)
    if len(x) < 2:
        return np.zeros_like(x)
    return np.gradient(x, dt, axis=0, edge_order=1)


def angular_velocity(q_xyzw: np.ndarray, dt: float) -> np.ndarray:
    """(T, 3) world-frame angular velocity of a (T, 4) xyzw track: rotvec(q_{k+1} q_{k-1}^-1) / (2 dt)."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    n = len(q)
    if n < 2:
        return np.zeros((n, 3))
    nxt = np.minimum(np.arange(n) + 1, n - 1)
    prv = np.maximum(np.arange(n) - 1, 0)
    span = (nxt - prv) * dt
    rel = Rotation.from_quat(q[nxt]) * Rotation.from_quat(q[prv]).inv()
    return rel.as_rotvec() / span[:, None]


@dataclass
class Reference:
    """The reference at the action rate. T frames, H hands, O objects, L link groups.

    Attributes:
        qpos: (T, H, 19) joint targets, clip order.
        qvel: (T, H, 19) finite-difference joint velocities.
        obj_pos: (T, O, 3) object positions (world).
        obj_quat: (T, O, 4) object orientations, xyzw, sign-continuous per object.
        obj_linvel / obj_angvel: (T, O, 3) finite-difference velocities (world frame).
        contact: (T, O, H, L) bool link-group contact flags.
        contact_points: (T, O, H, L, 3) object-frame points, 0 where no contact.
        articulations: {(i, j): (T,)} hinge angles resampled linearly (ARCTIC).
        fps: the action rate.
    """

    qpos: np.ndarray
    qvel: np.ndarray
    obj_pos: np.ndarray
    obj_quat: np.ndarray
    obj_linvel: np.ndarray
    obj_angvel: np.ndarray
    contact: np.ndarray
    contact_points: np.ndarray
    articulations: dict[tuple[int, int], np.ndarray]
    link_names: list[str]
    fps: float = ACTION_RATE_HZ

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    @property
    def num_hands(self) -> int:
        return int(self.qpos.shape[1])

    @property
    def num_objects(self) -> int:
        return int(self.obj_pos.shape[1])


def reference_from_clip(clip: Clip, fps: float = ACTION_RATE_HZ) -> Reference:
    """Resample ``clip`` to ``fps`` (see the module docstring)."""
    src = clip.frame_rate
    dt = 1.0 / fps
    qpos = resample_linear(clip.qpos, src, fps)
    obj_pos = np.stack([resample_linear(o.translations, src, fps) for o in clip.objects], axis=1)
    obj_quat = np.stack([resample_quat(o.orientations_xyzw, src, fps) for o in clip.objects], axis=1)
    t = len(qpos)
    names = link_names()
    n_links = len(names)
    contact = np.zeros((t, clip.num_objects, clip.num_hands, n_links), dtype=bool)
    points = np.zeros((t, clip.num_objects, clip.num_hands, n_links, 3))
    links = clip.link_contacts
    if links is None and clip.contacts is not None:
        links = link_contacts(clip.contacts)
    if links is not None:
        missing = [n for n in names if n not in links.names]
        if missing:
            where = clip.source_path if clip.source_path is not None else clip.name
            raise field_error(
                where, "link_contacts/link_names", f"missing {missing}", f"the {n_links} link groups {names}"
            )
        index = [list(links.names).index(n) for n in names]
        for o, track in enumerate(links.per_object[: clip.num_objects]):
            c = resample_nearest(track.is_contact, src, fps)[..., index] != 0
            y = np.nan_to_num(resample_nearest(track.points, src, fps)[..., index, :].astype(np.float64))
            contact[:, o] = c
            points[:, o] = np.where(c[..., None], y, 0.0)
    return Reference(
        qpos=qpos,
        qvel=finite_difference(qpos, dt),
        obj_pos=obj_pos,
        obj_quat=obj_quat,
        obj_linvel=finite_difference(obj_pos, dt),
        obj_angvel=np.stack([angular_velocity(obj_quat[:, o], dt) for o in range(clip.num_objects)], axis=1),
        contact=contact,
        contact_points=points,
        articulations={k: resample_linear(v, src, fps) for k, v in clip.articulations.items()},
        link_names=names,
        fps=fps,
    )
