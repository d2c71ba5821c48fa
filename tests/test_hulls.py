"""Convex decomposition of object meshes and its on-disk cache."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from contrack.datasets import hulls
from contrack.datasets.hulls import HullConfig
from contrack.datasets.toy import box_mesh


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTRACK_CACHE", str(tmp_path))
    return tmp_path / "hulls"


def test_convex_mesh_is_one_hull_without_coacd(cache, monkeypatch):
    v, f = box_mesh(0.04)
    monkeypatch.setitem(__import__("sys").modules, "coacd", None)  # importing coacd would fail
    out = hulls.convex_hulls(v, f)
    assert len(out) == 1
    assert trimesh.Trimesh(*out[0]).volume == pytest.approx(0.08**3, rel=1e-6)


def test_cache_hit_skips_the_decomposition(cache, monkeypatch):
    v, f = box_mesh(0.03)
    first = hulls.convex_hulls(v, f)
    files = list(cache.glob("*.npz"))
    assert len(files) == 1 and files[0].stem == hulls.mesh_key(v, f, HullConfig())

    def boom(*_a, **_k):
        raise AssertionError("decompose called on a cache hit")

    monkeypatch.setattr(hulls, "decompose", boom)
    second = hulls.convex_hulls(v, f)
    assert len(second) == len(first)
    for (v1, f1), (v2, f2) in zip(first, second):
        np.testing.assert_array_equal(v1, v2)
        np.testing.assert_array_equal(f1, f2)
    # another parameter set is another key
    assert hulls.mesh_key(v, f, HullConfig(max_hulls=4)) != files[0].stem


def test_non_convex_mesh_goes_through_coacd(cache):
    v, f = box_mesh(0.02)
    v2 = v + np.array([0.1, 0.0, 0.0], np.float32)  # two separate boxes: far from convex
    verts = np.concatenate([v, v2])
    faces = np.concatenate([f, f + 8])
    out = hulls.convex_hulls(verts, faces, HullConfig(mcts_iterations=20, resolution=500))
    assert 2 <= len(out) <= 8
    total = sum(trimesh.Trimesh(*h).volume for h in out)
    assert total == pytest.approx(2 * 0.04**3, rel=0.25)


def test_convexity_test_checks_genus_and_winding():
    """A ring is never convex, even when faces wound the wrong way make its volume exceed its hull's
    (the DexterHand Ring_00 mesh); a box with flipped faces is still convex."""
    ring = trimesh.creation.torus(major_radius=0.05, minor_radius=0.01, major_sections=32, minor_sections=16)
    assert ring.euler_number == 0
    flipped = ring.copy()
    flipped.faces[: len(flipped.faces) // 2] = flipped.faces[: len(flipped.faces) // 2, ::-1]
    assert not hulls.is_convex(ring, 0.02)
    assert not hulls.is_convex(flipped, 0.02)
    v, f = box_mesh(0.04)
    box = trimesh.Trimesh(v, f, process=False)
    box.faces[:3] = box.faces[:3, ::-1]
    assert abs(box.volume - 0.08**3) > 1e-6  # the raw volume is wrong ...
    assert hulls.is_convex(box, 0.02)  # ... but the test orients the faces first
