"""Contact targets of the object-aware IK: which robot link group touches which object where.

Two sources, one result (:class:`contrack.retarget.object_terms.ContactTargets`, points in the object
frame, projected onto the object surface):

* human data with MANO vertices: the contacts stage's 5 mm segment contacts
  (:func:`contrack.contacts.segments.segment_contacts`), aggregated to the link groups
  (:func:`contrack.contacts.link_groups.link_contacts`), computed here from the human vertices;
* an existing clip (``refine``): its ``link_contacts``, or the link groups aggregated from its segment
  ``contacts`` (the release files).

A link group's point is the mean of its segments' contacting vertices, which lies up to 5 mm off the
surface (either side); :func:`project_to_surface` moves it to the nearest surface point, so that a link
pulled to within ``contact_tolerance`` of it is within that distance of the object.
"""

from __future__ import annotations

from collections.abc import Sequence

import fcl
import numpy as np

from contrack.contacts.link_groups import link_contacts, link_names
from contrack.contacts.segments import segment_contacts
from contrack.core.errors import field_error
from contrack.datasets.clip import Clip, ContactSet, ObjectTrack
from contrack.retarget.object_terms import ContactTargets
from contrack.retarget.penetration import CORE_EPS, MeshCollider


def project_to_surface(mesh: MeshCollider, points: np.ndarray) -> np.ndarray:
    """(N, 3) nearest surface points of object-frame ``points`` (N, 3) (one fcl distance query each)."""
    out = np.empty((len(points), 3))
    probe = fcl.CollisionObject(fcl.Sphere(CORE_EPS), fcl.Transform())
    request = fcl.DistanceRequest(enable_nearest_points=True)
    mesh.bvh.setTransform(fcl.Transform())
    for i, p in enumerate(np.asarray(points, np.float64)):
        probe.setTranslation(p)
        result = fcl.DistanceResult()
        touching = fcl.distance(mesh.bvh, probe, request, result) <= 0.0  # fcl leaves no nearest points then
        out[i] = p if touching else result.nearest_points[0]
    return out


def contacts_from_links(
    links: ContactSet, objects: Sequence[ObjectTrack], meshes: Sequence[MeshCollider] | None = None
) -> ContactTargets:
    """:class:`ContactTargets` (T, H, O, L) from a link-group contact set, points projected to the surface."""
    names = link_names()
    index = [links.names.index(n) for n in names]  # by name, never by position
    if len(links.per_object) != len(objects):
        raise ValueError(f"{len(links.per_object)} contact tracks for {len(objects)} objects")
    meshes = list(meshes) if meshes is not None else [MeshCollider.from_mesh(o.vertices, o.faces) for o in objects]
    flags = np.stack([np.asarray(t.is_contact)[:, :, index] != 0 for t in links.per_object], axis=2)
    points = np.stack([np.asarray(t.points, np.float64)[:, :, index] for t in links.per_object], axis=2)
    points = np.where(flags[..., None], np.nan_to_num(points), 0.0)
    for o, mesh in enumerate(meshes):
        on = flags[:, :, o]
        if on.any():
            points[:, :, o][on] = project_to_surface(mesh, points[:, :, o][on])
    return ContactTargets(flags, points)


def contacts_from_clip(clip: Clip, meshes: Sequence[MeshCollider] | None = None) -> ContactTargets:
    """The link contacts of a clip (``link_contacts``, else aggregated from ``contacts``) as targets."""
    where = str(clip.source_path) if clip.source_path is not None else clip.name
    links = clip.link_contacts
    if links is None:
        if clip.contacts is None:
            raise field_error(
                where,
                "link_contacts",
                "missing, and no contacts/ group either",
                "link-group contacts (run 'contrack contacts') or segment contacts",
            )
        links = link_contacts(clip.contacts)
    missing = [n for n in link_names() if n not in links.names]
    if missing:
        raise field_error(where, "link_contacts/link_names", f"missing {missing}", "the 10 link groups")
    shapes = {t.is_contact.shape[:2] for t in links.per_object}
    if shapes != {(clip.num_frames, clip.num_hands)}:
        raise field_error(
            where,
            "link_contacts",
            f"tracks of shape {sorted(shapes)}",
            f"(T={clip.num_frames}, H={clip.num_hands}, 10) per object",
        )
    return contacts_from_links(links, clip.objects, meshes)


def contacts_from_human(
    hand_vertices: Sequence[np.ndarray],
    vertex_segment: np.ndarray,
    objects: Sequence[ObjectTrack],
    meshes: Sequence[MeshCollider] | None = None,
) -> ContactTargets:
    """Targets from MANO vertices: the 5 mm segment contacts of the contacts stage, by link group."""
    segments = segment_contacts(hand_vertices, vertex_segment, objects)
    return contacts_from_links(link_contacts(segments), objects, meshes)


__all__ = ["project_to_surface", "contacts_from_clip", "contacts_from_human", "contacts_from_links"]
