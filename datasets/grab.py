"""GRAB sequences (``grab/sN/<object>_<intent>[_k].npz``) -> :class:`HumanMotion`.

Layout (after GRAB's ``unzip_grab.py``)::

    ROOT/grab/s1/cubesmall_pass_1.npz
    ROOT/tools/object_meshes/contact_meshes/<object>.ply, table.ply
    ROOT/tools/subject_meshes/{male,female}/s1_{l,r}hand.ply     # personal MANO templates (vtemp)

Each ``.npz`` entry is a 0-d object array (a pickle, read by :mod:`contrack.core.safe_pickle`): ``framerate``
(120), ``n_frames``, ``n_comps``, ``sbj_id``, ``obj_name``, ``motion_intent``, ``lhand`` / ``rhand``
``{'params': {global_orient, hand_pose (T, n_comps), transl, fullpose}, 'vtemp': <relative .ply>}``,
``object`` / ``table`` ``{'params': {global_orient, transl}, 'object_mesh' | 'table_mesh': <relative .ply>}``
and ``contact`` ``{'body', 'object'}``.

Conventions applied:

* Hands: MANO with the subject's ``vtemp``, zero betas, PCA pose with ``n_comps`` components and
  ``flat_hand_mean=True`` (as GRAB computes its own vertices).
* Objects: GRAB poses object vertices as row vectors, ``world = R^T v + t`` with ``R = Rodrigues(global_orient)``;
  the orientation returned is therefore ``R^T``.
* World frame: GRAB's shared z-up frame shifted in z so that the ground plane is z = 0. ``ground="object"``
  (default): the object's lowest vertex at the sequence's first frame is at z = 0 (GRAB objects start at
  rest on the table, so this is the table top, the same shift whatever frame range is selected, and the
  release clips' convention). ``ground="table"``: the top of the posed table mesh (first frame).
  ``ground="none"``: no shift. The shift is in ``HumanMotion.world_offset``; x and y are unchanged
  (placing the scene in front of the robot is the retargeter's job).
* Hands are listed left first, then right (the release's order).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from contrack.core.errors import UserError, field_error
from contrack.core.safe_pickle import load_npz, unwrap
from contrack.datasets.human_motion import (
    HandMotion,
    HumanMotion,
    ObjectMotion,
    check_array,
    check_finite,
    check_number,
    check_text,
    continuous_quats,
    hand_from_mano,
    select_frames,
)
from contrack.datasets.meshio import load_mesh
from contrack.datasets.plausibility import check_fps, check_motion
from contrack.human.mano import N_VERTICES, ManoModel, find_mano_file, fix_left_shapedirs, hand_pose_to_full, load_mano

GRAB_FPS = 120.0
Ground = Literal["object", "table", "none"]
_HAND_KEYS = {"left": "lhand", "right": "rhand"}


def load_grab_npz(path: str | Path) -> dict[str, Any]:
    """All entries of a GRAB sequence file, 0-d object arrays unwrapped.

    The object arrays are unpickled by :mod:`contrack.core.safe_pickle` (numpy data only; a file naming any
    other global is refused before any of it runs).
    """
    return {k: unwrap(v) for k, v in load_npz(path, expected="a GRAB sequence .npz").items()}


def _available(grab_dir: Path, limit: int = 6) -> str:
    names = sorted(str(p.relative_to(grab_dir).with_suffix("")) for p in grab_dir.glob("s*/*.npz"))
    if not names:
        return "no sequences there"
    more = f", ... ({len(names)} in all)" if len(names) > limit else ""
    return "one of " + ", ".join(names[:limit]) + more


def list_sequences(root: str | Path) -> list[str]:
    """The sequence ids under a GRAB root (``ROOT/s*/*.npz`` or ``ROOT/grab/s*/*.npz``): ``s1/cubesmall_pass_1``."""
    r = Path(root)
    grab_dir = r / "grab" if (r / "grab").is_dir() else r
    return sorted(str(p.relative_to(grab_dir).with_suffix("")) for p in grab_dir.glob("s*/*.npz"))


def resolve_sequence(sequence: str | Path, root: str | Path | None) -> tuple[Path, Path]:
    """(sequence file, GRAB root holding ``tools/``) for a path or an id like ``s1/cubesmall_pass_1``."""
    seq = Path(sequence)
    candidates = [seq, seq.with_suffix(".npz")] if seq.suffix != ".npz" else [seq]
    if root is not None:
        r = Path(root)
        for base in (r, r / "grab"):
            candidates += [base / seq, base / seq.with_suffix(".npz")]
    found = next((c for c in candidates if c.is_file()), None)
    if found is None:
        if root is None:
            raise field_error(
                seq, "sequence", "file not found", "a GRAB .npz path, or an id like s1/<name> with --root"
            )
        r = Path(root)
        grab_dir = r / "grab" if (r / "grab").is_dir() else r
        raise field_error(r, "sequence", f"'{sequence}' not found", _available(grab_dir))
    found = found.resolve()
    roots = ([Path(root).resolve(), Path(root).resolve().parent] if root is not None else []) + list(found.parents[:3])
    data_root = next((p for p in roots if (p / "tools").is_dir()), found.parents[min(2, len(found.parents) - 1)])
    return found, data_root


def _find_models(mano: str | Path | None, data_root: Path, path: Path) -> Path:
    if mano is not None:
        return Path(mano)
    for cand in (data_root / "mano", data_root / "models" / "mano", data_root / "models", data_root.parent / "mano"):
        if (cand / "MANO_RIGHT.pkl").is_file() or (cand / "MANO_LEFT.pkl").is_file():
            return cand
    raise field_error(path, "MANO model", "not found", "--mano DIR holding MANO_RIGHT.pkl / MANO_LEFT.pkl")


def _params(block: Any, path: Path, key: str) -> dict[str, Any]:
    if not isinstance(block, dict) or not isinstance(block.get("params"), dict):
        raise field_error(path, f"{key}.params", "missing", "a dict of arrays")
    return block["params"]


def _param(params: dict[str, Any], name: str, width: int | None, T: int, path: Path, key: str) -> np.ndarray:
    if name not in params:
        raise field_error(path, f"{key}.params.{name}", "missing", f"(T, {width if width else 'n'}) array")
    text = f"({T}, {width if width is not None else 'n'})"
    return check_array(params[name], (T, width), path, f"{key}.params.{name}", shape_text=text)


def _ndim(value: Any) -> int:
    """``np.ndim`` of a value from the file, -1 when it is not array-like (ragged lists, odd objects)."""
    try:
        return int(np.ndim(value))
    except (TypeError, ValueError):
        return -1


def _count(value: Any, path: Path, field: str) -> int:
    """An integer count stored in the file (a Python or numpy integer, or an integral float)."""
    return int(check_number(value, path, field, "an integer count", integer=True))


def _relative_file(rel: Any, data_root: Path, seq_path: Path, path: Path, field: str) -> Path:
    if not isinstance(rel, (str, Path)):
        raise field_error(path, field, f"not a path ({type(rel).__name__})", "a path relative to the GRAB root")
    rel = Path(rel)
    for base in (data_root, data_root / "grab", seq_path.parent, seq_path.parents[1]):
        if (base / rel).is_file():
            return base / rel
    raise field_error(path, field, f"file {rel} not found under {data_root}", "the GRAB tools/ folder beside grab/")


def read_grab(
    sequence: str | Path,
    *,
    root: str | Path | None = None,
    mano: str | Path | None = None,
    frames: tuple[int, int | None] | None = None,
    ground: Ground = "object",
    with_vertices: bool = True,
    fix_left: bool = False,
    models: dict[str, ManoModel] | None = None,
    force: bool = False,
) -> HumanMotion:
    """Read one GRAB sequence.

    Args:
        sequence: the ``.npz`` path, or an id like ``"s1/cubesmall_pass_1"`` under ``root``.
        root: GRAB root (the folder with ``grab/`` and ``tools/``), or its ``grab/`` folder.
        mano: MANO model folder or file location (default: ``ROOT/mano`` or ``ROOT/models/mano``).
        frames: raw frame range ``[start, end)``; None = the whole sequence.
        ground: z shift (``"object"``, ``"table"`` or ``"none"``), see the module doc.
        with_vertices: also compute MANO vertices (T, 778, 3).
        fix_left: apply the left-hand shapedirs fix (irrelevant for GRAB, which uses templates).
        models: already loaded models by side (skips loading).
        force: accept implausible data (:mod:`contrack.datasets.plausibility`: frame rate outside
            (1, 1000] Hz, hands / objects metres away, a mesh in millimetres).

    Raises:
        UserError: unknown sequence, missing MANO / mesh file, wrong shapes, bad frame range, NaN poses,
            a frame rate that is not a positive number, implausible data (unless ``force``).
    """
    seq_path, data_root = resolve_sequence(sequence, root)
    data = load_grab_npz(seq_path)
    path = seq_path
    if "object" not in data:
        raise field_error(path, "object", "missing", "GRAB's object entry {'params', 'object_mesh'}")
    obj_params = _params(data["object"], path, "object")
    if "transl" not in obj_params:
        raise field_error(path, "object.params.transl", "missing", "(T, 3) array")
    T_file = int(np.shape(obj_params["transl"])[0]) if _ndim(obj_params["transl"]) == 2 else -1
    T_total = _count(data["n_frames"], path, "n_frames") if "n_frames" in data else T_file
    if T_total <= 0:
        raise field_error(path, "n_frames", f"{T_total}", "a positive frame count")
    if T_file > 0 and T_total != T_file:
        raise field_error(path, "n_frames", f"{T_total}", f"the {T_file} frames of object.params.transl")
    start, end = select_frames(T_total, frames, path)
    sl = slice(start, end)
    fps = check_fps(data.get("framerate", GRAB_FPS), path, "framerate", force=force)

    # Object pose: world = R^T v + t.
    o_go = _param(obj_params, "global_orient", 3, T_total, path, "object")
    o_tr = _param(obj_params, "transl", 3, T_total, path, "object")
    check_finite(o_go[sl], path, "object.params.global_orient", start)
    check_finite(o_tr[sl], path, "object.params.transl", start)
    obj_name = check_text(data.get("obj_name", "object"), path, "obj_name")
    obj_v, obj_f = load_mesh(
        _relative_file(data["object"].get("object_mesh"), data_root, seq_path, path, "object.object_mesh"),
        field="object.object_mesh",
    )
    obj_rot = Rotation.from_rotvec(o_go[sl]).inv()
    obj_q = continuous_quats(obj_rot.as_quat())

    if ground == "object":
        check_finite(np.r_[o_go[0], o_tr[0]], path, "object.params (frame 0)")
        z0 = float((Rotation.from_rotvec(o_go[0]).inv().apply(obj_v) + o_tr[0])[:, 2].min())
    elif ground == "table":
        if not isinstance(data.get("table"), dict):
            raise field_error(path, "table", "missing", "GRAB's table entry (needed for ground='table')")
        t_params = _params(data["table"], path, "table")
        t_go = _param(t_params, "global_orient", 3, T_total, path, "table")
        t_tr = _param(t_params, "transl", 3, T_total, path, "table")
        tv, _ = load_mesh(
            _relative_file(data["table"].get("table_mesh"), data_root, seq_path, path, "table.table_mesh"),
            field="table.table_mesh",
        )
        z0 = float((Rotation.from_rotvec(t_go[0]).inv().apply(tv) + t_tr[0])[:, 2].max())
    elif ground == "none":
        z0 = 0.0
    else:
        raise UserError(f"ground: '{ground}' (expected object, table or none)")
    offset = np.array([0.0, 0.0, -z0])

    hands: list[HandMotion] = []
    mano_dir: Path | None = None
    for side in ("left", "right"):
        key = _HAND_KEYS[side]
        if key not in data:
            continue
        block = data[key]
        p = _params(block, path, key)
        n_comps = int(np.shape(p["hand_pose"])[1]) if _ndim(p.get("hand_pose")) == 2 else 0
        if "n_comps" in data and n_comps != (file_comps := _count(data["n_comps"], path, "n_comps")):
            raise field_error(path, f"{key}.params.hand_pose", f"{n_comps} components", f"(T, n_comps={file_comps})")
        if not 0 < n_comps <= 45:
            raise field_error(
                path,
                f"{key}.params.hand_pose",
                f"shape {np.shape(p['hand_pose']) if 'hand_pose' in p else ()}",
                "(T, n_comps) with 1 <= n_comps <= 45",
            )
        go = _param(p, "global_orient", 3, T_total, path, key)[sl]
        hp = _param(p, "hand_pose", n_comps, T_total, path, key)[sl]
        tr = _param(p, "transl", 3, T_total, path, key)[sl]
        for name, arr in (("global_orient", go), ("hand_pose", hp), ("transl", tr)):
            check_finite(arr, path, f"{key}.params.{name}", start)
        vt_path = _relative_file(block.get("vtemp"), data_root, seq_path, path, f"{key}.vtemp")
        vtemp, _ = load_mesh(vt_path, field=f"{key}.vtemp", expected="the subject's MANO hand template (778 vertices)")
        if vtemp.shape != (N_VERTICES, 3):
            raise field_error(vt_path, f"{key}.vtemp", f"{len(vtemp)} vertices", f"{N_VERTICES} (a MANO template)")
        if models is not None and side in models:
            model = models[side]
        else:
            mano_dir = mano_dir or _find_models(mano, data_root, path)
            model = load_mano(find_mano_file(mano_dir, side), side)
            if fix_left and side == "left":
                model = fix_left_shapedirs(model)
        full = hand_pose_to_full(model, hp, flat_hand_mean=True, use_pca=True)
        hands.append(
            hand_from_mano(
                side,
                model,
                global_orient=go,
                fullpose=full,
                transl=tr + offset,
                shape={"v_template": vtemp},
                raw_pose={"hand_pose": hp, "flat_hand_mean": np.array(True), "n_comps": np.array(n_comps)},
                with_vertices=with_vertices,
            )
        )
    if not hands:
        raise field_error(path, "rhand", "missing (no lhand either)", "at least one hand entry")

    obj = ObjectMotion(obj_name, obj_v, obj_f, o_tr[sl] + offset, obj_q)
    meta: dict[str, Any] = {
        "file": str(seq_path),
        "subject": check_text(data.get("sbj_id", ""), path, "sbj_id"),
        "object": obj_name,
        "intent": check_text(data.get("motion_intent", ""), path, "motion_intent"),
        "ground": ground,
        "hand_pose": f"PCA {n_comps} components, flat_hand_mean=True, subject vtemp",
        "object_rotation": "world = R^T v + t (GRAB row-vector convention), converted",
    }
    contact = data.get("contact")
    if isinstance(contact, dict) and _ndim(contact.get("object")) == 2 and np.shape(contact["object"])[0] == T_total:
        meta["contact_object_labels"] = np.asarray(contact["object"])[sl]
    motion = HumanMotion(
        fps=fps,
        source="grab",
        sequence_id=f"{seq_path.parent.name}/{seq_path.stem}",
        frame_range=(start, end),
        hands=hands,
        objects=[obj],
        world_offset=offset,
        meta=meta,
    )
    check_motion(motion, path, force=force)
    return motion


__all__ = ["GRAB_FPS", "list_sequences", "load_grab_npz", "read_grab", "resolve_sequence"]
