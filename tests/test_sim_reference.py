"""Reference resampling to the 60 Hz action rate (docs/simulation.md#reference-resampling) on known cases."""

from __future__ import annotations

import numpy as np
import pytest

from contrack.datasets.clip import Clip, ContactSet, ContactTrack, ObjectTrack
from contrack.datasets.toy import box_mesh
from contrack.sim.reference import (
    angular_velocity,
    finite_difference,
    reference_from_clip,
    resample_linear,
    resample_quat,
    resample_times,
)


def test_resample_times_20_to_60():
    i0, i1, w = resample_times(4, 20.0, 60.0)
    assert len(i0) == 10  # floor(3 * 60 / 20) + 1
    np.testing.assert_array_equal(i0, [0, 0, 0, 1, 1, 1, 2, 2, 2, 3])
    np.testing.assert_array_equal(i1, [1, 1, 1, 2, 2, 2, 3, 3, 3, 3])
    np.testing.assert_allclose(w, [0, 1 / 3, 2 / 3] * 3 + [0], atol=1e-15)


def test_linear_20_to_60_hits_thirds():
    x = np.array([0.0, 3.0, 9.0, 0.0])
    y = resample_linear(x, 20.0, 60.0)
    np.testing.assert_allclose(y, [0, 1, 2, 3, 5, 7, 9, 6, 3, 0], atol=1e-12)


def test_linear_120_to_60_takes_every_second_frame():
    x = np.arange(7, dtype=float) ** 2
    y = resample_linear(x, 120.0, 60.0)
    assert len(y) == 4  # floor(6 * 60 / 120) + 1
    np.testing.assert_allclose(y, x[::2])
    # an even number of raw frames: the last raw frame is dropped, as the release does
    assert len(resample_linear(np.arange(8.0), 120.0, 60.0)) == 4


def test_linear_30_to_60_midpoints():
    y = resample_linear(np.array([[0.0, 2.0], [2.0, 4.0], [4.0, 0.0]]), 30.0, 60.0)
    np.testing.assert_allclose(y, [[0, 2], [1, 3], [2, 4], [3, 2], [4, 0]])


def test_quaternion_nlerp_after_sign_flip():
    # 0 and 90 degrees about z, the second stored with the opposite sign (same rotation)
    s = np.sqrt(0.5)
    q = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -s, -s]])
    out = resample_quat(q, 30.0, 60.0)
    assert out.shape == (3, 4)
    # midpoint: normalised (q0 + q1') with q1' = (0, 0, s, s): 45 degrees about z
    expected_mid = np.array([0.0, 0.0, np.sin(np.pi / 8), np.cos(np.pi / 8)])
    np.testing.assert_allclose(out[1], expected_mid, atol=1e-12)
    np.testing.assert_allclose(out[0], q[0])
    np.testing.assert_allclose(out[2], -q[1], atol=1e-12)  # sign-continuous with frame 0
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0)


def test_finite_differences():
    x = np.array([0.0, 1.0, 4.0, 9.0])
    np.testing.assert_allclose(finite_difference(x, 0.5), [2.0, 4.0, 8.0, 10.0])  # (x[k+1] - x[k-1]) / (2 dt)
    # constant rotation rate about x: 1 rad/s
    t = np.arange(5) / 60.0
    q = np.stack([np.sin(t / 2), 0 * t, 0 * t, np.cos(t / 2)], axis=1)
    np.testing.assert_allclose(angular_velocity(q, 1 / 60.0), np.tile([1.0, 0, 0], (5, 1)), atol=1e-9)


def _clip(T: int, fps: float) -> Clip:
    rng = np.random.default_rng(0)
    verts, faces = box_mesh(0.02)
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (T, 1))
    obj = ObjectTrack(rng.normal(size=(T, 3)), quat, verts, faces)
    is_c = np.zeros((T, 1, 15), np.uint8)
    pts = np.full((T, 1, 15, 3), np.nan, np.float32)
    is_c[1, 0, 0] = 1  # index_proximal at raw frame 1 -> index_link1
    pts[1, 0, 0] = [0.01, 0.02, 0.03]
    from contrack.datasets.clip import SEGMENT_NAMES

    contacts = ContactSet(list(SEGMENT_NAMES), [ContactTrack(is_c, pts)], 0.005)
    return Clip(
        qpos=rng.normal(size=(T, 1, 19)) * 0.1,
        base_translation=np.zeros((1, 3)),
        is_rhand=np.array([0]),
        fps=np.array([fps]),
        objects=[obj],
        contacts=contacts,
    )


@pytest.mark.parametrize("fps,t_act", [(20.0, 10), (120.0, 2), (30.0, 7)])
def test_reference_from_clip_lengths_and_contacts(fps, t_act):
    clip = _clip(4, fps)
    ref = reference_from_clip(clip)
    assert ref.num_frames == t_act
    assert ref.qpos.shape == (t_act, 1, 19) and ref.obj_pos.shape == (t_act, 1, 3)
    assert ref.contact.shape == (t_act, 1, 1, 10) and ref.contact_points.shape == (t_act, 1, 1, 10, 3)
    # nearest neighbour: destination k takes raw round(k * fps / 60)
    src = np.minimum(np.floor(np.arange(t_act) * fps / 60.0 + 0.5).astype(int), 3)
    np.testing.assert_array_equal(ref.contact[:, 0, 0, 0], src == 1)
    hit = src == 1
    np.testing.assert_allclose(ref.contact_points[hit, 0, 0, 0], np.tile([0.01, 0.02, 0.03], (hit.sum(), 1)), atol=1e-7)
    assert np.all(ref.contact_points[~hit] == 0.0)
    assert not ref.contact[..., 1:].any()
