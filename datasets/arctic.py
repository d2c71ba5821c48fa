"""ARCTIC raw sequences (``raw_seqs/sXX/<object>_<use|grab>_NN.{mano,object}.npy``) -> :class:`HumanMotion`.

Layout (as ARCTIC's download scripts unpack it)::

    ROOT/data/arctic_data/data/raw_seqs/s01/box_use_01.mano.npy
    ROOT/data/arctic_data/data/raw_seqs/s01/box_use_01.object.npy
    ROOT/data/arctic_data/data/meta/object_vtemplates/box/{top.obj, bottom.obj, mesh.obj, parts.json}
    ROOT/data/body_models/mano/MANO_{RIGHT,LEFT}.pkl

* ``.mano.npy``: pickled ``{'right': {...}, 'left': {...}}`` with ``rot`` (T, 3), ``pose`` (T, 45) axis-angle
  relative to ``hands_mean`` (``flat_hand_mean=False``), ``trans`` (T, 3) m, ``shape`` (10,) betas (or
  (T, 10)), ``fitting_err`` (T,). ARCTIC does not apply the left-hand shapedirs fix (default here too).
* ``.object.npy``: (T, 7) = articulation angle (rad), axis-angle rotation (3), translation (3) in **mm**.
  ``world = R v + t`` for the bottom part; the top part is first rotated about the canonical axis
  ``(0, 0, -1)`` by the angle. Part meshes are in mm (divided by 1000 here).
* Output objects: ``[<obj>_bottom, <obj>_top]`` sharing the translation, articulation ``{(0, 1): angle}``
  (the release clips' order: the top's orientation is the bottom's times ``Rz(-angle)``).
* 30 fps. Hands listed right first, then left (the release's order). World frame: ARCTIC's (z up); no
  shift unless ``ground="object"`` (lowest object vertex at the sequence's first frame -> z = 0).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from contrack.core.errors import UserError, field_error
from contrack.core.safe_pickle import load_npy, unwrap
from contrack.datasets.human_motion import (
    HandMotion,
    HumanMotion,
    ObjectMotion,
    check_array,
    check_finite,
    continuous_quats,
    hand_from_mano,
    select_frames,
)
from contrack.datasets.meshio import load_mesh
from contrack.datasets.plausibility import check_motion, implausible
from contrack.human.mano import ManoModel, find_mano_file, fix_left_shapedirs, hand_pose_to_full, load_mano

ARCTIC_FPS = 30.0
ARTICULATION_AXIS = np.array([0.0, 0.0, -1.0])
_RAW_SUBDIRS = ("raw_seqs", "data/raw_seqs", "arctic_data/data/raw_seqs", "data/arctic_data/data/raw_seqs")


def list_sequences(root: str | Path) -> list[str]:
    """The sequence ids under an ARCTIC root (its ``raw_seqs/s*/*.mano.npy``), e.g. ``s01/box_use_01``."""
    for sub in ("",) + _RAW_SUBDIRS:
        raw = Path(root) / sub
        found = sorted(str(p.relative_to(raw))[: -len(".mano.npy")] for p in raw.glob("s*/*.mano.npy"))
        if found:
            return found
    return []


def resolve_sequence(sequence: str | Path, root: str | Path | None) -> tuple[Path, Path]:
    """(``.mano.npy`` path, ``.object.npy`` path) for a path or an id like ``s01/box_use_01``."""
    seq = Path(sequence)
    name = seq.name
    for suffix in (".mano.npy", ".object.npy", ".npy"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    stems = [seq.parent / name]
    if root is not None:
        stems += [Path(root) / sub / seq.parent / name for sub in ("",) + _RAW_SUBDIRS]
    for stem in stems:
        mano_f = stem.parent / f"{stem.name}.mano.npy"
        if mano_f.is_file():
            obj_f = stem.parent / f"{stem.name}.object.npy"
            if not obj_f.is_file():
                raise field_error(obj_f, "file", "not found", "the .object.npy beside the .mano.npy")
            return mano_f.resolve(), obj_f.resolve()
    where = Path(root) if root is not None else seq
    hint = "an id like s01/box_use_01 under --root, or a .mano.npy path"
    if root is not None:
        raw = next((Path(root) / s for s in ("",) + _RAW_SUBDIRS if any((Path(root) / s).glob("s*/*.mano.npy"))), None)
        if raw is not None:
            names = sorted(str(p.relative_to(raw))[: -len(".mano.npy")] for p in raw.glob("s*/*.mano.npy"))
            hint = "one of " + ", ".join(names[:6]) + (f", ... ({len(names)} in all)" if len(names) > 6 else "")
    raise field_error(where, "sequence", f"'{sequence}' not found", hint)


def _search_up(start: Path, rel: str, levels: int = 5) -> Path | None:
    for p in [start, *start.parents][:levels]:
        if (p / rel).exists():
            return p / rel
    return None


def _load_pickled(path: Path, expected: str) -> Any:
    """A ``.npy`` file's array (object arrays via :mod:`contrack.core.safe_pickle`), 0-d object arrays unwrapped."""
    return unwrap(load_npy(path, expected=expected))


def read_arctic(
    sequence: str | Path,
    *,
    root: str | Path | None = None,
    mano: str | Path | None = None,
    frames: tuple[int, int | None] | None = None,
    ground: Literal["none", "object"] = "none",
    with_vertices: bool = True,
    fix_left: bool = False,
    models: dict[str, ManoModel] | None = None,
    force: bool = False,
) -> HumanMotion:
    """Read one ARCTIC sequence.

    Args:
        sequence: ``.mano.npy`` path (or the stem), or an id like ``"s01/box_use_01"`` under ``root``.
        root: the ARCTIC root (any of ``ROOT``, ``ROOT/data/arctic_data/data`` or its ``raw_seqs``).
        mano: MANO model location (default: ``body_models/mano`` found above the sequence folder).
        frames: raw frame range ``[start, end)``; None = all.
        ground: ``"none"`` (default) or ``"object"``.
        with_vertices: also compute MANO vertices.
        fix_left: apply the left-hand shapedirs fix (ARCTIC itself does not).
        models: already loaded models by side.
        force: accept implausible data (:mod:`contrack.datasets.plausibility`, and an object translation
            that looks like metres rather than ARCTIC's millimetres: :func:`check_object_units`).

    Raises:
        UserError: unknown sequence, missing MANO / mesh file, wrong shapes, bad frame range, NaN poses,
            implausible data (unless ``force``).
    """
    mano_path, obj_path = resolve_sequence(sequence, root)
    seq_name = mano_path.name[: -len(".mano.npy")]
    obj_name = seq_name.split("_")[0]
    hands_raw = _load_pickled(mano_path, "an ARCTIC .mano.npy (pickled dict of MANO parameters)")
    if not isinstance(hands_raw, dict) or not ({"right", "left"} & set(hands_raw)):
        raise field_error(
            mano_path, "file", f"holds {type(hands_raw).__name__}", "a dict with 'right' / 'left' MANO parameters"
        )
    obj_raw = check_array(
        _load_pickled(obj_path, "an ARCTIC .object.npy ((T, 7) array)"),
        (None, 7),
        obj_path,
        "object",
        shape_text="(T, 7): angle, axis-angle (3), translation mm (3)",
    )
    T_total = len(obj_raw)
    start, end = select_frames(T_total, frames, obj_path)
    sl = slice(start, end)
    check_finite(obj_raw[sl], obj_path, "object", start)

    meta_dir = _search_up(mano_path.parent.parent, f"meta/object_vtemplates/{obj_name}")
    if meta_dir is None and root is not None:
        meta_dir = next(
            (
                Path(root) / s / "meta/object_vtemplates" / obj_name
                for s in ("", "data", "arctic_data/data", "data/arctic_data/data")
                if (Path(root) / s / "meta/object_vtemplates" / obj_name).is_dir()
            ),
            None,
        )
    if meta_dir is None:
        raise field_error(
            mano_path,
            "object mesh",
            f"meta/object_vtemplates/{obj_name}/ not found",
            "ARCTIC's meta folder beside raw_seqs",
        )
    parts = {}
    for part in ("bottom", "top"):
        v, f = load_mesh(
            meta_dir / f"{part}.obj", field=f"{obj_name} {part} mesh", scale=1e-3, expected="ARCTIC part mesh (mm)"
        )
        parts[part] = (v, f)

    angle = obj_raw[sl, 0]
    rot = Rotation.from_rotvec(obj_raw[sl, 1:4])
    transl = obj_raw[sl, 4:7] * 1e-3
    top_rot = rot * Rotation.from_rotvec(angle[:, None] * ARTICULATION_AXIS)
    if ground == "object":  # lowest part vertex at the sequence's first frame
        r0 = Rotation.from_rotvec(obj_raw[0, 1:4])
        a0 = Rotation.from_rotvec(obj_raw[0, 0] * ARTICULATION_AXIS)
        z0 = min(
            float((r.apply(parts[p][0]) + obj_raw[0, 4:7] * 1e-3)[:, 2].min())
            for p, r in (("bottom", r0), ("top", r0 * a0))
        )
    elif ground == "none":
        z0 = 0.0
    else:
        raise UserError(f"ground: '{ground}' (expected none or object)")
    offset = np.array([0.0, 0.0, -z0])

    hands: list[HandMotion] = []
    mano_dir: Path | None = None
    for side in ("right", "left"):
        if side not in hands_raw:
            continue
        block = hands_raw[side]
        if not isinstance(block, dict):
            raise field_error(mano_path, side, f"holds {type(block).__name__}", "a dict of rot, pose, trans, shape")
        arrays = {}
        for name, width in (("rot", 3), ("pose", 45), ("trans", 3)):
            if name not in block:
                raise field_error(mano_path, f"{side}.{name}", "missing", f"({T_total}, {width})")
            arrays[name] = check_array(
                block[name], (T_total, width), mano_path, f"{side}.{name}", shape_text=f"({T_total}, {width})"
            )[sl]
            check_finite(arrays[name], mano_path, f"{side}.{name}", start)
        if "shape" not in block:
            raise field_error(mano_path, f"{side}.shape", "missing", "(10,) betas")
        betas = np.asarray(block["shape"], np.float64)
        if betas.ndim == 2 and betas.shape == (T_total, betas.shape[1]):
            betas = betas[sl]
        if betas.shape[-1] != 10 or betas.ndim not in (1, 2):
            raise field_error(mano_path, f"{side}.shape", f"shape {betas.shape}", "(10,) or (T, 10) betas")
        check_finite(np.atleast_2d(betas), mano_path, f"{side}.shape")
        if models is not None and side in models:
            model = models[side]
        else:
            mano_dir = mano_dir or _mano_location(mano, mano_path)
            model = load_mano(find_mano_file(mano_dir, side), side)
            if fix_left and side == "left":
                model = fix_left_shapedirs(model)
        full = hand_pose_to_full(model, arrays["pose"], flat_hand_mean=False, use_pca=False)
        hands.append(
            hand_from_mano(
                side,
                model,
                global_orient=arrays["rot"],
                fullpose=full,
                transl=arrays["trans"] + offset,
                shape={"betas": betas},
                raw_pose={"hand_pose": arrays["pose"], "flat_hand_mean": np.array(False)},
                with_vertices=with_vertices,
            )
        )
    objects = [
        ObjectMotion(f"{obj_name}_bottom", *parts["bottom"], transl + offset, continuous_quats(rot.as_quat())),
        ObjectMotion(f"{obj_name}_top", *parts["top"], transl + offset, continuous_quats(top_rot.as_quat())),
    ]
    check_object_units(obj_path, obj_raw[sl, 4:7], [h.wrist_position - offset for h in hands], force=force)
    motion = HumanMotion(
        fps=ARCTIC_FPS,
        source="arctic",
        sequence_id=f"{mano_path.parent.name}/{seq_name}",
        frame_range=(start, end),
        hands=hands,
        objects=objects,
        articulations={(0, 1): angle.copy()},
        world_offset=offset,
        meta={
            "file": str(mano_path),
            "object_file": str(obj_path),
            "subject": mano_path.parent.name,
            "object": obj_name,
            "ground": ground,
            "hand_pose": "full axis-angle relative to hands_mean (flat_hand_mean=False), betas",
            "left_shapedirs_fix": bool(fix_left),
        },
    )
    check_motion(motion, mano_path, force=force)
    return motion


def check_object_units(path: Path, transl_file: np.ndarray, wrists: list[np.ndarray], *, force: bool = False) -> None:
    """Refuse (unless ``force``) an object translation (T, 3, file units) that fits the hands better read as metres.

    ``wrists``: (T, 3) wrist positions in ARCTIC's frame (m), one per hand.

    ARCTIC stores the object translation in millimetres. Read both ways, the object's median distance to
    the nearest hand wrist (m) is smaller in the right unit; a file already in metres (a converted copy)
    otherwise leaves the object a few millimetres from the origin, away from the hands, and gives 0 % contact.
    """
    if not wrists:
        return
    W = np.stack(wrists)  # (H, T, 3)

    def gap(t: np.ndarray) -> float:
        return float(np.median(np.linalg.norm(W - t[None], axis=-1).min(axis=0)))

    as_mm, as_m = gap(transl_file * 1e-3), gap(transl_file)
    if as_m < as_mm:
        implausible(
            path,
            "object translation",
            f"looks like metres (the object is {as_m:.3g} m from the nearest hand read as "
            f"metres, {as_mm:.3g} m read as millimetres)",
            "millimetres, as ARCTIC stores it",
            force,
        )


def _mano_location(mano: str | Path | None, seq_path: Path) -> Path:
    if mano is not None:
        return Path(mano)
    found = _search_up(seq_path.parent, "body_models/mano", levels=7) or _search_up(
        seq_path.parent, "data/body_models/mano", levels=7
    )
    if found is None:
        raise field_error(seq_path, "MANO model", "not found", "--mano DIR holding MANO_RIGHT.pkl / MANO_LEFT.pkl")
    return found


__all__ = ["ARCTIC_FPS", "ARTICULATION_AXIS", "check_object_units", "list_sequences", "read_arctic", "resolve_sequence"]
