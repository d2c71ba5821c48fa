"""Per-clip benchmark statistics: the columns of the paper's Table 1, computed from the files.

Definitions (the paper's are one line each; these are ours, exact):

* ``dataset``: the source dataset: ``meta.source_dataset`` when present, else the file-name prefix
  before the first ``-`` (``grab``, ``arctic``, ``dexterhand``), else ``unknown``.
* ``clip``: the file name without ``.h5``.
* ``duration_s``: ``T / fps`` with T raw frames and the raw frame rate ``max(fps)``.
* ``hands``: ``bimanual`` for two hands, ``single-hand`` for one.
* ``articulated``: the file has at least one ``articulation_<i>_<j>`` hinge.
* ``max_disp_m``: for each object, take the centre of its mesh's axis-aligned bounding box (in the object
  frame) and follow it through the clip in world coordinates; the displacement is the diagonal of the
  axis-aligned box that encloses that path (the "AABB diagonal" of the motion). The column is the
  maximum over objects. Using the mesh-box centre rather than the frame origin makes the number
  independent of where the mesh's origin is (ARCTIC parts share an off-centre canonical origin).
* ``end2end_rot_rad``: for each object, the rotation angle between its orientation at the first and
  the last frame, ``2 acos |<q_0, q_{T-1}>|``; the maximum over objects.
* ``contact_occ``: fraction of raw frames in which any hand touches any object in any finger segment
  (``contacts/<i>/is_contact``); ``None`` when the clip has no contacts yet.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from contrack.core.rotations import quat_angle, quat_to_matrix
from contrack.datasets.clip import Clip

KNOWN_DATASETS = ("grab", "arctic", "dexterhand")


@dataclass(frozen=True)
class ClipStats:
    clip: str
    dataset: str
    duration_s: float
    hands: str
    articulated: bool
    max_disp_m: float
    end2end_rot_rad: float
    contact_occ: float | None

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def dataset_of(clip: Clip) -> str:
    if clip.meta is not None and clip.meta.source_dataset:
        return clip.meta.source_dataset
    prefix = clip.name.split("-", 1)[0].lower()
    return prefix if prefix in KNOWN_DATASETS else "unknown"


def object_path_diagonal(translations: np.ndarray, orientations_xyzw: np.ndarray, vertices: np.ndarray) -> float:
    """Diagonal (m) of the box enclosing the world path of the mesh's bounding-box centre."""
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0)).astype(np.float64)
    rot = quat_to_matrix(orientations_xyzw.astype(np.float64))
    path = translations.astype(np.float64) + rot @ centre
    return float(np.linalg.norm(path.max(axis=0) - path.min(axis=0)))


def clip_stats(clip: Clip) -> ClipStats:
    """The Table-1 row of one clip."""
    disp = max(object_path_diagonal(o.translations, o.orientations_xyzw, o.vertices) for o in clip.objects)
    rot = max(
        float(quat_angle(o.orientations_xyzw[0].astype(np.float64), o.orientations_xyzw[-1].astype(np.float64)))
        for o in clip.objects
    )
    occ = float(clip.contacts.any_contact().mean()) if clip.contacts is not None and clip.contacts.per_object else None
    return ClipStats(
        clip=clip.name,
        dataset=dataset_of(clip),
        duration_s=float(clip.duration_s),
        hands="bimanual" if clip.num_hands == 2 else "single-hand",
        articulated=clip.is_articulated,
        max_disp_m=disp,
        end2end_rot_rad=rot,
        contact_occ=occ,
    )


def format_stats_table(rows: list[ClipStats]) -> str:
    """A fixed-width text table with the paper's column order."""
    header = ("dataset", "clip", "time (s)", "hand", "articulated", "max disp (m)", "end2end rot (rad)", "contact occ.")
    body = [
        (
            r.dataset,
            r.clip,
            f"{r.duration_s:.2f}",
            r.hands,
            str(r.articulated),
            f"{r.max_disp_m:.3f}",
            f"{r.end2end_rot_rad:.3f}",
            "n/a" if r.contact_occ is None else f"{r.contact_occ:.3f}",
        )
        for r in rows
    ]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths)), "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths)) for b in body]
    return "\n".join(lines)
