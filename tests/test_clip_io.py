"""Clip file I/O: the release clips load and validate, writes round-trip exactly and atomically."""

from __future__ import annotations

import dataclasses

import h5py
import numpy as np
import pytest

from contrack.datasets.clip import (
    SEGMENT_NAMES,
    Clip,
    ClipMeta,
    ContactSet,
    ContactTrack,
    ObjectTrack,
    read_clip,
    write_clip,
)
from contrack.datasets.toy import box_mesh
from contrack.datasets.validate import validate_clip_file


def _assert_clips_equal(a: Clip, b: Clip) -> None:
    for name in ("qpos", "base_translation", "is_rhand", "fps"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert a.urdf_name == b.urdf_name
    assert len(a.objects) == len(b.objects)
    for oa, ob in zip(a.objects, b.objects):
        for f in ("translations", "orientations_xyzw", "vertices", "faces"):
            np.testing.assert_array_equal(getattr(oa, f), getattr(ob, f))
            assert getattr(oa, f).dtype == getattr(ob, f).dtype
        assert oa.log_path == ob.log_path
    for ca, cb in ((a.contacts, b.contacts), (a.link_contacts, b.link_contacts)):
        assert (ca is None) == (cb is None)
        if ca is None:
            continue
        assert ca.names == cb.names and ca.threshold == cb.threshold and ca.log_paths == cb.log_paths
        for ta, tb in zip(ca.per_object, cb.per_object):
            np.testing.assert_array_equal(ta.is_contact, tb.is_contact)
            np.testing.assert_array_equal(ta.points, tb.points)  # NaN == NaN for assert_array_equal
    assert a.articulations.keys() == b.articulations.keys()
    for k in a.articulations:
        np.testing.assert_array_equal(a.articulations[k], b.articulations[k])
    assert a.human.keys() == b.human.keys() and a.robot.keys() == b.robot.keys()
    for k in a.human:
        np.testing.assert_array_equal(a.human[k], b.human[k])
    for k in a.robot:
        np.testing.assert_array_equal(a.robot[k], b.robot[k])
    assert a.meta == b.meta


def test_release_clips_load_and_validate(release_clips):
    assert len(release_clips) == 13
    for path in release_clips:
        assert validate_clip_file(path) == [], path.name
        clip = read_clip(path)
        assert clip.qpos.shape[2] == 19
        assert clip.contacts is not None and clip.contacts.names == list(SEGMENT_NAMES)
        assert clip.contacts.threshold == pytest.approx(0.005)
        assert len(clip.contacts.per_object) == clip.num_objects
        if path.name.startswith("arctic"):
            assert clip.is_articulated and clip.num_objects == 2
        if path.name.startswith("dexterhand"):
            assert clip.sides == ["left"]


def test_release_round_trip_is_exact(release_clips, tmp_path):
    for path in release_clips:
        clip = read_clip(path)
        out = write_clip(clip, tmp_path / path.name)
        _assert_clips_equal(clip, read_clip(out))


def test_written_file_has_release_layout(release_clips, tmp_path):
    """Every key and dtype of a release file is present, with the same dtype, in the file we write."""
    path = release_clips[0]
    out = write_clip(read_clip(path), tmp_path / "copy.h5")

    def datasets(f):
        found = {}
        f.visititems(lambda n, o: found.__setitem__(n, (o.shape, o.dtype)) if isinstance(o, h5py.Dataset) else None)
        return found

    with h5py.File(path) as a, h5py.File(out) as b:
        ours, theirs = datasets(b), datasets(a)
    for key, (shape, dtype) in theirs.items():
        assert key in ours, key
        assert ours[key][0] == shape, key
        assert ours[key][1].kind == dtype.kind and ours[key][1].itemsize == dtype.itemsize or dtype.kind == "S", key


def _synthetic_clip(T: int = 12, H: int = 2) -> Clip:
    rng = np.random.default_rng(0)
    qpos = np.zeros((T, H, 19), np.float32)
    qpos[:, :, 3] = 0.5  # joint4 within [-0.19, 3.93]
    flags = (rng.random((T, H, 15)) < 0.3).astype(np.uint8)
    points = np.where(flags[..., None] == 1, rng.normal(size=(T, H, 15, 3)), np.nan).astype(np.float32)
    box_v, box_f = box_mesh(0.04)
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (T, 1))
    trans = np.stack([np.linspace(0, 0.3, T), np.zeros(T), np.full(T, 0.04)], axis=1)
    objects = [
        ObjectTrack(trans, quat, box_v, box_f, "object/cube"),
        ObjectTrack(trans, quat, box_v * 0.5, box_f, "object/lid"),
    ]
    contacts = ContactSet(
        list(SEGMENT_NAMES),
        [ContactTrack(flags, points), ContactTrack(np.zeros_like(flags), np.full_like(points, np.nan))],
        0.005,
    )
    meta = ClipMeta(source_dataset="synthetic", sequence_id="s0_cube", frame_range=(10, 10 + T))
    clip = Clip(
        qpos=qpos,
        base_translation=np.array([[0, 0.4, 0], [0, -0.4, 0]][:H], np.float32),
        is_rhand=np.array([0, 1][:H], np.uint8),
        fps=np.full(H, 120.0),
        objects=objects,
        contacts=contacts,
        articulations={(0, 1): np.linspace(0, 1, T)},
        human={
            "0/keypoints": rng.normal(size=(T, 21, 3)).astype(np.float32),
            "vertex_segment": np.arange(778, dtype=np.int8) % 15,
        },
        robot={"joint_names": np.array([b"joint1", b"joint2"]), "diagnostics/tip_err_m": rng.random((T, H, 5))},
        meta=meta,
    )
    return clip.with_stage("test", {"alpha": 0.9, "path": "x"})


def test_extensions_round_trip_exactly(tmp_path):
    clip = _synthetic_clip()
    out = write_clip(clip, tmp_path / "ours.h5")
    assert validate_clip_file(out) == []
    back = read_clip(out)
    _assert_clips_equal(clip, back)
    assert back.meta.stages[0].name == "test" and back.meta.stages[0].params == {"alpha": 0.9, "path": "x"}
    assert back.meta.frame_range == (10, 22)


def test_write_is_atomic(tmp_path):
    """A failing write leaves neither a partial file nor a temporary file, and keeps an existing file."""
    clip = _synthetic_clip()
    target = write_clip(clip, tmp_path / "clip.h5")
    before = target.read_bytes()
    broken = dataclasses.replace(clip, robot={"bad": np.array([object()], dtype=object)})  # h5py cannot store this
    with pytest.raises(TypeError):
        write_clip(broken, target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.h5"]
    assert target.read_bytes() == before
