"""The contacts stage on a whole clip: segment contacts (from MANO) and link-group targets.

* Clip with MANO vertices (``human/<h>/vertices`` for every hand, ``human/vertex_segment``): segment
  contacts are computed (:func:`contrack.contacts.segments.segment_contacts`, replacing any stored ones),
  then the link groups.
* Clip with stored segment contacts and no MANO (the release files): the stored segments are kept as they
  are and only the link groups are built from them.

Example:
    >>> clip, report = annotate_clip(read_clip("clip.h5"))        # doctest: +SKIP
    >>> write_clip(clip, "clip.h5"); print(report.format())        # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from contrack.contacts.link_groups import DEFAULT_EMBODIMENT, LINK_GROUPS, link_contacts
from contrack.contacts.mesh_query import DEFAULT_MAX_EDGE, MeshQuery
from contrack.contacts.segments import segment_contacts
from contrack.core.errors import UserError, field_error
from contrack.datasets.clip import DEFAULT_CONTACT_THRESHOLD, SEGMENT_NAMES, Clip, ContactSet

SOURCE_MANO = "mano"
SOURCE_STORED = "stored_segments"


@dataclass
class ContactsReport:
    """What the stage did, for the command's summary line."""

    source: str  # SOURCE_MANO or SOURCE_STORED
    num_frames: int
    hands: list[str]  # e.g. ["left", "right"]
    num_objects: int
    threshold: float | None
    seconds: float  # segment-contact computation time (0 for stored segments)
    segment_occupancy: list[float]  # per hand: fraction of frames with any segment contact on any object
    link_occupancy: list[float]  # per hand: the same for link groups
    notes: list[str] = field(default_factory=list)

    @property
    def pair_fps(self) -> float | None:
        """Frames per second per hand-object pair of the segment-contact computation."""
        if self.source != SOURCE_MANO or self.seconds <= 0:
            return None
        return self.num_frames * len(self.hands) * self.num_objects / self.seconds

    def format(self) -> str:
        occ = ", ".join(
            f"{h} {s:.1%} (links {l:.1%})" for h, s, l in zip(self.hands, self.segment_occupancy, self.link_occupancy)
        )
        head = (
            f"contacts: {self.source}, {self.num_frames} frames x {len(self.hands)} hand(s) "
            f"x {self.num_objects} object(s)"
        )
        lines = [head, f"  occupancy (frames with any contact): {occ}"]
        if self.pair_fps is not None:
            lines.append(
                f"  {self.pair_fps:.0f} frames/s per hand-object pair ({self.seconds:.2f} s, "
                f"threshold {self.threshold:.4g} m)"
            )
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def _where(clip: Clip) -> str:
    return str(clip.source_path) if clip.source_path is not None else clip.name


def hand_vertices(clip: Clip) -> list[np.ndarray] | None:
    """Per hand, the MANO vertices in world ``human/<h>/vertices`` (T, V, 3); None when no hand has them.

    Raises :class:`UserError` when only some hands have vertices or a shape is wrong.
    """
    keys = [f"{h}/vertices" for h in range(clip.num_hands)]
    present = [k in clip.human for k in keys]
    if not any(present):
        return None
    if not all(present):
        missing = [f"human/{k}" for k, p in zip(keys, present) if not p]
        raise field_error(_where(clip), missing[0], "missing", "MANO vertices (T, 778, 3) for every hand")
    out = []
    for k in keys:
        v = np.asarray(clip.human[k])
        if v.ndim != 3 or v.shape[0] != clip.num_frames or v.shape[2] != 3:
            raise field_error(_where(clip), f"human/{k}", f"shape {v.shape}", f"(T={clip.num_frames}, V, 3)")
        if not np.all(np.isfinite(v)):
            raise field_error(_where(clip), f"human/{k}", "non-finite values", "finite vertex positions (m)")
        out.append(v)
    return out


def _vertex_segment(clip: Clip, num_vertices: int) -> np.ndarray:
    if "vertex_segment" not in clip.human:
        expected = f"({num_vertices},) int8 segment index per MANO vertex, -1 = palm"
        raise field_error(_where(clip), "human/vertex_segment", "missing", expected)
    seg = np.asarray(clip.human["vertex_segment"])
    where = _where(clip)
    if seg.shape != (num_vertices,) or seg.dtype.kind not in "iu":
        raise field_error(
            where, "human/vertex_segment", f"shape {seg.shape} dtype {seg.dtype}", f"({num_vertices},) int"
        )
    if seg.min() < -1 or seg.max() >= len(SEGMENT_NAMES):
        raise field_error(
            where, "human/vertex_segment", f"values {seg.min()}..{seg.max()}", f"-1..{len(SEGMENT_NAMES) - 1}"
        )
    return seg


def _occupancy(contacts: ContactSet, num_hands: int) -> list[float]:
    if not contacts.per_object:
        return [0.0] * num_hands
    any_obj = np.logical_or.reduce([t.is_contact.any(axis=2) for t in contacts.per_object])  # (T, H)
    return [float(x) for x in any_obj.mean(axis=0)] if len(any_obj) else [0.0] * num_hands


def _embodiment(clip: Clip, embodiment: str | None) -> str:
    name = embodiment or (clip.meta.embodiment if clip.meta and clip.meta.embodiment else DEFAULT_EMBODIMENT)
    if name not in LINK_GROUPS:
        source = "--embodiment" if embodiment else f"{_where(clip)}: meta.embodiment"
        known = ", ".join(sorted(LINK_GROUPS))
        raise UserError(f"{source}: {name!r} has no link-group table (expected one of: {known})")
    return name


def annotate_clip(
    clip: Clip,
    threshold: float | None = None,
    embodiment: str | None = None,
    max_edge: float = DEFAULT_MAX_EDGE,
) -> tuple[Clip, ContactsReport]:
    """Run the contacts stage on ``clip``; returns the new clip (with a provenance record) and a report.

    Args:
        clip: the clip in memory.
        threshold: contact distance (m) for MANO vertices; default 5 mm. Ignored (with a note) when the
            segments come from the file.
        embodiment: link-group table; default the clip's ``meta.embodiment`` or ``xarm7_xhand``.
        max_edge: subdivision edge length of the accelerated query (m).
    """
    emb = _embodiment(clip, embodiment)
    if threshold is not None and (not np.isfinite(threshold) or threshold <= 0):
        raise UserError(f"--threshold: {threshold!r} (expected a positive distance in m, e.g. 0.005)")
    if not np.isfinite(max_edge) or max_edge <= 0:
        raise UserError(f"--max-edge: {max_edge!r} (expected a positive length in m)")
    verts = hand_vertices(clip)
    notes: list[str] = []
    seconds = 0.0
    thr: float | None
    if verts is not None:
        thr = DEFAULT_CONTACT_THRESHOLD if threshold is None else float(threshold)
        seg = _vertex_segment(clip, verts[0].shape[1])
        start = time.perf_counter()
        queries = [MeshQuery(o.vertices, o.faces, max_edge=max_edge) for o in clip.objects]
        segments = segment_contacts(verts, seg, clip.objects, thr, queries)
        seconds = time.perf_counter() - start
        if clip.contacts is not None:
            notes.append("stored segment contacts replaced by contacts computed from the MANO vertices")
        source = SOURCE_MANO
    elif clip.contacts is not None:
        segments = clip.contacts
        thr = segments.threshold
        if threshold is not None and thr is not None and abs(float(threshold) - thr) > 1e-9:
            notes.append(
                f"--threshold {threshold:g} ignored: no MANO vertices, using the stored segments ({thr:.4g} m)"
            )
        missing = [n for n in SEGMENT_NAMES if n not in segments.names]
        if missing:
            raise field_error(
                _where(clip), "contacts/segment_names", f"missing {missing}", "the 15 release segment names"
            )
        source = SOURCE_STORED
    else:
        raise field_error(
            _where(clip),
            "human/<h>/vertices",
            "missing, and no contacts/ group either",
            "MANO vertices per hand (run retarget) or stored segment contacts",
        )
    links = link_contacts(segments, emb)
    params = {"threshold": thr, "source": source, "embodiment": emb, "max_edge": max_edge}
    out = dataclasses.replace(clip, contacts=segments, link_contacts=links).with_stage("contacts", params)
    report = ContactsReport(
        source=source,
        num_frames=clip.num_frames,
        hands=list(clip.sides),
        num_objects=clip.num_objects,
        threshold=thr,
        seconds=seconds,
        segment_occupancy=_occupancy(segments, clip.num_hands),
        link_occupancy=_occupancy(links, clip.num_hands),
        notes=notes,
    )
    return out, report
