"""Simulated link-group contacts from MuJoCo contact sensors, vectorised over environments.

Each (hand h, object o, link group l) has a contact sensor (:mod:`contrack.sim.scene`) reporting up to
``K`` matching MuJoCo contacts as slots ``[found, x, y, z]`` (world positions; ``found`` = number of
matches in a filled slot, 0 in an empty one). The link's contact flag is "at least one contact"; its point
is the mean of the reported positions mapped into the object frame, ``y = R_o^T (p - p_o)``, with the
object pose of the state the sensors were evaluated at. Points are 0 where there is no contact.
(With more than ``K`` contacts between one link and one object, the mean is over the first ``K``.)
"""

from __future__ import annotations

import numpy as np

from contrack.core.rotations import quat_to_matrix
from contrack.sim.scene import CONTACT_SLOT_SIZE, TrackingScene


class ContactReader:
    """Reads every contact sensor of a scene with a few array operations; output order (N, O, H, L)."""

    def __init__(self, scene: TrackingScene):
        self.num_hands, self.num_objects = scene.num_hands, scene.num_objects
        self.num_links, self.slots = len(scene.link_names), scene.contact_slots
        adr = scene.sensor_adr.transpose(1, 0, 2)  # (O, H, L)
        offsets = CONTACT_SLOT_SIZE * np.arange(self.slots)[:, None] + np.arange(CONTACT_SLOT_SIZE)[None, :]
        self.index = (adr[..., None, None] + offsets).reshape(-1)
        self.index_hol = (scene.sensor_adr[..., None, None] + offsets).reshape(-1)
        self.shape = (self.num_objects, self.num_hands, self.num_links, self.slots, CONTACT_SLOT_SIZE)
        # The scene adds the sensors hand -> object -> link, back to back: then a reshaped slice is a view
        # (no gather). Otherwise fall back to the index table.
        size = self.slots * CONTACT_SLOT_SIZE
        start = int(scene.sensor_adr.reshape(-1)[0]) if scene.sensor_adr.size else 0
        expected = start + size * np.arange(scene.sensor_adr.size).reshape(scene.sensor_adr.shape)
        self.contiguous = bool(np.array_equal(scene.sensor_adr, expected))
        self._span = slice(start, start + size * scene.sensor_adr.size)
        # (K * 4, 3) sums the K slots' positions of one sensor with one matmul
        self._slot_sum = np.zeros((size, 3))
        for k in range(self.slots):
            self._slot_sum[CONTACT_SLOT_SIZE * k + 1 + np.arange(3), np.arange(3)] = 1.0

    def read(self, sensordata: np.ndarray, obj_pos: np.ndarray, obj_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flags (N, O, H, L) bool and object-frame points (N, O, H, L, 3) from sensordata (N, nsensordata)."""
        n = len(sensordata)
        h, o, links, k = self.num_hands, self.num_objects, self.num_links, self.slots
        if self.contiguous:  # sensors in (H, O, L) order, back to back: a view
            raw = sensordata[:, self._span].reshape(n, h * o * links, k * CONTACT_SLOT_SIZE)
        else:
            raw = sensordata[:, self.index_hol].reshape(n, h * o * links, k * CONTACT_SLOT_SIZE)
        found = raw[:, :, 0]  # matches reported in slot 0 (0 when there is none)
        hit = found > 0
        # 1 / (filled slots), 0 where no contact; empty slots are zeroed by MuJoCo, so the sum over the
        # slots is the sum over the reported contacts
        weight = hit / np.maximum(np.minimum(found, float(k)), 1.0)
        sums = (raw.reshape(-1, k * CONTACT_SLOT_SIZE) @ self._slot_sum).reshape(n, h, o, links, 3)
        mean_w = sums * weight.reshape(n, h, o, links, 1)
        rel = mean_w - obj_pos[:, None, :, None, :] * hit.reshape(n, h, o, links, 1)  # 0 where no contact
        # row vectors: rel @ R == (R^T rel^T)^T, the object-frame coordinates
        points = np.matmul(rel, quat_to_matrix(obj_quat)[:, None])  # (N, H, O, L, 3)
        flags = hit.reshape(n, h, o, links)
        flags, points = flags.transpose(0, 2, 1, 3), points.transpose(0, 2, 1, 3, 4)  # (N, O, H, L) views
        return flags, points
