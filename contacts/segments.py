"""Segment contacts from MANO vertices: which of the 15 finger segments touch each object, and where.

For every frame, hand and object (part): the hand's MANO vertices are moved into the object frame by the
object pose (``p_obj = R(q)^T (p_world - t)``, q xyzw); a vertex is in contact when its unsigned distance
to the object surface is <= the threshold (5 mm, exact: :class:`contrack.contacts.mesh_query.MeshQuery`).
Each vertex belongs to one finger segment (``human/vertex_segment``: the argmax of its MANO skinning
weights over the 15 finger joints, -1 = palm/wrist, which belongs to none; written by the MANO layer).
A segment is in contact when any of its vertices is, and its contact point is the mean of its contacting
vertices in the object frame, NaN where it has none. Articulated objects: one contact set per part
(every part is its own object track).

All frames of a hand-object pair go through one batched query (in chunks of frames), no per-frame loop.
Palm vertices are not queried at all (they cannot flag a segment).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from contrack.contacts.mesh_query import DEFAULT_MAX_EDGE, MeshQuery
from contrack.core.rotations import quat_to_matrix
from contrack.datasets.clip import DEFAULT_CONTACT_THRESHOLD, SEGMENT_NAMES, ContactSet, ContactTrack, ObjectTrack

FRAME_CHUNK_POINTS = 1 << 17
"""Points per batched query (bounds temporary memory; ~170 frames of 778 vertices)."""


def world_to_object(points: np.ndarray, translations: np.ndarray, orientations_xyzw: np.ndarray) -> np.ndarray:
    """Points (T, N, 3) in world -> object frame per frame: ``R(q_t)^T (p - t_t)``. Float64."""
    rot = quat_to_matrix(np.asarray(orientations_xyzw, dtype=np.float64))  # (T, 3, 3)
    rel = np.asarray(points, dtype=np.float64) - np.asarray(translations, dtype=np.float64)[:, None, :]
    return np.einsum("tni,tij->tnj", rel, rot)


def segment_membership(vertex_segment: np.ndarray, num_segments: int = len(SEGMENT_NAMES)) -> np.ndarray:
    """(V, S) float 0/1 matrix: vertex v belongs to segment s (rows of palm vertices, -1, are all 0)."""
    seg = np.asarray(vertex_segment).astype(np.int64).reshape(-1)
    if seg.size and (seg.min() < -1 or seg.max() >= num_segments):
        raise ValueError(f"vertex_segment: values in [{seg.min()}, {seg.max()}] (expected -1 .. {num_segments - 1})")
    m = np.zeros((len(seg), num_segments), dtype=np.float64)
    inside = seg >= 0
    m[np.flatnonzero(inside), seg[inside]] = 1.0
    return m


def vertex_contacts(query: MeshQuery, vertices_obj: np.ndarray, threshold: float) -> np.ndarray:
    """(T, V) bool: each vertex (object frame, (T, V, 3)) within ``threshold`` of the surface."""
    t, v = vertices_obj.shape[:2]
    flat = vertices_obj.reshape(-1, 3)
    out = np.empty(len(flat), dtype=bool)
    step = max(v, FRAME_CHUNK_POINTS // max(v, 1) * v)  # whole frames per chunk
    for i0 in range(0, len(flat), step):
        out[i0 : i0 + step] = query.contact(flat[i0 : i0 + step], threshold)
    return out.reshape(t, v)


def aggregate_segments(
    in_contact: np.ndarray, vertices_obj: np.ndarray, membership: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Vertex contacts (T, V) and positions (T, V, 3) -> segment flags (T, S) uint8 and points (T, S, 3) f32.

    Point = mean of the segment's contacting vertices; NaN where the segment has none.
    """
    c = in_contact.astype(np.float64)
    count = c @ membership  # (T, S)
    total = np.einsum("tv,tvk,vs->tsk", c, vertices_obj, membership, optimize=True)
    flags = count > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        points = total / count[..., None]
    points[~flags] = np.nan
    return flags.astype(np.uint8), points.astype(np.float32)


def segment_contacts(
    hand_vertices: Sequence[np.ndarray],
    vertex_segment: np.ndarray,
    objects: Sequence[ObjectTrack],
    threshold: float = DEFAULT_CONTACT_THRESHOLD,
    queries: Sequence[MeshQuery] | None = None,
    max_edge: float = DEFAULT_MAX_EDGE,
) -> ContactSet:
    """Segment contacts of every hand with every object (part).

    Args:
        hand_vertices: per hand (file order), MANO vertices in world, (T, V, 3).
        vertex_segment: (V,) segment index into ``SEGMENT_NAMES`` per vertex, -1 = palm (no segment).
        objects: the object tracks (pose per frame, mesh in the object frame).
        threshold: contact distance (m).
        queries: prebuilt :class:`MeshQuery` per object (built here when omitted).
        max_edge: subdivision edge length for queries built here (m).

    Returns:
        ``ContactSet(names=SEGMENT_NAMES, per_object=[ContactTrack((T, H, 15) uint8, (T, H, 15, 3) f32)])``.
    """
    if threshold <= 0 or not np.isfinite(threshold):
        raise ValueError(f"threshold {threshold!r} (expected a positive distance in m)")
    membership = segment_membership(vertex_segment)
    finger = np.flatnonzero(membership.any(axis=1))  # palm vertices can never flag a segment: not queried
    membership = membership[finger]
    if queries is None:
        queries = [MeshQuery(o.vertices, o.faces, max_edge=max_edge) for o in objects]
    tracks = []
    for obj, query in zip(objects, queries, strict=True):
        flags, points = [], []
        for verts in hand_vertices:
            verts = np.asarray(verts)
            if verts.ndim != 3 or verts.shape[1] != len(vertex_segment) or verts.shape[2] != 3:
                raise ValueError(f"hand vertices: shape {verts.shape} (expected (T, {len(vertex_segment)}, 3))")
            local = world_to_object(verts[:, finger], obj.translations, obj.orientations_xyzw)
            f, p = aggregate_segments(vertex_contacts(query, local, threshold), local, membership)
            flags.append(f)
            points.append(p)
        tracks.append(ContactTrack(np.stack(flags, axis=1), np.stack(points, axis=1)))
    log_paths = [o.log_path for o in objects]  # the release repeats the object's log path here
    return ContactSet(list(SEGMENT_NAMES), tracks, float(threshold), log_paths if any(log_paths) else [])
