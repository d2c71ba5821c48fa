"""15 finger segments -> robot link groups (data per embodiment), aggregation, and action-rate resampling.

The mapping is data: :data:`LINK_GROUPS` holds, per embodiment name, the link groups in tensor order, the
segments each one collects, and the simulator body that senses its contact (``{side}`` is ``left`` or
``right``). For XHAND1 it is the release's table (docs/contacts.md#link-groups):
each finger's ``link1`` <- its proximal segment, ``link2`` <- its middle and distal segments; the palm,
``index_bend_link`` and ``thumb_bend_link`` carry no target.

Aggregation (docs/contacts.md#aggregation, as the release): for link l with segments g(l),
``c_l = max_{s in g(l)} c_s`` and ``y_l = sum_s c_s y_s / max(sum_s c_s, 1)``, with NaN points read as 0.
Points are then set to NaN where ``c_l == 0`` so the file rule "NaN exactly where no contact" holds.
Segments are looked up **by name**, never by position (the release files list pinky before ring).

Resampling to the action rate (60 Hz) is nearest neighbour, as the release does for contacts
(docs/contacts.md#resampling): ``T_act = floor((T - 1) f_dst / f_src) + 1`` and frame k takes raw index
``min(floor(k f_src / f_dst + 1/2), T - 1)``, computed in exact rational arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from contrack.datasets.clip import ContactSet, ContactTrack

ACTION_RATE_HZ = 60.0
"""Policy action rate: physics dt 1/120 s, decimation 2."""

DEFAULT_EMBODIMENT = "xarm7_xhand"


@dataclass(frozen=True)
class LinkGroup:
    """One robot link that receives a contact target."""

    name: str  # e.g. "index_link2"
    segments: tuple[str, ...]  # source segment names (contrack.datasets.clip.SEGMENT_NAMES)
    body: str  # simulator body, "{side}" placeholder, e.g. "{side}_hand_index_rota_link2"

    def body_name(self, side: str) -> str:
        return self.body.format(side=side)


def _finger(name: str, body1: str, body2: str) -> tuple[LinkGroup, LinkGroup]:
    return (
        LinkGroup(f"{name}_link1", (f"{name}_proximal",), body1),
        LinkGroup(f"{name}_link2", (f"{name}_middle", f"{name}_distal"), body2),
    )


LINK_GROUPS: dict[str, tuple[LinkGroup, ...]] = {
    "xarm7_xhand": (
        *_finger("index", "{side}_hand_index_rota_link1", "{side}_hand_index_rota_link2"),
        *_finger("middle", "{side}_hand_mid_link1", "{side}_hand_mid_link2"),
        *_finger("ring", "{side}_hand_ring_link1", "{side}_hand_ring_link2"),
        *_finger("pinky", "{side}_hand_pinky_link1", "{side}_hand_pinky_link2"),
        *_finger("thumb", "{side}_hand_thumb_rota_link1", "{side}_hand_thumb_rota_link2"),
    ),
}
"""Link groups per embodiment, in the order of every link-contact tensor."""


def link_groups(embodiment: str = DEFAULT_EMBODIMENT) -> tuple[LinkGroup, ...]:
    """The link groups of ``embodiment``; ``KeyError`` names the known ones."""
    try:
        return LINK_GROUPS[embodiment]
    except KeyError:
        raise KeyError(f"unknown embodiment {embodiment!r} (known: {', '.join(sorted(LINK_GROUPS))})") from None


def link_names(embodiment: str = DEFAULT_EMBODIMENT) -> list[str]:
    return [g.name for g in link_groups(embodiment)]


def link_body_names(side: str, embodiment: str = DEFAULT_EMBODIMENT) -> list[str]:
    """Simulator body per link group for one hand side, in link order."""
    return [g.body_name(side) for g in link_groups(embodiment)]


def group_matrix(segment_names: list[str] | tuple[str, ...], groups: tuple[LinkGroup, ...]) -> np.ndarray:
    """(S, L) 0/1 matrix: entry (s, l) = 1 when segment ``segment_names[s]`` belongs to group l."""
    index = {name: i for i, name in enumerate(segment_names)}
    m = np.zeros((len(segment_names), len(groups)), dtype=np.float64)
    for l, group in enumerate(groups):
        for seg in group.segments:
            if seg not in index:
                raise KeyError(
                    f"segment {seg!r} of link group {group.name!r} not in segment names {list(segment_names)}"
                )
            m[index[seg], l] = 1.0
    return m


def aggregate_links(
    is_contact: np.ndarray,
    points: np.ndarray,
    segment_names: list[str] | tuple[str, ...],
    groups: tuple[LinkGroup, ...],
) -> tuple[np.ndarray, np.ndarray]:
    """Segment contacts (..., S), (..., S, 3) -> link contacts (..., L) uint8, (..., L, 3) float32.

    ``c = max`` over a group's segments, ``y = sum(c y) / max(sum c, 1)`` with NaN read as 0, NaN where c = 0.
    """
    m = group_matrix(segment_names, groups)  # (S, L)
    c = (np.asarray(is_contact) != 0).astype(np.float64)
    y = np.nan_to_num(np.asarray(points, dtype=np.float64), nan=0.0)
    count = c @ m  # (..., L): number of contacting segments per group
    total = np.einsum("...sk,sl->...lk", c[..., None] * y, m)  # (..., L, 3)
    link_c = count > 0
    link_y = total / np.maximum(count, 1.0)[..., None]
    link_y[~link_c] = np.nan
    return link_c.astype(np.uint8), link_y.astype(np.float32)


def link_contacts(segments: ContactSet, embodiment: str = DEFAULT_EMBODIMENT) -> ContactSet:
    """The link-group contact set (names = link names) built from a segment contact set, per object."""
    groups = link_groups(embodiment)
    tracks = [
        ContactTrack(*aggregate_links(t.is_contact, t.points, segments.names, groups)) for t in segments.per_object
    ]
    return ContactSet([g.name for g in groups], tracks, None, list(segments.log_paths))


# ---- resampling to the action rate ------------------------------------------------------------------


def _rational(rate: float) -> Fraction:
    if not np.isfinite(rate) or rate <= 0:
        raise ValueError(f"frame rate {rate!r} (expected a positive number)")
    return Fraction(float(rate)).limit_denominator(10_000)


def num_resampled_frames(num_frames: int, src_fps: float, dst_fps: float = ACTION_RATE_HZ) -> int:
    """``floor((T - 1) dst / src) + 1`` frames at the destination rate (T >= 1)."""
    if num_frames < 1:
        raise ValueError(f"num_frames {num_frames} (expected >= 1)")
    ratio = _rational(dst_fps) / _rational(src_fps)
    return int((num_frames - 1) * ratio.numerator // ratio.denominator) + 1


def resample_indices(num_frames: int, src_fps: float, dst_fps: float = ACTION_RATE_HZ) -> np.ndarray:
    """(T_dst,) int64 source index per destination frame: ``min(floor(k src / dst + 1/2), T - 1)``."""
    n = num_resampled_frames(num_frames, src_fps, dst_fps)
    ratio = _rational(src_fps) / _rational(dst_fps)  # p / q
    p, q = ratio.numerator, ratio.denominator
    k = np.arange(n, dtype=np.int64)
    idx = (2 * k * p + q) // (2 * q)  # floor(k p / q + 1/2), exact
    return np.minimum(idx, num_frames - 1)


def resample_nearest(array: np.ndarray, src_fps: float, dst_fps: float = ACTION_RATE_HZ) -> np.ndarray:
    """Resample ``array`` (T, ...) along axis 0 to ``dst_fps`` by nearest neighbour (any trailing dims)."""
    array = np.asarray(array)
    return array[resample_indices(len(array), src_fps, dst_fps)]


def resample_contact_set(contacts: ContactSet, src_fps: float, dst_fps: float = ACTION_RATE_HZ) -> ContactSet:
    """Every track of ``contacts`` resampled to ``dst_fps`` (nearest neighbour; NaN rule preserved)."""
    tracks = [
        ContactTrack(resample_nearest(t.is_contact, src_fps, dst_fps), resample_nearest(t.points, src_fps, dst_fps))
        for t in contacts.per_object
    ]
    return ContactSet(list(contacts.names), tracks, contacts.threshold, list(contacts.log_paths))
