"""Write the synthetic GRAB-layout dataset (``contrack synth grab --out DIR``).

Files (the real GRAB layout, read by :func:`contrack.datasets.grab.read_grab`)::

    DIR/grab/s1/cubesmall_pass_1.npz        # bimanual hand-over (360 frames, 120 fps)
    DIR/grab/s1/cubesmall_inspect_1.npz     # single-hand in-hand rotation (360 frames)
    DIR/tools/object_meshes/contact_meshes/{cubesmall,table}.ply
    DIR/tools/subject_meshes/male/s1_{r,l}hand.ply, s1_{r,l}hand_betas.npy
    DIR/mano/MANO_{RIGHT,LEFT}.pkl          # the generated hand model
    DIR/synthetic_truth.json, synthetic_truth.npz

Sequences hold everything GRAB's do: hands as MANO PCA-24 poses (``flat_hand_mean=True``) on the
subject templates, the object pose with GRAB's transposed rotation (``world = R^T v + t``), the table,
per-object-vertex contact labels (GRAB part ids, 5 mm to the nearest hand vertex) and zero body
parameters (no body model is generated). The table top is at z = 0.76 m; readers shift it to z = 0.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from contrack.core import safe_pickle
from contrack.core.atomic import atomic_directory
from contrack.datasets.meshio import save_mesh
from contrack.datasets.synth_common import CONTACT_THRESHOLD, Box
from contrack.datasets.synth_scenes import (
    GRAB_TABLE_Z,
    HandState,
    Scene,
    hand_state,
    measure_truth,
    scene_handover,
    scene_inhand,
)
from contrack.human.segments import grab_labels
from contrack.human.synthetic_mano import write_mano_model

SCENES = {"handover": scene_handover, "inhand": scene_inhand}
N_COMPS = 24
_TABLE = Box((0.6, 0.4, 0.02), (0.0, 0.0, -0.02))  # top face at the table frame's z = 0


def _obj(value: object) -> np.ndarray:
    return np.array(value, dtype=object)


def _object_labels(scene: Scene, states: dict[str, HandState]) -> np.ndarray:
    """(T, V_obj) GRAB contact labels: the part id of the nearest hand vertex within 5 mm, else 0."""
    part = scene.parts[0]
    T, V = scene.n_frames, len(part.vertices)
    labels = np.zeros((T, V), dtype=np.int8)
    best = np.full((T, V), np.inf)
    for side, sh in scene.hands.items():
        ids = grab_labels(sh.hand.model, side)
        verts = states[side].vertices
        local = np.einsum("tba,tvb->tva", part.R.as_matrix(), verts - part.p[:, None])
        near = np.flatnonzero(np.abs(local).max(axis=(1, 2)) < 0.2)  # frames with the hand near the object
        for t in near:
            d, k = cKDTree(local[t]).query(part.vertices, distance_upper_bound=CONTACT_THRESHOLD)
            hit = np.isfinite(d) & (d < best[t])
            labels[t, hit] = ids[k[hit]]
            best[t, hit] = d[hit]
    return labels


def _sequence_npz(
    scene: Scene,
    states: dict[str, HandState],
    subject: str = "s1",
    gender: str = "male",
    labels: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    T = scene.n_frames
    part = scene.parts[0]
    obj_name = part.name
    out: dict[str, np.ndarray] = {
        "gender": np.array(gender),
        "sbj_id": np.array(subject),
        "obj_name": np.array(obj_name),
        "motion_intent": np.array(scene.info.get("intent", "")),
        "framerate": np.array(scene.fps),
        "n_frames": np.array(T),
        "n_comps": np.array(N_COMPS),
    }
    zeros = {"transl": np.zeros((T, 3)), "global_orient": np.zeros((T, 3)), "body_pose": np.zeros((T, 63))}
    body = {**zeros, **{k: np.zeros((T, 3)) for k in ("jaw_pose", "leye_pose", "reye_pose")}}
    for side, key in (("left", "lhand"), ("right", "rhand")):
        sh, st = scene.hands[side], states[side]
        comps = sh.hand.model.hands_components[:N_COMPS]
        coeffs = st.fullpose @ comps.T
        if np.abs(coeffs @ comps - st.fullpose).max() > 1e-9:
            raise RuntimeError("synthetic hand pose outside the 24-component PCA span")
        out[key] = _obj(
            {
                "params": {
                    "global_orient": st.global_orient,
                    "hand_pose": coeffs,
                    "transl": st.transl,
                    "fullpose": coeffs @ comps,
                },
                "vtemp": f"tools/subject_meshes/{gender}/{subject}_{key}.ply",
            }
        )
        body[f"{side}_hand_pose"] = coeffs
    body["fullpose"] = np.zeros((T, 165))
    body["expression"] = np.zeros((T, 10))
    out["body"] = _obj({"params": body, "vtemp": f"tools/subject_meshes/{gender}/{subject}.ply"})
    out["object"] = _obj(
        {
            "params": {"transl": part.p, "global_orient": part.R.inv().as_rotvec()},  # GRAB: world = R^T v + t
            "object_mesh": f"tools/object_meshes/contact_meshes/{obj_name}.ply",
        }
    )
    table_t = np.tile([0.55, 0.0, scene.support_z], (T, 1))
    out["table"] = _obj(
        {
            "params": {"transl": table_t, "global_orient": np.zeros((T, 3))},
            "table_mesh": "tools/object_meshes/contact_meshes/table.ply",
        }
    )
    labels = _object_labels(scene, states) if labels is None else labels
    out["contact"] = _obj({"body": np.zeros((T, 10475), dtype=np.int8), "object": labels})
    return out


def variant(scene: Scene, k: int, seed: int = 0) -> Scene:
    """Variant ``k`` of ``scene`` (0: the scene itself): the whole scene turned about the vertical through the
    table centre by up to 15 degrees and moved up to 3 cm on the table, renamed ``..._<k+1>``.

    A rigid motion of hands and objects together: the object-frame contacts (labels, truth distances) are
    the scene's, the world tracks differ.
    """
    if k == 0:
        return scene
    rng = np.random.default_rng([seed, k])
    turn = Rotation.from_euler("z", rng.uniform(-15.0, 15.0), degrees=True)
    centre = np.array([0.45, 0.0, 0.0])
    shift = np.array([*rng.uniform(-0.03, 0.03, 2), 0.0])

    def move(R: Rotation, p: np.ndarray) -> tuple[Rotation, np.ndarray]:
        return turn * R, turn.apply(p - centre) + centre + shift

    hands = {}
    for side, sh in scene.hands.items():
        R, p = move(sh.R, sh.p)
        hands[side] = dataclasses.replace(sh, R=R, p=p)
    parts = []
    for part in scene.parts:
        R, p = move(part.R, part.p)
        parts.append(dataclasses.replace(part, R=R, p=p))
    stem, _, _ = scene.name.rpartition("_")
    info = {**scene.info, "variant_of": scene.name, "variant_yaw_deg": float(turn.as_euler("xyz", degrees=True)[2])}
    return dataclasses.replace(scene, name=f"{stem}_{k + 1}", hands=hands, parts=parts, info=info)


def build_grab(
    folder: Path, seed: int = 0, scenes: Sequence[str] = ("handover", "inhand"), sequences: int | None = None
) -> dict:
    """Write the dataset into ``folder`` (not atomically; see :func:`write_grab`); returns the truth summary.

    ``sequences`` (default: one per scene): that many distinct sequences, the scenes in turn, each repeat a
    :func:`variant` (``cubesmall_pass_1``, ``cubesmall_inspect_1``, ``cubesmall_pass_2``, ...).
    """
    write_mano_model(folder / "mano")
    truth: dict = {
        "format": "contrack-synthetic-truth",
        "version": 1,
        "layout": "grab",
        "seed": seed,
        "contact_threshold_m": CONTACT_THRESHOLD,
        "world": f"GRAB world, z up, table top at z = {GRAB_TABLE_Z} m (readers shift it to 0)",
        "sequences": {},
    }
    arrays: dict[str, np.ndarray] = {}
    subject_written = False
    count = len(scenes) if sequences is None else sequences
    base: dict[str, tuple[Scene, np.ndarray, dict, dict[str, np.ndarray]]] = {}
    for i in range(count):
        key = scenes[i % len(scenes)]
        if key not in base:
            scene0 = SCENES[key](seed)
            states0 = {side: hand_state(sh) for side, sh in scene0.hands.items()}
            base[key] = (scene0, _object_labels(scene0, states0), *measure_truth(scene0, states0))
        scene0, labels, summary0, arrays0 = base[key]
        scene = variant(scene0, i // len(scenes), seed)
        states = {side: hand_state(sh) for side, sh in scene.hands.items()}
        if not subject_written:
            for side, hk in (("left", "lhand"), ("right", "rhand")):
                hand = scene.hands[side].hand
                if hand.betas is None:
                    raise ValueError(f"synthetic {side} hand without betas (a GRAB subject stores them)")
                save_mesh(folder / f"tools/subject_meshes/male/s1_{hk}.ply", hand.v_template, hand.model.faces)
                np.save(folder / f"tools/subject_meshes/male/s1_{hk}_betas.npy", hand.betas)
            save_mesh(folder / "tools/object_meshes/contact_meshes/table.ply", *_TABLE.mesh(0.2))
            subject_written = True
        part = scene.parts[0]
        save_mesh(folder / f"tools/object_meshes/contact_meshes/{part.name}.ply", part.vertices, part.faces)
        seq_file = folder / "grab" / f"{scene.name}.npz"
        seq_file.parent.mkdir(parents=True, exist_ok=True)
        npz = _sequence_npz(scene, states, labels=labels)
        # GRAB's .npz entries are pickled object arrays: written through safe_pickle (see synth_arctic)
        safe_pickle.save_npz(seq_file, **npz)
        summary = {**summary0, **scene.info}
        arr = {k.replace(scene0.name, scene.name, 1): v for k, v in arrays0.items()}
        summary["sequence"] = f"grab/{scene.name}.npz"
        summary["object_poses"] = "world = R v + t with R = the object's orientation; file stores R^T as GRAB does"
        truth["sequences"][scene.name] = summary
        arrays.update(arr)
    (folder / "synthetic_truth.json").write_text(json.dumps(truth, indent=1))
    np.savez_compressed(folder / "synthetic_truth.npz", allow_pickle=False, **arrays)
    (folder / "README.txt").write_text(
        "Synthetic GRAB-layout data made by `contrack synth grab` (procedural hand model, not GRAB data).\n"
        "Read with contrack.datasets.grab.read_grab('s1/cubesmall_pass_1', root=THIS_FOLDER).\n"
        "synthetic_truth.json: per sequence, hand and object, the contact frames and finger segments\n"
        "within 5 mm (measured on the exact shapes); synthetic_truth.npz: per-frame segment distances.\n"
    )
    return truth


def write_grab(
    out: str | Path,
    seed: int = 0,
    scenes: Sequence[str] = ("handover", "inhand"),
    *,
    replace: bool = False,
    sequences: int | None = None,
) -> dict:
    """Write the synthetic GRAB dataset atomically into ``out``; returns the truth summary."""
    with atomic_directory(out, replace=replace) as tmp:
        return build_grab(tmp, seed, scenes, sequences)


__all__ = ["SCENES", "build_grab", "variant", "write_grab"]
