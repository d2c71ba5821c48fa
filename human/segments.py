"""MANO vertices -> the 15 finger segments used for contacts.

Each vertex belongs to the joint with its largest skinning weight. MANO joints 1..15 drive one phalanx
each (index, middle, pinky, ring, thumb; proximal, middle, distal), and the release's segment order
(``contacts/segment_names``) is exactly that joint order, so **segment = joint - 1**. Vertices whose
largest weight is the wrist (joint 0: palm and back of the hand) belong to no segment (-1).

GRAB's per-object-vertex contact labels use the same order: right-hand segment s is label ``41 + s``
(palm 22), left-hand ``26 + s`` (palm 21).
"""

from __future__ import annotations

import numpy as np

from contrack.human.mano import N_MANO_JOINTS, ManoModel

FINGERS: tuple[str, ...] = ("index", "middle", "pinky", "ring", "thumb")
PHALANGES: tuple[str, ...] = ("proximal", "middle", "distal")

SEGMENT_NAMES: tuple[str, ...] = tuple(f"{f}_{p}" for f in FINGERS for p in PHALANGES)
"""The 15 segments in release order: index, middle, pinky, ring, thumb x proximal, middle, distal."""

N_SEGMENTS = len(SEGMENT_NAMES)
NO_SEGMENT = -1

JOINT_TO_SEGMENT: tuple[int, ...] = (NO_SEGMENT,) + tuple(range(N_SEGMENTS))
"""Segment driven by each MANO joint (the wrist drives none)."""

SEGMENT_TO_JOINT: tuple[int, ...] = tuple(range(1, N_MANO_JOINTS))
"""MANO joint driving each segment."""

GRAB_PALM_LABEL = {"right": 22, "left": 21}
GRAB_FIRST_FINGER_LABEL = {"right": 41, "left": 26}


def vertex_joints(weights: np.ndarray) -> np.ndarray:
    """Joint with the largest skinning weight per vertex, (V,) int64 in 0..15."""
    return np.argmax(np.asarray(weights), axis=1).astype(np.int64)


def vertex_segments(model_or_weights: ManoModel | np.ndarray) -> np.ndarray:
    """Segment index (0..14) per vertex, -1 for palm / wrist vertices; (778,) int64."""
    w = model_or_weights.weights if isinstance(model_or_weights, ManoModel) else model_or_weights
    return np.asarray(JOINT_TO_SEGMENT, dtype=np.int64)[vertex_joints(w)]


def segment_vertex_ids(model_or_weights: ManoModel | np.ndarray) -> list[np.ndarray]:
    """Vertex indices of each of the 15 segments (release order)."""
    seg = vertex_segments(model_or_weights)
    return [np.flatnonzero(seg == s) for s in range(N_SEGMENTS)]


def segment_membership(model_or_weights: ManoModel | np.ndarray) -> np.ndarray:
    """(15, 778) float one-hot matrix: row s selects the vertices of segment s (for vectorised reductions)."""
    seg = vertex_segments(model_or_weights)
    m = np.zeros((N_SEGMENTS, seg.size))
    valid = seg >= 0
    m[seg[valid], np.flatnonzero(valid)] = 1.0
    return m


def grab_labels(model_or_weights: ManoModel | np.ndarray, side: str) -> np.ndarray:
    """GRAB contact label of each hand vertex (palm 22/21, fingers 41../26..), (778,) int64."""
    seg = vertex_segments(model_or_weights)
    return np.where(seg >= 0, GRAB_FIRST_FINGER_LABEL[side] + seg, GRAB_PALM_LABEL[side]).astype(np.int64)


__all__ = [
    "FINGERS",
    "GRAB_FIRST_FINGER_LABEL",
    "GRAB_PALM_LABEL",
    "JOINT_TO_SEGMENT",
    "NO_SEGMENT",
    "N_SEGMENTS",
    "PHALANGES",
    "SEGMENT_NAMES",
    "SEGMENT_TO_JOINT",
    "grab_labels",
    "segment_membership",
    "segment_vertex_ids",
    "vertex_joints",
    "vertex_segments",
]
