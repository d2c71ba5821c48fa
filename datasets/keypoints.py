"""Plain keypoint files: 21 hand keypoints and a wrist pose per hand, with objects optional.

Format: one ``.npz`` (numpy ``savez``; no pickles), units m / rad, world frame z up:

==================================  ==========  ====================================================
key                                 shape       meaning
==================================  ==========  ====================================================
``fps``                             ()          frame rate (Hz), required
``keypoints_right``, ``_left``      (T, 21, 3)  at least one side; order per ``keypoint_order``
``wrist_quat_xyzw_right``, ``_left``  (T, 4)      wrist orientation, required per present side: the
                                                rotation taking the MANO rest-pose hand axes to the
                                                world (what ``R(global_orient)`` is for MANO data)
``wrist_pos_right``, ``_left``      (T, 3)      wrist position; default keypoint 0
``keypoint_order``                  () str      ``"mano"`` (default: 16 MANO joints, then tips thumb,
                                                index, middle, ring, pinky) or ``"openpose"``
``sides``                           (H,) str    optional order of the hands (default right, left)
``sequence_id``, ``source``         () str      optional labels
``object_names``                    (O,) str    optional objects, then for each i < O:
``object_<i>_vertices``, ``_faces``  (V,3),(F,3) mesh in the object frame
``object_<i>_translations``         (T, 3)      object pose in the world: ``world = R v + t``
``object_<i>_orientations_xyzw``    (T, 4)
``articulation_<i>_<j>``            (T,)        optional hinge angle between objects i and j
==================================  ==========  ====================================================

Keypoints are returned in our (MANO) order whatever the file's order. :func:`write_keypoints` writes
this format from any :class:`HumanMotion` (e.g. one read from GRAB).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from contrack.core.atomic import atomic_path
from contrack.core.errors import field_error
from contrack.core.safe_pickle import load_npz
from contrack.datasets.human_motion import (
    HandMotion,
    HumanMotion,
    ObjectMotion,
    check_array,
    check_finite,
    check_text,
    continuous_quats,
    select_frames,
)
from contrack.datasets.meshio import check_mesh
from contrack.datasets.plausibility import check_fps, check_motion
from contrack.human.mano import MANO_FROM_OPENPOSE, OPENPOSE_FROM_MANO

FORMAT_VERSION = 1


def read_keypoints(
    path: str | Path, *, frames: tuple[int, int | None] | None = None, force: bool = False
) -> HumanMotion:
    """Read a keypoint ``.npz`` (see the module doc).

    ``force`` accepts implausible data (:mod:`contrack.datasets.plausibility`).

    Raises:
        UserError: missing file / key, wrong shapes, bad frame range, NaN values, zero quaternions, a frame
            rate that is not a positive number, implausible data (unless ``force``).
    """
    path = Path(path)
    if not path.is_file():
        raise field_error(path, "file", "not found", "a keypoint .npz file")
    data = load_npz(path, allow_objects=False, expected="a keypoint .npz (numpy savez, no pickles)")
    if "fps" not in data:
        raise field_error(path, "fps", "missing", "() frame rate in Hz")
    fps = check_fps(data["fps"], path, "fps", force=force)
    present = [s for s in ("right", "left") if f"keypoints_{s}" in data]
    order_hint = [check_text(s, path, "sides") for s in np.atleast_1d(data.get("sides", np.array(present)))]
    sides = [s for s in order_hint if s in present] + [s for s in present if s not in order_hint]
    if not sides:
        raise field_error(path, "keypoints_right", "missing (and keypoints_left)", "(T, 21, 3) for at least one hand")
    order = check_text(data.get("keypoint_order", "mano"), path, "keypoint_order")
    if order not in ("mano", "openpose"):
        raise field_error(path, "keypoint_order", f"'{order}'", "'mano' or 'openpose'")
    T_total = int(np.shape(data[f"keypoints_{sides[0]}"])[0]) if np.ndim(data[f"keypoints_{sides[0]}"]) == 3 else -1
    if T_total <= 0:
        check_array(data[f"keypoints_{sides[0]}"], (None, 21, 3), path, f"keypoints_{sides[0]}")
    start, end = select_frames(T_total, frames, path)
    sl = slice(start, end)

    hands = []
    for side in sides:
        kp = check_array(
            data[f"keypoints_{side}"], (T_total, 21, 3), path, f"keypoints_{side}", shape_text=f"({T_total}, 21, 3)"
        )[sl]
        if order == "openpose":
            kp = kp[:, list(MANO_FROM_OPENPOSE)]
        key = f"wrist_quat_xyzw_{side}"
        if key not in data:
            raise field_error(path, key, "missing", f"({T_total}, 4) wrist orientation, x y z w")
        q = check_array(data[key], (T_total, 4), path, key, shape_text=f"({T_total}, 4)")[sl]
        pos_key = f"wrist_pos_{side}"
        pos = (
            check_array(data[pos_key], (T_total, 3), path, pos_key, shape_text=f"({T_total}, 3)")[sl]
            if pos_key in data
            else kp[:, 0].copy()
        )
        for name, arr in ((f"keypoints_{side}", kp), (key, q), (pos_key, pos)):
            check_finite(arr, path, name, start)
        norms = np.linalg.norm(q, axis=1)
        if (norms < 1e-6).any():
            raise field_error(
                path,
                key,
                f"zero quaternion at frame {start + int(np.flatnonzero(norms < 1e-6)[0])}",
                "unit quaternions",
            )
        R = Rotation.from_quat(q / norms[:, None]).as_matrix()
        hands.append(HandMotion(side=side, keypoints=kp, wrist_position=pos, wrist_rotation=R))  # type: ignore[arg-type]

    objects = []
    names = [
        check_text(n, path, "object_names") for n in np.atleast_1d(data.get("object_names", np.array([], dtype=str)))
    ]
    for i, name in enumerate(names):
        arrs = {}
        for field, shape in (
            ("vertices", (None, 3)),
            ("faces", (None, 3)),
            ("translations", (T_total, 3)),
            ("orientations_xyzw", (T_total, 4)),
        ):
            k = f"object_{i}_{field}"
            if k not in data:
                raise field_error(
                    path, k, "missing", "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
                )
            arrs[field] = check_array(data[k], shape, path, k)
        check_mesh(arrs["vertices"], arrs["faces"], path, f"object_{i}_vertices / _faces")
        tr, q = arrs["translations"][sl], arrs["orientations_xyzw"][sl]
        check_finite(tr, path, f"object_{i}_translations", start)
        check_finite(q, path, f"object_{i}_orientations_xyzw", start)
        n = np.linalg.norm(q, axis=1)
        if (n < 1e-6).any():
            raise field_error(path, f"object_{i}_orientations_xyzw", "zero quaternion", "unit quaternions")
        objects.append(
            ObjectMotion(name, arrs["vertices"], arrs["faces"].astype(np.int64), tr, continuous_quats(q / n[:, None]))
        )
    arts = {}
    for k, v in data.items():
        m = re.fullmatch(r"articulation_(\d+)_(\d+)", k)
        if m:
            a = check_array(v, (T_total,), path, k)[sl]
            check_finite(a, path, k, start)
            arts[(int(m.group(1)), int(m.group(2)))] = a
    motion = HumanMotion(
        fps=fps,
        source=check_text(data.get("source", "keypoints"), path, "source"),
        sequence_id=check_text(data.get("sequence_id", path.stem), path, "sequence_id"),
        frame_range=(start, end),
        hands=hands,
        objects=objects,
        articulations=arts,
        meta={"file": str(path), "keypoint_order_in_file": order},
    )
    check_motion(motion, path, force=force)
    return motion


def write_keypoints(path: str | Path, motion: HumanMotion, *, keypoint_order: str = "mano") -> Path:
    """Write ``motion`` as a keypoint file (atomically)."""
    out: dict[str, np.ndarray] = {
        "fps": np.array(float(motion.fps)),
        "keypoint_order": np.array(keypoint_order),
        "sequence_id": np.array(motion.sequence_id),
        "source": np.array(motion.source),
        "format_version": np.array(FORMAT_VERSION),
        "sides": np.array([h.side for h in motion.hands]),
    }
    for h in motion.hands:
        kp = h.keypoints if keypoint_order == "mano" else h.keypoints[:, list(OPENPOSE_FROM_MANO)]
        out[f"keypoints_{h.side}"] = kp
        out[f"wrist_pos_{h.side}"] = h.wrist_position
        out[f"wrist_quat_xyzw_{h.side}"] = h.wrist_quat_xyzw
    if motion.objects:
        out["object_names"] = np.array([o.name for o in motion.objects])
    for i, o in enumerate(motion.objects):
        out[f"object_{i}_vertices"] = o.vertices
        out[f"object_{i}_faces"] = o.faces
        out[f"object_{i}_translations"] = o.translations
        out[f"object_{i}_orientations_xyzw"] = o.orientations_xyzw
    for (i, j), a in motion.articulations.items():
        out[f"articulation_{i}_{j}"] = a
    with atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, allow_pickle=False, **out)
    return Path(path)


__all__ = ["FORMAT_VERSION", "read_keypoints", "write_keypoints"]
