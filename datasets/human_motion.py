"""The common in-memory form of human hand-object motion that every dataset reader returns.

Conventions: world frame z up, metres, radians, seconds; quaternions ``x y z w``. ``T`` frames at ``fps``,
the raw frames ``frame_range = [start, end)`` of the source sequence. Hand keypoints are the 21 of
:data:`contrack.human.mano.KEYPOINT_NAMES` (16 MANO joints, then the tips thumb, index, middle, ring,
pinky). ``world_offset`` is the translation the reader added to the dataset's own world coordinates
(e.g. GRAB: ``(0, 0, -table_top)``), so ``dataset = ours - world_offset``.

Helpers shared by the readers (frame-range selection, shape / finiteness checks that raise
:class:`~contrack.core.errors.UserError` naming the file and field) live here too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from contrack.core.errors import field_error
from contrack.human.mano import N_KEYPOINTS, ManoModel

Side = Literal["left", "right"]


@dataclass(eq=False)
class HandMotion:
    """One hand over T frames.

    Attributes:
        side: ``"left"`` or ``"right"``.
        keypoints: (T, 21, 3) world keypoints (16 MANO joints + 5 tips).
        wrist_position: (T, 3) world wrist joint (MANO joint 0).
        wrist_rotation: (T, 3, 3) world rotation of the wrist frame (MANO: ``R(global_orient)``, rest axes).
        mano_params: MANO parameters that reproduce the hand in our world frame, or None (keypoint files):
            ``global_orient`` (T, 3), ``transl`` (T, 3), ``fullpose`` (T, 45) absolute axis-angle of joints
            1..15 (use with ``flat_hand_mean=True``), ``hand_pose`` (T, n) as stored by the dataset,
            ``flat_hand_mean`` () bool for ``hand_pose``, and the shape: ``betas`` (10,) or (T, 10), or
            ``v_template`` (778, 3).
        vertices: (T, 778, 3) world MANO vertices, or None.
        mano_model: the model the vertices were computed with (not serialised), or None.
    """

    side: Side
    keypoints: np.ndarray
    wrist_position: np.ndarray
    wrist_rotation: np.ndarray
    mano_params: dict[str, np.ndarray] | None = None
    vertices: np.ndarray | None = None
    mano_model: ManoModel | None = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        return int(self.keypoints.shape[0])

    @property
    def wrist_quat_xyzw(self) -> np.ndarray:
        """(T, 4) wrist orientation, sign-continuous."""
        return continuous_quats(Rotation.from_matrix(self.wrist_rotation).as_quat())

    def check(self) -> None:
        T = self.n_frames
        _expect(self.keypoints, (T, N_KEYPOINTS, 3), f"hands[{self.side}].keypoints")
        _expect(self.wrist_position, (T, 3), f"hands[{self.side}].wrist_position")
        _expect(self.wrist_rotation, (T, 3, 3), f"hands[{self.side}].wrist_rotation")
        if self.vertices is not None:
            _expect(self.vertices, (T, -1, 3), f"hands[{self.side}].vertices")


@dataclass(eq=False)
class ObjectMotion:
    """One rigid object (or one part of an articulated object) over T frames.

    Attributes:
        name: object (part) name, e.g. ``"cubesmall"`` or ``"box_top"``.
        vertices: (V, 3) mesh vertices in the object frame (m).
        faces: (F, 3) triangle indices.
        translations: (T, 3) object frame origin in the world (m).
        orientations_xyzw: (T, 4) object frame orientation (unit, sign-continuous): world = R v + t.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    translations: np.ndarray
    orientations_xyzw: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.translations.shape[0])

    def rotations(self) -> np.ndarray:
        """(T, 3, 3) rotation matrices."""
        return Rotation.from_quat(self.orientations_xyzw).as_matrix()

    def world_vertices(self, frames: slice | np.ndarray | None = None) -> np.ndarray:
        """(T', V, 3) posed mesh vertices for the selected frames (all by default)."""
        sel = slice(None) if frames is None else frames
        R = self.rotations()[sel]
        return np.einsum("tab,vb->tva", R, self.vertices) + self.translations[sel][:, None]

    def check(self) -> None:
        T = self.n_frames
        _expect(self.vertices, (-1, 3), f"objects[{self.name}].vertices")
        _expect(self.faces, (-1, 3), f"objects[{self.name}].faces")
        _expect(self.translations, (T, 3), f"objects[{self.name}].translations")
        _expect(self.orientations_xyzw, (T, 4), f"objects[{self.name}].orientations_xyzw")


@dataclass(eq=False)
class HumanMotion:
    """Hands and objects of one sequence (clip), as every reader returns it.

    Attributes:
        fps: frame rate of the frames held (Hz).
        source: dataset name (``"grab"``, ``"arctic"``, ``"keypoints"``, ...).
        sequence_id: e.g. ``"s1/cubesmall_pass_1"``.
        frame_range: ``(start, end)`` raw frames of the source sequence, end exclusive.
        hands: one :class:`HandMotion` per hand present (order: as the dataset lists them).
        objects: one :class:`ObjectMotion` per object or part.
        articulations: hinge angle (rad, (T,)) between object parts ``(i, j)`` (ARCTIC).
        world_offset: (3,) translation added to the dataset's world coordinates.
        meta: free-form facts (source file, subject, intent, conventions applied).
    """

    fps: float
    source: str
    sequence_id: str
    frame_range: tuple[int, int]
    hands: list[HandMotion]
    objects: list[ObjectMotion] = field(default_factory=list)
    articulations: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)
    world_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.check()

    @property
    def n_frames(self) -> int:
        return int(self.frame_range[1] - self.frame_range[0])

    @property
    def duration(self) -> float:
        return self.n_frames / float(self.fps)

    @property
    def sides(self) -> list[str]:
        return [h.side for h in self.hands]

    def hand(self, side: Side) -> HandMotion | None:
        """The hand of that side, or None."""
        return next((h for h in self.hands if h.side == side), None)

    def check(self) -> None:
        """Internal consistency (shapes agree on T); raises ValueError (a programming error, not user input)."""
        T = self.n_frames
        if not self.hands and not self.objects:
            raise ValueError("HumanMotion without hands and objects")
        for h in self.hands:
            h.check()
            if h.n_frames != T:
                raise ValueError(f"hand {h.side}: {h.n_frames} frames, expected {T}")
        for o in self.objects:
            o.check()
            if o.n_frames != T:
                raise ValueError(f"object {o.name}: {o.n_frames} frames, expected {T}")
        for key, a in self.articulations.items():
            if np.shape(a) != (T,):
                raise ValueError(f"articulation {key}: shape {np.shape(a)}, expected ({T},)")


def _expect(arr: np.ndarray, shape: tuple[int, ...], name: str) -> None:
    if arr.ndim != len(shape) or any(s >= 0 and s != a for s, a in zip(shape, arr.shape)):
        raise ValueError(f"{name}: shape {arr.shape}, expected {shape}")


# ---------------------------------------------------------------------------------------------------------
# Reader helpers


def continuous_quats(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs so consecutive ones have a non-negative dot product (vectorised)."""
    q = np.asarray(q, np.float64)
    if len(q) < 2:
        return q.copy()
    flips = np.sum(q[1:] * q[:-1], axis=1) < 0
    sign = np.concatenate([[1.0], np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)])
    return q * sign[:, None]


def select_frames(n_total: int, frames: tuple[int, int | None] | None, path: str | Path) -> tuple[int, int]:
    """Validate a ``[start, end)`` frame range (end None = to the end) against ``n_total`` frames."""
    if frames is None:
        start, end = 0, n_total
    else:
        start, end = int(frames[0]), n_total if frames[1] is None else int(frames[1])
    if not (0 <= start < end <= n_total):
        raise field_error(path, "frames", f"range [{start}, {end}) out of bounds", f"0 <= start < end <= {n_total}")
    return start, end


def check_array(
    arr: Any, shape: tuple[int | None, ...], path: str | Path, name: str, *, shape_text: str | None = None
) -> np.ndarray:
    """``arr`` as a float64 array of ``shape`` (None = any size), or a UserError naming file and field."""
    try:
        a = np.asarray(arr, dtype=np.float64)
    except (TypeError, ValueError):
        raise field_error(path, name, f"not numeric ({type(arr).__name__})", "a numeric array") from None
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        expected = shape_text or "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise field_error(path, name, f"shape {tuple(a.shape)}", expected)
    return a


def check_number(value: Any, path: str | Path, name: str, expected: str, *, integer: bool = False) -> float:
    """One number stored in a file (a Python / numpy scalar or a one-element array), or a UserError."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        arr = np.asarray(None)
    ok = arr.size == 1 and arr.dtype.kind in "iuf"
    if ok and integer:
        ok = bool(np.isfinite(arr).all()) and float(arr.reshape(())) % 1 == 0
    if not ok:
        item = arr.reshape(()).item() if arr.size == 1 and arr.dtype.kind != "O" else value
        if isinstance(item, (str, bytes, int, float, bool)):
            shown = repr(item)[:40]
        elif isinstance(item, np.ndarray):
            shown = f"an array of shape {item.shape}"
        else:
            shown = f"a {type(item).__name__}"
        raise field_error(path, name, f"{shown}, not {'a whole number' if integer else 'a number'}", expected)
    return float(arr.reshape(()))


def check_text(value: Any, path: str | Path, name: str, limit: int = 200) -> str:
    """A short printable name stored in a file (str, bytes or a 0-d array of them), or a UserError."""
    item = value.item() if isinstance(value, np.ndarray) and value.size == 1 else value
    try:
        text = item.decode("utf-8") if isinstance(item, bytes) else item
        ok = isinstance(text, str) and len(text) <= limit and text.isprintable() and bool(text.encode("utf-8"))
    except (UnicodeDecodeError, UnicodeEncodeError):
        ok = False
    if not ok:
        shown = repr(item)[:40] if isinstance(item, (str, bytes)) else f"a {type(item).__name__}"
        raise field_error(path, name, f"{shown}, not a printable name", f"a UTF-8 name of at most {limit} characters")
    return text


MAX_ABS_VALUE = 1e6
"""Largest magnitude :func:`check_finite` accepts: no position (m, or mm for ARCTIC objects), angle (rad) or
coefficient of the supported datasets comes near it; a larger number is a corrupted one."""


def check_finite(arr: np.ndarray, path: str | Path, name: str, first_frame: int = 0) -> None:
    """UserError naming the first frame with a NaN / inf, or a magnitude above :data:`MAX_ABS_VALUE`, in ``arr``
    (frames on axis 0)."""
    flat = arr.reshape(len(arr), -1) if arr.ndim > 1 else arr.reshape(-1, 1)
    bad = ~np.isfinite(flat).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise field_error(
            path, name, f"non-finite value at frame {first_frame + k} ({int(bad.sum())} frames)", "finite values"
        )
    huge = (np.abs(flat) > MAX_ABS_VALUE).any(axis=1)
    if huge.any():
        k = int(np.flatnonzero(huge)[0])
        raise field_error(
            path,
            name,
            f"value {np.abs(flat[k]).max():.3g} at frame {first_frame + k} ({int(huge.sum())} frames)",
            f"magnitudes below {MAX_ABS_VALUE:g} (a corrupted number?)",
        )


def hand_from_mano(
    side: Side,
    model: ManoModel,
    *,
    global_orient: np.ndarray,
    fullpose: np.ndarray,
    transl: np.ndarray,
    shape: dict[str, np.ndarray],
    raw_pose: dict[str, np.ndarray],
    with_vertices: bool = True,
) -> HandMotion:
    """Run MANO and package a :class:`HandMotion` (``fullpose`` absolute, flat-mean convention)."""
    out = model.forward(
        global_orient=global_orient,
        hand_pose=fullpose,
        transl=transl,
        betas=shape.get("betas"),
        v_template=shape.get("v_template"),
        flat_hand_mean=True,
        use_pca=False,
    )
    params = {"global_orient": global_orient, "transl": transl, "fullpose": fullpose, **raw_pose, **shape}
    return HandMotion(
        side=side,
        keypoints=out.keypoints,
        wrist_position=out.joints[:, 0].copy(),
        wrist_rotation=out.joint_rotations[:, 0].copy(),
        mano_params=params,
        vertices=out.vertices if with_vertices else None,
        mano_model=model,
    )


__all__ = [
    "MAX_ABS_VALUE",
    "HandMotion",
    "HumanMotion",
    "ObjectMotion",
    "check_array",
    "check_finite",
    "check_number",
    "check_text",
    "continuous_quats",
    "hand_from_mano",
    "select_frames",
]
