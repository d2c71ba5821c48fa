"""Synthetic stand-ins for the licensed MANO model and the GRAB / ARCTIC datasets: the public entry points.

* :func:`write_mano_model` - ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` of the generated hand model
  (:mod:`contrack.human.synthetic_mano`).
* :func:`write_grab` - a GRAB-layout folder: ``s1/cubesmall_pass_1`` (bimanual hand-over) and
  ``s1/cubesmall_inspect_1`` (in-hand rotation), 360 frames at 120 fps each (:mod:`~contrack.datasets.synth_grab`).
* :func:`write_arctic` - an ARCTIC-layout folder: ``s01/box_use_01`` (a hand opens a hinged lid), 120 frames
  at 30 fps (:mod:`~contrack.datasets.synth_arctic`).
* :func:`read_truth` - the generator's contact truth (``synthetic_truth.json`` + ``.npz``) of such a folder.

Truth format (``synthetic_truth.json``)::

    {"format": "contrack-synthetic-truth", "version": 1, "layout": "grab" | "arctic", "seed": 0,
     "contact_threshold_m": 0.005,
     "sequences": {"s1/cubesmall_pass_1": {
         "sequence": "grab/s1/cubesmall_pass_1.npz",     # relative to the json
         "frames": 360, "fps": 120.0, "objects": ["cubesmall"], "segment_names": [...15],
         "hands": {"right": {
             "contact_frames": [67, 68, ...],            # frames with any finger segment within 5 mm
             "contact_intervals": [[67, 203]],           # the same as [start, end) runs
             "segments": ["index_middle", ...],          # segments that touch (others stay > 6 mm away)
             "segment_intervals": {"index_distal": [[68, 203]], ...},
             "designed_grasps": [{"frames": [70, 200], "part": 0, "segments": [...]}],  # pads placed on the surface
             "objects": {"0": {... the same keys per object part ...}}}}}}}

Distances are measured from the MANO vertices to the exact (analytic) object shapes; the ``.npz`` holds
``<sequence>/<side>/object_<i>/segment_min_distance`` (T, 15) signed minimum distances (m).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from contrack.core.errors import field_error
from contrack.datasets.synth_arctic import write_arctic
from contrack.datasets.synth_grab import SCENES as GRAB_SCENES
from contrack.datasets.synth_grab import write_grab
from contrack.human.synthetic_mano import synthetic_mano, write_mano_model

TRUTH_JSON = "synthetic_truth.json"
TRUTH_NPZ = "synthetic_truth.npz"


def read_truth(folder: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """(summary, per-frame arrays) of a folder written by :func:`write_grab` / :func:`write_arctic`."""
    folder = Path(folder)
    path = folder / TRUTH_JSON
    if not path.is_file():
        raise field_error(path, "file", "not found", "a folder written by `contrack synth grab|arctic`")
    summary = json.loads(path.read_text())
    arrays: dict[str, np.ndarray] = {}
    if (folder / TRUTH_NPZ).is_file():
        with np.load(folder / TRUTH_NPZ) as z:
            arrays = {k: z[k] for k in z.files}
    return summary, arrays


__all__ = [
    "GRAB_SCENES",
    "TRUTH_JSON",
    "TRUTH_NPZ",
    "read_truth",
    "synthetic_mano",
    "write_arctic",
    "write_grab",
    "write_mano_model",
]
