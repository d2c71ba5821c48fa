"""The synthetic GRAB / ARCTIC data: hand and object consistent, truth clean, CLI and atomic output."""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pytest
from _synth_data import arctic_dir, grab_dir, scratch
from scipy.spatial.transform import Rotation

from contrack.core.errors import UserError
from contrack.datasets.arctic import read_arctic
from contrack.datasets.grab import read_grab
from contrack.datasets.synth_common import CONTACT_THRESHOLD, Box, box_mesh
from contrack.datasets.synth_scenes import scene_lid
from contrack.human.mano import load_mano
from contrack.human.segments import SEGMENT_NAMES


def _truth(folder):
    truth = json.loads((folder / "synthetic_truth.json").read_text())
    with np.load(folder / "synthetic_truth.npz") as z:
        arrays = {k: z[k] for k in z.files}
    return truth, arrays


def _cli(argv):
    from contrack.cli.synth_cmd import register

    parser = argparse.ArgumentParser(prog="contrack")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.mark.parametrize("which", ["grab", "arctic"])
def test_truth_layout_and_cleanliness(which):
    folder = grab_dir() if which == "grab" else arctic_dir()
    truth, arrays = _truth(folder)
    assert truth["format"] == "contrack-synthetic-truth" and truth["contact_threshold_m"] == CONTACT_THRESHOLD
    assert len(truth["sequences"]) == (2 if which == "grab" else 1)
    for name, seq in truth["sequences"].items():
        assert (folder / seq["sequence"]).is_file()
        T = seq["frames"]
        assert seq["segment_names"] == list(SEGMENT_NAMES)
        touched = False
        for side, hand in seq["hands"].items():
            frames = np.asarray(hand["contact_frames"], dtype=int)
            assert set(hand["segments"]) <= set(SEGMENT_NAMES)
            dist = np.min(
                [arrays[f"{name}/{side}/object_{i}/segment_min_distance"] for i in range(len(seq["objects"]))], axis=0
            )
            assert dist.shape == (T, 15)
            listed = [SEGMENT_NAMES.index(s) for s in hand["segments"]]
            others = [s for s in range(15) if s not in listed]
            # Segments the truth does not list stay clearly away (margin >= 1 mm beyond the threshold) ...
            assert dist[:, others].min() > CONTACT_THRESHOLD + 0.001, f"{name} {side}"
            # ... and the listed ones touch in (nearly) every contact frame.
            if len(frames):
                touched = True
                assert (dist[frames][:, listed] < CONTACT_THRESHOLD).mean(axis=0).min() >= 0.9
            for grasp in hand["designed_grasps"]:
                a, b = grasp["frames"]
                d = arrays[f"{name}/{side}/object_{grasp['part']}/segment_min_distance"]
                pads = [SEGMENT_NAMES.index(s) for s in grasp["segments"]]
                assert np.abs(d[a:b][:, pads]).max() < 0.001, f"{name} {side}: pads off the surface"
                assert set(range(a, b)) <= set(frames.tolist())
            for part in hand["objects"].values():
                assert part["max_penetration_m"] < 0.001
        assert touched


def test_objects_move_with_the_holding_hand():
    m = read_grab("s1/cubesmall_pass_1", root=grab_dir(), with_vertices=False)
    obj = m.objects[0]
    R_o = Rotation.from_quat(obj.orientations_xyzw)
    for side, (a, b) in (("right", (70, 200)), ("left", (188, 295))):
        h = m.hand(side)
        rel_R = R_o[a:b].inv() * Rotation.from_matrix(h.wrist_rotation[a:b])
        rel_p = R_o[a:b].inv().apply(h.wrist_position[a:b] - obj.translations[a:b])
        assert (rel_R[0].inv() * rel_R).magnitude().max() < 1e-8
        assert np.abs(rel_p - rel_p[0]).max() < 1e-8
        assert np.linalg.norm(obj.translations[b - 1] - obj.translations[a]) > 0.05  # and it did move
    # In-hand: the object turns 90 deg about the pinch axis while the hand keeps still.
    m = read_grab("s1/cubesmall_inspect_1", root=grab_dir(), with_vertices=False)
    R_o = Rotation.from_quat(m.objects[0].orientations_xyzw)
    assert abs((R_o[150].inv() * R_o[250]).magnitude() - np.pi / 2) < 1e-6
    assert np.abs(m.hand("right").wrist_position[150:262] - m.hand("right").wrist_position[150]).max() < 1e-12
    end = m.objects[0].world_vertices(slice(330, 360))
    assert np.abs(end[:, :, 2].min(axis=1)).max() < 1e-6  # put down again, resting on the table
    # ARCTIC: the hand rides on the lid while it opens; the bottom stays on the ground.
    a = read_arctic("s01/box_use_01", root=arctic_dir(), with_vertices=False)
    bottom, top = a.objects
    R_t = Rotation.from_quat(top.orientations_xyzw)
    h = a.hand("right")
    rel = R_t[45:95].inv() * Rotation.from_matrix(h.wrist_rotation[45:95])
    assert (rel[0].inv() * rel).magnitude().max() < 1e-8
    assert a.articulations[(0, 1)].max() == pytest.approx(1.5)
    assert np.abs(bottom.world_vertices()[:, :, 2].min(axis=1)).max() < 1e-6


def test_generation_is_deterministic_and_seeded():
    a, b, c = scene_lid(0), scene_lid(0), scene_lid(1)
    np.testing.assert_array_equal(a.hands["right"].p, b.hands["right"].p)
    np.testing.assert_array_equal(a.hands["right"].theta, b.hands["right"].theta)
    assert np.abs(a.hands["right"].p - c.hands["right"].p).max() > 1e-4


def test_box_mesh_is_closed_and_outward():
    import trimesh

    v, f = box_mesh(np.array([0.03, 0.02, 0.01]), np.array([0.1, 0.0, 0.0]), 0.006)
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(0.06 * 0.04 * 0.02, rel=1e-9)
    assert np.abs(Box((0.03, 0.02, 0.01), (0.1, 0, 0)).sdf(v)).max() < 1e-12


def test_cli_mano_model_and_arctic(tmp_path):
    t0 = time.perf_counter()
    assert _cli(["synth", "mano-model", "--out", str(tmp_path / "models")]) == 0
    assert load_mano(tmp_path / "models", "left").side == "left"
    with pytest.raises(UserError, match="a MANO model file is already there"):
        _cli(["synth", "mano-model", "--out", str(tmp_path / "models")])
    assert _cli(["synth", "mano-model", "--out", str(tmp_path / "models"), "--force"]) == 0
    out = tmp_path / "arctic"
    assert _cli(["synth", "arctic", "--out", str(out), "--seed", "3"]) == 0
    assert json.loads((out / "synthetic_truth.json").read_text())["seed"] == 3
    assert read_arctic("s01/box_use_01", root=out, with_vertices=False).n_frames == 120
    assert time.perf_counter() - t0 < 60
    with pytest.raises(UserError, match="folder exists and is not empty"):
        _cli(["synth", "arctic", "--out", str(out)])
    with pytest.raises(UserError, match="--scenes: juggle"):
        _cli(["synth", "grab", "--out", str(tmp_path / "g"), "--scenes", "juggle"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arctic", "models"]  # no temporary leftovers


def test_interrupted_generation_leaves_nothing(monkeypatch):
    import contrack.datasets.synth_grab as sg

    def boom(folder, seed=0, scenes=(), sequences=None):
        (folder / "grab").mkdir()
        (folder / "grab" / "half.npz").write_bytes(b"partial")
        raise RuntimeError("interrupted")

    monkeypatch.setattr(sg, "build_grab", boom)
    parent = scratch()
    with pytest.raises(RuntimeError):
        sg.write_grab(parent / "out")
    assert list(parent.iterdir()) == []
