"""15 -> 10 link groups (release clips vs an independent loop), the NaN rule, and action-rate resampling."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from contrack.cli import contacts_cmd
from contrack.contacts.link_groups import (
    aggregate_links,
    link_body_names,
    link_contacts,
    link_groups,
    link_names,
    num_resampled_frames,
    resample_contact_set,
    resample_indices,
    resample_nearest,
)
from contrack.datasets.clip import SEGMENT_NAMES, read_clip
from contrack.datasets.validate import validate_clip_file

# Written out independently of contrack.contacts.link_groups (docs/contacts.md#link-groups).
EXPECTED_GROUPS = [
    ("index_link1", ["index_proximal"], "index_rota_link1"),
    ("index_link2", ["index_middle", "index_distal"], "index_rota_link2"),
    ("middle_link1", ["middle_proximal"], "mid_link1"),
    ("middle_link2", ["middle_middle", "middle_distal"], "mid_link2"),
    ("ring_link1", ["ring_proximal"], "ring_link1"),
    ("ring_link2", ["ring_middle", "ring_distal"], "ring_link2"),
    ("pinky_link1", ["pinky_proximal"], "pinky_link1"),
    ("pinky_link2", ["pinky_middle", "pinky_distal"], "pinky_link2"),
    ("thumb_link1", ["thumb_proximal"], "thumb_rota_link1"),
    ("thumb_link2", ["thumb_middle", "thumb_distal"], "thumb_rota_link2"),
]


def test_xhand_table_is_data_in_release_order():
    groups = link_groups("xarm7_xhand")
    assert [(g.name, list(g.segments)) for g in groups] == [(n, s) for n, s, _ in EXPECTED_GROUPS]
    assert link_names() == [n for n, _, _ in EXPECTED_GROUPS]
    for side in ("left", "right"):
        assert link_body_names(side) == [f"{side}_hand_{b}" for _, _, b in EXPECTED_GROUPS]
    used = sorted(s for g in groups for s in g.segments)
    assert used == sorted(SEGMENT_NAMES)  # every segment in exactly one group
    with pytest.raises(KeyError, match="xarm7_xhand"):
        link_groups("allegro")


def reference_links(flags: np.ndarray, points: np.ndarray, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Plain-loop aggregation: c = max, y = sum(c y) / max(sum c, 1) with NaN as 0, NaN where c = 0."""
    T, H = flags.shape[:2]
    out_c = np.zeros((T, H, len(EXPECTED_GROUPS)), np.uint8)
    out_y = np.full((T, H, len(EXPECTED_GROUPS), 3), np.nan)
    for t in range(T):
        for h in range(H):
            for l, (_, segs, _) in enumerate(EXPECTED_GROUPS):
                cs = [int(flags[t, h, names.index(s)]) for s in segs]
                c = max(cs)
                out_c[t, h, l] = c
                if c:
                    total = [0.0, 0.0, 0.0]
                    for s, cv in zip(segs, cs):
                        for k in range(3):
                            y = float(points[t, h, names.index(s), k])
                            total[k] += cv * (0.0 if math.isnan(y) else y)
                    out_y[t, h, l] = [x / max(sum(cs), 1) for x in total]
    return out_c, out_y


def test_aggregation_known_case_and_lookup_by_name():
    names = list(SEGMENT_NAMES)
    flags = np.zeros((1, 1, 15), np.uint8)
    points = np.full((1, 1, 15, 3), np.nan, np.float32)
    i_mid, i_dist, t_prox = names.index("index_middle"), names.index("index_distal"), names.index("thumb_proximal")
    flags[0, 0, [i_mid, i_dist, t_prox]] = 1
    points[0, 0, i_mid], points[0, 0, i_dist], points[0, 0, t_prox] = [0.01, 0, 0], [0.03, 0.02, 0], [0, 0, -0.01]
    points[0, 0, names.index("ring_proximal")] = [9.0, 9.0, 9.0]  # not in contact: must not leak in
    c, y = aggregate_links(flags, points, names, link_groups())
    assert c.dtype == np.uint8 and y.dtype == np.float32
    np.testing.assert_array_equal(c[0, 0], [0, 1, 0, 0, 0, 0, 0, 0, 1, 0])
    np.testing.assert_allclose(y[0, 0, 1], [0.02, 0.01, 0.0], atol=1e-8)
    np.testing.assert_allclose(y[0, 0, 8], [0, 0, -0.01], atol=1e-8)
    assert np.isnan(y[0, 0, [0, 2, 3, 4, 5, 6, 7, 9]]).all()
    # Segments are found by name: the same data in another order gives the same links.
    perm = np.random.default_rng(0).permutation(15)
    c2, y2 = aggregate_links(flags[..., perm], points[..., perm, :], [names[i] for i in perm], link_groups())
    np.testing.assert_array_equal(c2, c)
    np.testing.assert_array_equal(y2, y)


def test_release_clips_links_equal_independent_loop(release_clips):
    for path in release_clips:
        clip = read_clip(path)
        links = link_contacts(clip.contacts)
        assert links.names == [n for n, _, _ in EXPECTED_GROUPS] and len(links.per_object) == clip.num_objects
        for seg_track, link_track in zip(clip.contacts.per_object, links.per_object):
            ref_c, ref_y = reference_links(seg_track.is_contact, seg_track.points, clip.contacts.names)
            np.testing.assert_array_equal(link_track.is_contact, ref_c, err_msg=path.name)
            np.testing.assert_allclose(link_track.points, ref_y, rtol=0, atol=1e-7, err_msg=path.name)
            on = link_track.is_contact.astype(bool)
            assert np.isnan(link_track.points[~on]).all(), path.name  # NaN exactly where no contact
            assert np.isfinite(link_track.points[on]).all(), path.name
            assert on.any(), path.name


def test_cli_on_release_clip_keeps_stored_segments(release_clips, tmp_path, capsys):
    path = min(release_clips, key=lambda p: p.stat().st_size)
    parser = argparse.ArgumentParser()
    contacts_cmd.register(parser.add_subparsers())
    out = tmp_path / "with_links.h5"
    args = parser.parse_args(["contacts", str(path), "--out", str(out)])
    assert args.func(args) == 0
    assert "stored_segments" in capsys.readouterr().out
    assert validate_clip_file(out) == []
    before, after = read_clip(path), read_clip(out)
    assert after.contacts.names == before.contacts.names and after.contacts.threshold == before.contacts.threshold
    for a, b in zip(before.contacts.per_object, after.contacts.per_object):
        np.testing.assert_array_equal(a.is_contact, b.is_contact)
        np.testing.assert_array_equal(a.points, b.points)  # NaN positions compare equal here
    assert after.link_contacts.names == link_names()
    assert after.link_contacts.log_paths == before.contacts.log_paths
    assert after.meta.stages[-1].params["source"] == "stored_segments"


def test_resample_indices_known_cases():
    # 20 fps -> 60 fps: t_k = k / 3, index = floor(t_k + 1/2)
    np.testing.assert_array_equal(resample_indices(3, 20, 60), [0, 0, 1, 1, 1, 2, 2])
    # 120 -> 60: every second frame
    np.testing.assert_array_equal(resample_indices(5, 120, 60), [0, 2, 4])
    np.testing.assert_array_equal(resample_indices(6, 120, 60), [0, 2, 4])
    # 30 -> 60: halves round up, as floor(t + 0.5)
    np.testing.assert_array_equal(resample_indices(3, 30, 60), [0, 1, 1, 2, 2])
    # release lengths (docs/clip_format.md#release-clips)
    for T, fps, T_act in (
        (360, 120, 180),
        (720, 120, 360),
        (123, 30, 245),
        (300, 30, 599),
        (100, 20, 298),
        (40, 20, 118),
    ):
        assert num_resampled_frames(T, fps) == T_act
        idx = resample_indices(T, np.float32(fps))
        assert len(idx) == T_act and idx[0] == 0 and T - 1 - fps / 60 <= idx[-1] <= T - 1 and np.all(np.diff(idx) >= 0)
    with pytest.raises(ValueError):
        resample_indices(10, 0.0)


def test_resample_nearest_trailing_dims_and_contact_sets():
    a = np.arange(4 * 2 * 10 * 3, dtype=np.float32).reshape(4, 2, 10, 3)
    r = resample_nearest(a, 30, 60)
    assert r.shape == (7, 2, 10, 3)
    np.testing.assert_array_equal(r, a[[0, 1, 1, 2, 2, 3, 3]])
    flags = np.array([[[1, 0]], [[0, 1]]], np.uint8)  # (T=2, H=1, 2 slots)
    pts = np.where(flags[..., None] == 1, 1.0, np.nan).astype(np.float32)
    from contrack.datasets.clip import ContactSet, ContactTrack

    rs = resample_contact_set(ContactSet(["a", "b"], [ContactTrack(flags, pts)]), 20, 60)
    track = rs.per_object[0]
    assert track.is_contact.shape == (4, 1, 2)
    on = track.is_contact.astype(bool)
    assert np.isnan(track.points[~on]).all() and np.isfinite(track.points[on]).all()
