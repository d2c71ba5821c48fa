"""Segment contacts from MANO vertices on analytic geometry, the stage on whole clips, and the CLI."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

import contrack.contacts.segments as segments_mod
from contrack.cli import contacts_cmd
from contrack.contacts.segments import segment_contacts, world_to_object
from contrack.contacts.stage import annotate_clip
from contrack.core.errors import UserError
from contrack.datasets.clip import SEGMENT_NAMES, Clip, ClipMeta, ObjectTrack, read_clip, write_clip
from contrack.datasets.validate import validate_clip_file

V = 778
HALF = np.array([0.02, 0.03, 0.04])
FAR_LOCAL = np.array([0.5, 0.5, 0.5])  # 0.4+ m from the box: never in contact
SEG = {name: i for i, name in enumerate(SEGMENT_NAMES)}


def vertex_segment() -> np.ndarray:
    """Vertex k*10 .. k*10+9 belongs to segment k (k < 15); the rest is palm (-1)."""
    seg = np.full(V, -1, dtype=np.int8)
    seg[:150] = np.repeat(np.arange(15), 10)
    return seg


def first_vertex(segment: str) -> int:
    return SEG[segment] * 10


def box_track(T: int, seed: int, log_path: str = "object/box") -> ObjectTrack:
    rng = np.random.default_rng(seed)
    mesh = trimesh.creation.box(extents=2 * HALF)
    quats = Rotation.from_rotvec(rng.normal(size=(T, 3))).as_quat()  # xyzw, a different pose every frame
    trans = rng.uniform(-0.3, 0.3, size=(T, 3)) + [0.0, 0.0, 0.5]
    return ObjectTrack(trans, quats, mesh.vertices, mesh.faces, log_path)


def to_world(local: np.ndarray, track: ObjectTrack) -> np.ndarray:
    """(T, V, 3) object-frame points -> world, with the track's (float32) pose."""
    rot = Rotation.from_quat(track.orientations_xyzw.astype(np.float64)).as_matrix()
    return np.einsum("tij,tvj->tvi", rot, local) + track.translations.astype(np.float64)[:, None]


def make_clip(objects: list[ObjectTrack], hands_world: list[np.ndarray], fps: float = 120.0) -> Clip:
    T, H = len(hands_world[0]), len(hands_world)
    human = {f"{h}/vertices": v.astype(np.float32) for h, v in enumerate(hands_world)}
    human["vertex_segment"] = vertex_segment()
    return Clip(
        qpos=np.zeros((T, H, 19), np.float32),
        base_translation=np.array([[0.0, 0.4, 0.0], [0.0, -0.4, 0.0]][:H], np.float32),
        is_rhand=np.array([0, 1][:H], np.uint8),
        fps=np.full(H, fps, np.float32),
        objects=objects,
        human=human,
        meta=ClipMeta(source_dataset="test", sequence_id="analytic"),
    )


def test_world_to_object_inverts_the_pose():
    track = box_track(4, seed=0)
    local = np.random.default_rng(1).normal(size=(4, 7, 3))
    np.testing.assert_allclose(
        world_to_object(to_world(local, track), track.translations, track.orientations_xyzw), local, atol=1e-12
    )


def test_points_land_at_the_mean_of_contacting_vertices_in_object_frame():
    T = 3
    track = box_track(T, seed=3)
    local = np.tile(FAR_LOCAL, (T, V, 1))
    k = first_vertex("index_distal")
    # frame 0: index_distal has 3 vertices 4.9 mm outside +x, 1 vertex 4.9 mm inside, 1 vertex at 5.1 mm (out)
    x_in, x_inside, x_out = HALF[0] + 0.0049, HALF[0] - 0.0049, HALF[0] + 0.0051
    local[0, k : k + 5] = [
        [x_in, 0.001, 0.002],
        [x_in, -0.01, 0.02],
        [x_in, 0.015, -0.03],
        [x_inside, 0.0, 0.0],
        [x_out, 0.0, 0.0],
    ]
    # frame 0: a palm vertex in contact flags nothing
    local[0, 500] = [0.0, 0.0, HALF[2] + 0.001]
    # frame 1: thumb_proximal, one vertex 4.9 mm beyond the +y+z edge; index_distal 5.1 mm off -z only
    j = first_vertex("thumb_proximal")
    local[1, j] = [0.004, HALF[1], HALF[2]] + 0.0049 * np.array([0, 1, 1]) / np.sqrt(2)
    local[1, k] = [0.0, 0.0, -HALF[2] - 0.0051]
    # frame 2: nothing near
    hands = [to_world(local, track), to_world(np.tile(FAR_LOCAL, (T, V, 1)), track)]
    contacts = segment_contacts(hands, vertex_segment(), [track], threshold=0.005)
    assert contacts.names == list(SEGMENT_NAMES) and contacts.threshold == pytest.approx(0.005)
    (t,) = contacts.per_object
    assert t.is_contact.shape == (T, 2, 15) and t.is_contact.dtype == np.uint8
    assert t.points.shape == (T, 2, 15, 3) and t.points.dtype == np.float32
    expected = np.zeros((T, 2, 15), np.uint8)
    expected[0, 0, SEG["index_distal"]] = 1
    expected[1, 0, SEG["thumb_proximal"]] = 1
    np.testing.assert_array_equal(t.is_contact, expected)
    np.testing.assert_allclose(t.points[0, 0, SEG["index_distal"]], local[0, k : k + 4].mean(axis=0), rtol=0, atol=1e-7)
    np.testing.assert_allclose(t.points[1, 0, SEG["thumb_proximal"]], local[1, j], rtol=0, atol=1e-7)
    on = expected.astype(bool)
    assert np.isnan(t.points[~on]).all() and np.isfinite(t.points[on]).all()


def test_two_part_object_gets_separate_contact_sets():
    T = 2
    parts = [box_track(T, seed=10, log_path="object/part0"), box_track(T, seed=11, log_path="object/part1")]
    local0 = np.tile(FAR_LOCAL, (T, V, 1))  # positions in part 0's frame (frame 0 touches part 0)
    local1 = np.tile(FAR_LOCAL, (T, V, 1))  # positions in part 1's frame (frame 1 touches part 1)
    a, b = first_vertex("middle_middle"), first_vertex("ring_distal")
    local0[0, a] = [0.0, HALF[1] + 0.002, 0.0]
    local1[1, b] = [0.0, 0.0, -HALF[2] - 0.003]
    world = to_world(local0, parts[0])
    world[1] = to_world(local1, parts[1])[1]
    # the other part is far in each frame (its box is posed elsewhere): no vertex inside its box grown by 1 cm
    for t, other in ((0, parts[1]), (1, parts[0])):
        rel = world_to_object(world[t : t + 1], other.translations[t : t + 1], other.orientations_xyzw[t : t + 1])[0]
        assert not np.all(np.abs(rel) <= HALF + 0.01, axis=1).any()
    contacts = segment_contacts([world], vertex_segment(), parts)
    assert len(contacts.per_object) == 2 and contacts.log_paths == ["object/part0", "object/part1"]
    c0, c1 = contacts.per_object
    assert c0.is_contact[0, 0, SEG["middle_middle"]] == 1 and c0.is_contact.sum() == 1
    assert c1.is_contact[1, 0, SEG["ring_distal"]] == 1 and c1.is_contact.sum() == 1
    np.testing.assert_allclose(c0.points[0, 0, SEG["middle_middle"]], local0[0, a], atol=1e-7)
    np.testing.assert_allclose(c1.points[1, 0, SEG["ring_distal"]], local1[1, b], atol=1e-7)


def _random_hand_clip(T: int = 40, seed: int = 5) -> Clip:
    """Two hands, two parts: per frame a random half of the segments hug part 0's surface, the rest is far."""
    rng = np.random.default_rng(seed)
    parts = [box_track(T, seed=seed + 1, log_path="object/part0"), box_track(T, seed=seed + 2, log_path="object/part1")]
    seg = vertex_segment()
    hands = []
    for _ in range(2):
        surf, _ = trimesh.sample.sample_surface(
            trimesh.creation.box(extents=2 * HALF), T * V, seed=int(rng.integers(1 << 30))
        )
        near = rng.random((T, 16)) < 0.5  # per frame and segment (palm = last column)
        scale = np.where(near[:, seg], rng.uniform(0.9, 1.15, size=(T, V)), 20.0)
        hands.append(to_world(np.asarray(surf).reshape(T, V, 3) * scale[..., None], parts[0]))
    return make_clip(parts, hands)


def test_nan_rule_and_chunked_queries_agree(monkeypatch):
    clip = _random_hand_clip()
    verts = [clip.human["0/vertices"], clip.human["1/vertices"]]
    full = segment_contacts(verts, vertex_segment(), clip.objects)
    monkeypatch.setattr(segments_mod, "FRAME_CHUNK_POINTS", 3 * V + 5)  # several chunks of whole frames
    chunked = segment_contacts(verts, vertex_segment(), clip.objects)
    for a, b in zip(full.per_object, chunked.per_object):
        np.testing.assert_array_equal(a.is_contact, b.is_contact)
        np.testing.assert_array_equal(a.points, b.points)
        on = a.is_contact.astype(bool)
        assert np.isnan(a.points[~on]).all() and np.isfinite(a.points[on]).all()
    assert 0.2 < full.per_object[0].is_contact.mean() < 0.8  # the hands hug part 0


def test_stage_writes_valid_clip_with_links_and_provenance(tmp_path):
    clip, report = annotate_clip(_random_hand_clip())
    assert report.source == "mano" and report.pair_fps > 0
    path = write_clip(clip, tmp_path / "c.h5")
    assert validate_clip_file(path) == []
    back = read_clip(path)
    assert back.contacts.names == list(SEGMENT_NAMES) and back.contacts.threshold == pytest.approx(0.005)
    assert back.link_contacts.names[:3] == ["index_link1", "index_link2", "middle_link1"]
    assert back.link_contacts.per_object[0].is_contact.shape == (40, 2, 10)
    stage = back.meta.stages[-1]
    assert (
        stage.name == "contacts"
        and stage.params["source"] == "mano"
        and stage.params["threshold"] == pytest.approx(0.005)
    )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="contrack")
    sub = parser.add_subparsers(dest="command")
    contacts_cmd.register(sub)
    bench = sub.add_parser("bench").add_subparsers(dest="bench")
    contacts_cmd.register_bench(bench)
    return parser


def _run(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    return args.func(args)


def test_cli_in_place_and_out(tmp_path, capsys):
    src = write_clip(_random_hand_clip(T=12), tmp_path / "clip.h5")
    out = tmp_path / "sub" / "out.h5"
    assert _run(["contacts", str(src), "--out", str(out), "--threshold", "0.004"]) == 0
    text = capsys.readouterr().out
    assert "occupancy" in text and "frames/s per hand-object pair" in text and str(out) in text
    assert read_clip(src).contacts is None  # input untouched with --out
    assert read_clip(out).meta.stages[-1].params["threshold"] == pytest.approx(0.004)
    assert _run(["contacts", str(src), "--json"]) == 0  # in place
    summary = json.loads(capsys.readouterr().out)
    assert summary["source"] == "mano" and len(summary["segment_occupancy"]) == 2
    assert read_clip(src).link_contacts is not None
    assert [p.name for p in tmp_path.iterdir() if ".tmp" in p.name] == []


def test_bench_parser_defaults():
    args = _parser().parse_args(["bench", "contacts", "--json", "--frames", "5"])
    assert args.json and args.frames == 5 and args.threshold == 0.005


def test_user_errors_name_the_field(tmp_path):
    clip = _random_hand_clip(T=4)
    bare = Clip(clip.qpos, clip.base_translation, clip.is_rhand, clip.fps, clip.objects)
    with pytest.raises(UserError, match="human/<h>/vertices"):
        annotate_clip(bare)
    no_seg = Clip(
        clip.qpos,
        clip.base_translation,
        clip.is_rhand,
        clip.fps,
        clip.objects,
        human={k: v for k, v in clip.human.items() if k != "vertex_segment"},
    )
    with pytest.raises(UserError, match="human/vertex_segment"):
        annotate_clip(no_seg)
    one_hand = Clip(
        clip.qpos,
        clip.base_translation,
        clip.is_rhand,
        clip.fps,
        clip.objects,
        human={"0/vertices": clip.human["0/vertices"], "vertex_segment": vertex_segment()},
    )
    with pytest.raises(UserError, match="human/1/vertices"):
        annotate_clip(one_hand)
    with pytest.raises(UserError, match="--threshold"):
        annotate_clip(clip, threshold=-1.0)
    with pytest.raises(UserError, match="embodiment"):
        annotate_clip(clip, embodiment="shadow_hand")
    path = write_clip(bare, tmp_path / "bare.h5")
    with pytest.raises(UserError, match="bare.h5: human/<h>/vertices"):
        _run(["contacts", str(path)])


def test_bench_mesh_reports_exact_agreement_on_a_small_mesh():
    from contrack.contacts.bench import bench_mesh

    m = trimesh.creation.annulus(r_min=0.02, r_max=0.04, height=0.03, sections=8)
    r = bench_mesh(np.asarray(m.vertices), np.asarray(m.faces), frames=4, brute_frames=2, threshold=0.005)
    assert r["label_disagreements"] == 0 and r["distance_label_disagreements"] == 0
    assert r["max_abs_diff_m"] <= 1e-9 and r["fps_bvh"] > 0 and r["fps_bruteforce"] > 0
    assert 0 < r["contact_fraction"] < 1


def test_bench_without_shared_fails_with_one_clear_line(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTRACK_SHARED", str(tmp_path / "nowhere"))
    with pytest.raises(UserError, match="release clips not found"):
        _run(["bench", "contacts", "--json"])
