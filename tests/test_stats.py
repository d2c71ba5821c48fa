"""`contrack stats`: known answers on a constructed clip, JSON shape on the release clips."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from contrack.cli.main import main
from contrack.datasets.clip import SEGMENT_NAMES, Clip, ContactSet, ContactTrack, ObjectTrack, read_clip, write_clip
from contrack.datasets.stats import clip_stats
from contrack.datasets.toy import box_mesh

KEYS = {"clip", "dataset", "duration_s", "hands", "articulated", "max_disp_m", "end2end_rot_rad", "contact_occ"}


def _moving_box_clip(T: int = 50) -> Clip:
    # Mesh box centred at (0.1, 0, 0) in the object frame, so the centre (not the origin) is tracked.
    v = np.array([[x, y, z] for x in (0.05, 0.15) for y in (-0.05, 0.05) for z in (-0.05, 0.05)], np.float32)
    _, f = box_mesh(0.05)  # the cube's triangles
    angle = np.linspace(0.0, 0.5, T)  # rotation about z: the centre sweeps an arc of radius 0.1
    quat = Rotation.from_rotvec(np.outer(angle, [0, 0, 1])).as_quat()
    trans = np.stack([np.zeros(T), np.linspace(0.0, 0.3, T), np.zeros(T)], axis=1)
    flags = np.zeros((T, 1, 15), np.uint8)
    flags[10:30, 0, 2] = 1  # 20 of 50 frames in contact
    points = np.where(flags[..., None] == 1, np.zeros(3), np.nan).astype(np.float32)
    return Clip(
        qpos=np.zeros((T, 1, 19), np.float32),
        base_translation=np.zeros((1, 3)),
        is_rhand=np.array([0]),
        fps=np.array([25.0]),
        objects=[ObjectTrack(trans, quat, v, f, "object/box")],
        contacts=ContactSet(list(SEGMENT_NAMES), [ContactTrack(flags, points)], 0.005),
    )


def test_known_answers(tmp_path):
    clip = read_clip(write_clip(_moving_box_clip(), tmp_path / "dexterhand-box.h5"))
    s = clip_stats(clip)
    centre = np.stack(
        [0.1 * np.cos(np.linspace(0, 0.5, 50)), np.linspace(0, 0.3, 50) + 0.1 * np.sin(np.linspace(0, 0.5, 50))], 1
    )
    expected_disp = np.hypot(*(centre.max(0) - centre.min(0)))
    assert s.duration_s == pytest.approx(2.0)
    assert s.hands == "single-hand" and s.articulated is False and s.dataset == "dexterhand"
    assert s.max_disp_m == pytest.approx(expected_disp, abs=1e-6)
    assert s.end2end_rot_rad == pytest.approx(0.5, abs=1e-6)
    assert s.contact_occ == pytest.approx(20 / 50)


def test_stats_json_on_release_clips(release_clips, capsys):
    assert main(["stats", "--json", *map(str, release_clips)]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 13 and all(set(r) == KEYS for r in rows)
    for row, path in zip(rows, release_clips):
        clip = read_clip(path)
        assert row["clip"] == path.stem
        assert row["duration_s"] == pytest.approx(clip.num_frames / clip.frame_rate)
        assert row["hands"] == ("bimanual" if clip.num_hands == 2 else "single-hand")
        assert row["articulated"] == path.name.startswith("arctic")
        assert row["dataset"] == path.name.split("-")[0]
        assert 0.0 < row["max_disp_m"] < 2.0 and 0.0 <= row["end2end_rot_rad"] <= np.pi
        flags = np.stack([t.is_contact for t in clip.contacts.per_object])  # (O, T, H, 15)
        assert row["contact_occ"] == pytest.approx(flags.any(axis=(0, 2, 3)).mean())
