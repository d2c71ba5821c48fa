"""Write the synthetic ARCTIC-layout dataset (``contrack synth arctic --out DIR``).

Files (the real ARCTIC layout, read by :func:`contrack.datasets.arctic.read_arctic`)::

    DIR/data/arctic_data/data/raw_seqs/s01/box_use_01.mano.npy    # per hand: rot, pose, trans, shape, fitting_err
    DIR/data/arctic_data/data/raw_seqs/s01/box_use_01.object.npy  # (T, 7): angle, axis-angle, translation (mm)
    DIR/data/arctic_data/data/meta/object_vtemplates/box/{top,bottom,mesh}.obj, parts.json   # mm
    DIR/data/body_models/mano/MANO_{RIGHT,LEFT}.pkl
    DIR/synthetic_truth.json, synthetic_truth.npz

The box's canonical frame has its origin on the hinge and the hinge along canonical z, so ARCTIC's
articulation (the top rotated about ``(0, 0, -1)`` by the angle) opens the lid. Hand poses are stored
relative to ``hands_mean`` (``flat_hand_mean=False``) with betas, the left model without the shapedirs
fix, as ARCTIC does. The box stands on the ground plane z = 0 of this synthetic world.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from contrack.core import safe_pickle
from contrack.core.atomic import atomic_directory
from contrack.datasets.meshio import save_mesh
from contrack.datasets.synth_common import CONTACT_THRESHOLD
from contrack.datasets.synth_scenes import B_TO_CANONICAL, hand_state, measure_truth, scene_lid
from contrack.human.synthetic_mano import write_mano_model


def build_arctic(folder: Path, seed: int = 0) -> dict:
    """Write the dataset into ``folder`` (not atomically; see :func:`write_arctic`); returns the truth."""
    write_mano_model(folder / "data/body_models/mano")
    scene = scene_lid(seed)
    if scene.articulation is None:
        raise ValueError(f"scene {scene.name}: an ARCTIC scene needs its hinge angle track")
    angle = scene.articulation
    states = {side: hand_state(sh) for side, sh in scene.hands.items()}
    subject, seq = scene.name.split("/")
    obj = seq.split("_")[0]
    raw = folder / "data/arctic_data/data/raw_seqs" / subject
    meta = folder / "data/arctic_data/data/meta/object_vtemplates" / obj
    raw.mkdir(parents=True, exist_ok=True)

    hands = {}
    for side, sh in scene.hands.items():
        st = states[side]
        hands[side] = {
            "rot": st.global_orient,
            "pose": st.fullpose - sh.hand.model.hands_mean,  # ARCTIC: relative to the mean pose
            "trans": st.transl,
            "shape": sh.hand.betas,
            "fitting_err": np.zeros(scene.n_frames),
        }
    # ARCTIC stores its MANO parameters as a pickled object array: written through safe_pickle, which checks
    # the pickle names only what its restricted reader resolves
    safe_pickle.save_npy(raw / f"{seq}.mano.npy", np.array(hands, dtype=object))

    bottom, top = scene.parts
    # Part frames are the box frame B; ARCTIC's canonical frame is B rotated: world = R_B R_BC c + t.
    R_world = bottom.R * B_TO_CANONICAL.inv()
    obj_arr = np.concatenate([angle[:, None], R_world.as_rotvec(), bottom.p * 1000.0], axis=1)
    np.save(raw / f"{seq}.object.npy", obj_arr)

    meta.mkdir(parents=True, exist_ok=True)
    canon = {p.name: B_TO_CANONICAL.apply(p.vertices) * 1000.0 for p in scene.parts}
    save_mesh(meta / "bottom.obj", canon[bottom.name], bottom.faces)
    save_mesh(meta / "top.obj", canon[top.name], top.faces)
    save_mesh(
        meta / "mesh.obj",
        np.vstack([canon[top.name], canon[bottom.name]]),
        np.vstack([top.faces, bottom.faces + len(top.vertices)]),
    )
    # ARCTIC's code takes parts.json == 0 as the articulated top (its doc says 1): we follow the code.
    (meta / "parts.json").write_text(json.dumps([0] * len(top.vertices) + [1] * len(bottom.vertices)))

    summary, arrays = measure_truth(scene, states)
    summary["sequence"] = f"data/arctic_data/data/raw_seqs/{scene.name}.mano.npy"
    summary["objects_order"] = "0 = bottom, 1 = top (as the reader and the release clips list them)"
    summary["articulation_max_rad"] = float(angle.max())
    truth = {
        "format": "contrack-synthetic-truth",
        "version": 1,
        "layout": "arctic",
        "seed": seed,
        "contact_threshold_m": CONTACT_THRESHOLD,
        "world": "z up, ground plane z = 0 (the box stands on it)",
        "sequences": {scene.name: summary},
    }
    (folder / "synthetic_truth.json").write_text(json.dumps(truth, indent=1))
    np.savez_compressed(folder / "synthetic_truth.npz", allow_pickle=False, **arrays)
    (folder / "README.txt").write_text(
        "Synthetic ARCTIC-layout data made by `contrack synth arctic` (procedural hand model, not ARCTIC data).\n"
        "Read with contrack.datasets.arctic.read_arctic('s01/box_use_01', root=THIS_FOLDER).\n"
    )
    return truth


def write_arctic(out: str | Path, seed: int = 0, *, replace: bool = False) -> dict:
    """Write the synthetic ARCTIC dataset atomically into ``out``; returns the truth summary."""
    with atomic_directory(out, replace=replace) as tmp:
        return build_arctic(tmp, seed)


__all__ = ["build_arctic", "write_arctic"]
