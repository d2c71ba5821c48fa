"""Our MANO layer pinned on known answers, on the generated MANO-format model (and a chumpy pickle)."""

from __future__ import annotations

import pickle
import sys
import types

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from scipy.spatial.transform import Rotation

from contrack.core.errors import UserError
from contrack.human.mano import (
    KEYPOINT_NAMES,
    MANO_FROM_OPENPOSE,
    OPENPOSE_FROM_MANO,
    PARENTS,
    TIP_VERTEX_IDS,
    fix_left_shapedirs,
    load_mano,
    load_mano_pickle,
    mano_forward,
    mano_model_from_dict,
)
from contrack.human.segments import SEGMENT_NAMES, segment_vertex_ids, vertex_segments
from contrack.human.synthetic_mano import (
    PAD_VERTEX_IDS,
    dof_basis,
    generate_mano_dicts,
    synthetic_mano,
    write_mano_model,
)

MIRROR = np.array([-1.0, 1.0, 1.0])


@pytest.fixture(scope="module")
def right():
    return synthetic_mano("right")


@pytest.fixture(scope="module")
def left():
    return synthetic_mano("left")


def _subtree(j: int) -> list[int]:
    out = [j]
    for k in range(16):
        if k not in out and PARENTS[k] in out:
            out.append(k)
    return out


def _reference_lbs(model, go, hand_full, betas, transl):
    """Per-frame loop implementation written out from the MANO equations (for cross-checking)."""
    v = model.v_template + np.tensordot(model.shapedirs, betas, axes=([2], [0]))
    J = model.J_regressor @ v
    rots = [Rotation.from_rotvec(go).as_matrix()] + [
        Rotation.from_rotvec(hand_full[3 * i : 3 * i + 3]).as_matrix() for i in range(15)
    ]
    feat = np.concatenate([(r - np.eye(3)).ravel() for r in rots[1:]])
    v = v + np.tensordot(model.posedirs, feat, axes=([2], [0]))
    G = [None] * 16
    for j in range(16):
        local = np.eye(4)
        local[:3, :3] = rots[j]
        local[:3, 3] = J[j] - (J[PARENTS[j]] if j else 0.0)
        G[j] = local if j == 0 else G[PARENTS[j]] @ local
    out = np.zeros_like(v)
    for i in range(len(v)):
        T = sum(model.weights[i, j] * (G[j] @ np.r_[np.c_[np.eye(3), -J[j]], [[0, 0, 0, 1]]]) for j in range(16))
        out[i] = (T @ np.r_[v[i], 1.0])[:3]
    return out + transl, np.array([g[:3, 3] for g in G]) + transl


def test_generated_model_layout():
    d = generate_mano_dicts(0)
    for side in ("right", "left"):
        m = d[side]
        assert m["v_template"].shape == (778, 3) and m["v_template"].dtype == np.float64
        assert m["f"].shape == (1538, 3) and m["f"].dtype == np.uint32
        assert m["weights"].shape == (778, 16)
        assert sp.issparse(m["J_regressor"]) and m["J_regressor"].shape == (16, 778)
        assert m["kintree_table"].shape == (2, 16)
        assert m["shapedirs"].shape == (778, 3, 10) and m["posedirs"].shape == (778, 3, 135)
        assert m["hands_components"].shape == (45, 45) and m["hands_mean"].shape == (45,)
        assert m["hands_coeffs"].shape == (1554, 45) and m["J"].shape == (16, 3)
        np.testing.assert_allclose(m["weights"].sum(1), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(m["J_regressor"].sum(1)).ravel(), 1.0, atol=1e-12)
        C = m["hands_components"]
        np.testing.assert_allclose(C @ C.T, np.eye(45), atol=1e-12)
        # A manifold disk: one 16-vertex boundary (the wrist), consistent outward winding.
        mesh = trimesh.Trimesh(m["v_template"], m["f"], process=False)
        assert mesh.is_winding_consistent and mesh.euler_number == 1
        edges, counts = np.unique(np.sort(mesh.edges, axis=1), axis=0, return_counts=True)
        assert set(counts.tolist()) == {1, 2} and len(np.unique(edges[counts == 1])) == 16
        assert abs(np.abs(m["shapedirs"]).max()) < 0.01 and 0 < np.abs(m["posedirs"]).max() < 0.01
    assert (
        generate_mano_dicts(0)["right"]["v_template"].tobytes() == d["right"]["v_template"].tobytes()
    )  # deterministic


def test_zero_pose_is_template(right):
    out = mano_forward(right, flat_hand_mean=True)
    np.testing.assert_allclose(out.vertices[0], right.v_template, atol=1e-12)
    np.testing.assert_allclose(out.joints[0], right.J_regressor @ right.v_template, atol=1e-12)
    # Without the flat mean, a pose of -hands_mean is the zero pose.
    out2 = mano_forward(right, hand_pose=-right.hands_mean[None], flat_hand_mean=False)
    np.testing.assert_allclose(out2.vertices[0], right.v_template, atol=1e-12)


@pytest.mark.parametrize("joint", [1, 5, 9, 13, 15])
def test_single_joint_rotation_moves_only_its_subtree(right, joint):
    rotvec = np.array([0.3, -0.5, 0.8])
    pose = np.zeros(45)
    pose[3 * (joint - 1) : 3 * joint] = rotvec
    out = mano_forward(right, hand_pose=pose[None], flat_hand_mean=True)
    v, J = right.v_template, right.J_regressor @ right.v_template
    sub = _subtree(joint)
    w_sub = right.weights[:, sub].sum(axis=1)
    full, none = w_sub > 1 - 1e-12, w_sub < 1e-12
    assert full.sum() > 10 and none.sum() > 100
    R = Rotation.from_rotvec(rotvec).as_matrix()
    expected = (v[full] - J[joint]) @ R.T + J[joint]
    np.testing.assert_allclose(out.vertices[0, full], expected, atol=1e-12)
    np.testing.assert_allclose(out.vertices[0, none], v[none], atol=1e-12)
    others = [k for k in range(16) if k not in sub]
    np.testing.assert_allclose(out.joints[0, others], J[others], atol=1e-12)
    np.testing.assert_allclose(out.joints[0, sub], (J[sub] - J[joint]) @ R.T + J[joint], atol=1e-12)


def test_global_orient_pivots_about_the_rest_wrist(right):
    rv, t = np.array([0.4, 1.1, -0.7]), np.array([0.1, -0.2, 0.3])
    out = mano_forward(right, global_orient=rv, transl=t, flat_hand_mean=True)
    J0 = right.J_regressor[0] @ right.v_template
    R = Rotation.from_rotvec(rv).as_matrix()
    np.testing.assert_allclose(out.vertices[0], (right.v_template - J0) @ R.T + J0 + t, atol=1e-12)
    np.testing.assert_allclose(out.wrist_position[0], J0 + t, atol=1e-12)
    np.testing.assert_allclose(out.wrist_rotation[0], R, atol=1e-12)


def test_matches_per_frame_reference(right):
    rng = np.random.default_rng(3)
    go, pose, betas, tr = (
        rng.normal(size=(3, 3)),
        rng.normal(0, 0.5, (3, 45)),
        rng.normal(size=(3, 10)),
        rng.normal(0, 0.1, (3, 3)),
    )
    out = mano_forward(right, global_orient=go, hand_pose=pose, betas=betas, transl=tr, flat_hand_mean=False)
    for t in range(3):
        v_ref, j_ref = _reference_lbs(right, go[t], pose[t] + right.hands_mean, betas[t], tr[t])
        np.testing.assert_allclose(out.vertices[t], v_ref, atol=1e-12)
        np.testing.assert_allclose(out.joints[t], j_ref, atol=1e-12)


@pytest.mark.parametrize("flat", [True, False])
def test_pca_pose_equals_full_pose(right, flat):
    rng = np.random.default_rng(1)
    coeffs = rng.normal(0, 1.0, (4, 24))
    go = rng.normal(0, 0.5, (4, 3))
    pca = mano_forward(right, global_orient=go, hand_pose=coeffs, flat_hand_mean=flat)
    full = mano_forward(right, global_orient=go, hand_pose=coeffs @ right.hands_components[:24], flat_hand_mean=flat)
    np.testing.assert_allclose(pca.vertices, full.vertices, atol=1e-12)
    np.testing.assert_allclose(pca.full_pose, full.full_pose, atol=1e-12)
    # The 24 components span the model's anatomical DOFs exactly.
    D = dof_basis("right")
    np.testing.assert_allclose((D @ right.hands_components[:24].T) @ right.hands_components[:24], D, atol=1e-12)


def test_left_right_mirror_consistency(right, left):
    rng = np.random.default_rng(2)
    T = 5
    go, pose, tr = rng.normal(0, 0.7, (T, 3)), rng.normal(0, 0.5, (T, 45)), rng.normal(0, 0.1, (T, 3))
    betas = rng.normal(0, 1.0, (T, 10))
    mirror_aa = lambda a: (a.reshape(T, -1, 3) * np.array([1.0, -1.0, -1.0])).reshape(a.shape)  # noqa: E731
    left_fixed = fix_left_shapedirs(left, right)
    for flat in (True, False):
        r = mano_forward(right, global_orient=go, hand_pose=pose, betas=betas, transl=tr, flat_hand_mean=flat)
        lo = mano_forward(
            left_fixed,
            global_orient=mirror_aa(go),
            hand_pose=mirror_aa(pose),
            betas=betas,
            transl=tr * MIRROR,
            flat_hand_mean=flat,
        )
        np.testing.assert_allclose(lo.vertices, r.vertices * MIRROR, atol=1e-12)
        np.testing.assert_allclose(lo.keypoints, r.keypoints * MIRROR, atol=1e-12)
    # PCA coefficients mean the mirrored pose on the left model.
    c = rng.normal(size=(T, 12))
    r = mano_forward(right, hand_pose=c, flat_hand_mean=False)
    lo = mano_forward(left, hand_pose=c, flat_hand_mean=False)
    np.testing.assert_allclose(lo.vertices, r.vertices * MIRROR, atol=1e-12)
    # Without the fix, betas are not mirrored (the released MANO_LEFT quirk, reproduced by the model).
    raw = mano_forward(left, betas=betas[:1], flat_hand_mean=True).vertices
    assert np.abs(raw - mano_forward(right, betas=betas[:1], flat_hand_mean=True).vertices * MIRROR).max() > 1e-4
    # The guard flips only the buggy file: a second application with the guard is a no-op.
    assert fix_left_shapedirs(left_fixed, right) is left_fixed
    assert fix_left_shapedirs(right, right) is right


def test_keypoints_and_orders(right):
    out = mano_forward(right, hand_pose=np.full((1, 45), 0.1), flat_hand_mean=True)
    assert out.keypoints.shape == (1, 21, 3) and len(KEYPOINT_NAMES) == 21
    np.testing.assert_array_equal(out.keypoints[0, 16:], out.vertices[0, list(TIP_VERTEX_IDS)])
    np.testing.assert_array_equal(out.keypoints[0, :16], out.joints[0])
    assert sorted(OPENPOSE_FROM_MANO) == list(range(21))
    op = out.keypoints[:, list(OPENPOSE_FROM_MANO)]
    np.testing.assert_array_equal(op[:, list(MANO_FROM_OPENPOSE)], out.keypoints)
    assert [KEYPOINT_NAMES[i] for i in OPENPOSE_FROM_MANO[:5]] == ["wrist", "thumb1", "thumb2", "thumb3", "thumb_tip"]
    # The tip vertices are the fingertip apexes: the farthest vertex of each distal segment from its joint.
    seg = vertex_segments(right)
    J = right.J_regressor @ right.v_template
    for tip, distal in zip(TIP_VERTEX_IDS, (15, 3, 6, 12, 9)):
        ids = np.flatnonzero(seg == distal - 1)
        far = ids[np.argmax(np.linalg.norm(right.v_template[ids] - J[distal], axis=1))]
        assert tip == far
    for pad, distal in zip(PAD_VERTEX_IDS, (15, 3, 6, 12, 9)):
        assert seg[pad] == distal - 1


def test_segments(right):
    assert SEGMENT_NAMES[:3] == ("index_proximal", "index_middle", "index_distal")
    assert SEGMENT_NAMES[6:12] == (
        "pinky_proximal",
        "pinky_middle",
        "pinky_distal",
        "ring_proximal",
        "ring_middle",
        "ring_distal",
    )
    seg = vertex_segments(right)
    assert seg.shape == (778,) and seg.min() == -1 and seg.max() == 14
    groups = segment_vertex_ids(right)
    assert all(len(g) >= 8 for g in groups)
    assert (seg == -1).sum() > 150  # palm / back of the hand


class _FakeCh:
    """Pickles like a chumpy ``Ch``: class ``chumpy.ch.Ch``, state a dict holding ``x`` and bookkeeping."""

    def __init__(self, x):
        self.x = np.asarray(x)
        self._dirty_vars = set()
        self._itr = None

    def __getstate__(self):
        return dict(self.__dict__)


def test_load_pickle_with_chumpy_objects_without_chumpy(tmp_path, monkeypatch):
    data = generate_mano_dicts(0)["right"]
    fake_pkg, fake_ch = types.ModuleType("chumpy"), types.ModuleType("chumpy.ch")
    _FakeCh.__module__, _FakeCh.__qualname__, _FakeCh.__name__ = "chumpy.ch", "Ch", "Ch"
    fake_ch.Ch = _FakeCh
    monkeypatch.setitem(sys.modules, "chumpy", fake_pkg)
    monkeypatch.setitem(sys.modules, "chumpy.ch", fake_ch)
    chumpified = dict(data)
    for key in ("v_template", "shapedirs", "weights", "J", "hands_components", "hands_mean"):
        chumpified[key] = _FakeCh(data[key])
    path = tmp_path / "MANO_RIGHT.pkl"
    with path.open("wb") as fh:
        pickle.dump(chumpified, fh, protocol=2)
    assert b"chumpy.ch" in path.read_bytes()
    # chumpy not importable from here on
    monkeypatch.setitem(sys.modules, "chumpy", None)
    monkeypatch.setitem(sys.modules, "chumpy.ch", None)
    with pytest.raises(ImportError):
        import chumpy  # noqa: F401
    raw = load_mano_pickle(path)
    assert isinstance(raw["shapedirs"], np.ndarray) and isinstance(raw["J_regressor"], np.ndarray)
    model = load_mano(path)
    assert model.side == "right"
    np.testing.assert_array_equal(model.shapedirs, data["shapedirs"])
    np.testing.assert_array_equal(model.J_regressor, data["J_regressor"].toarray())
    out = mano_forward(model, hand_pose=np.ones((1, 6)), flat_hand_mean=False)
    ref = mano_forward(synthetic_mano("right"), hand_pose=np.ones((1, 6)), flat_hand_mean=False)
    np.testing.assert_allclose(out.vertices, ref.vertices, atol=1e-12)


def test_plain_pickle_round_trip_and_folder_lookup(tmp_path):
    write_mano_model(tmp_path / "mano")
    for location in (tmp_path / "mano", tmp_path):
        left = load_mano(location, "left")
        assert left.side == "left" and left.path.name == "MANO_LEFT.pkl"
    np.testing.assert_array_equal(
        load_mano(tmp_path / "mano" / "MANO_RIGHT.pkl").v_template, synthetic_mano("right").v_template
    )


def test_bad_model_files(tmp_path):
    with pytest.raises(UserError, match="MANO_RIGHT.pkl.*not found"):
        load_mano(tmp_path, "right")
    with pytest.raises(UserError, match="not found"):
        load_mano(tmp_path / "MANO_RIGHT.pkl")
    bad = dict(generate_mano_dicts(0)["right"])
    bad["v_template"] = bad["v_template"][:700]
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(pickle.dumps(bad, protocol=2))
    with pytest.raises(UserError, match=r"v_template: shape \(700, 3\) \(expected \(778, 3\)\)"):
        load_mano(path)
    bad["v_template"] = generate_mano_dicts(0)["right"]["v_template"]
    del bad["posedirs"]
    with pytest.raises(UserError, match="posedirs: missing"):
        mano_model_from_dict(bad, "right", path)
    path.write_bytes(b"not a pickle")
    with pytest.raises(UserError, match="a text file, not a pickle"):
        load_mano(path)


def test_batches_across_chunks(right):
    rng = np.random.default_rng(5)
    T = 600
    go, pose, betas, tr = (
        rng.normal(size=(T, 3)),
        rng.normal(0, 0.4, (T, 45)),
        rng.normal(size=(T, 10)),
        rng.normal(0, 0.1, (T, 3)),
    )
    out = mano_forward(right, global_orient=go, hand_pose=pose, betas=betas, transl=tr, flat_hand_mean=True, chunk=256)
    for t in (0, 255, 256, 599):
        one = mano_forward(
            right, global_orient=go[t], hand_pose=pose[t], betas=betas[t], transl=tr[t], flat_hand_mean=True
        )
        np.testing.assert_allclose(out.vertices[t], one.vertices[0], atol=1e-12)
        np.testing.assert_allclose(out.joint_rotations[t], one.joint_rotations[0], atol=1e-12)
    shared = mano_forward(
        right, hand_pose=pose[:3], betas=betas[0], v_template=right.v_template * 1.01, flat_hand_mean=True
    )
    one = mano_forward(
        right, hand_pose=pose[2], betas=betas[0], v_template=right.v_template * 1.01, flat_hand_mean=True
    )
    np.testing.assert_allclose(shared.vertices[2], one.vertices[0], atol=1e-12)
