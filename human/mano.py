"""MANO hand model: loading the model files and the forward pass (our own implementation).

The MANO layer maps shape, pose and translation to a posed hand mesh. Written from the published math
(linear blend skinning with shape and pose blend shapes); no code from smplx or manopth.

Loading
    :func:`load_mano` reads ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``. The licensed files hold chumpy objects
    (``shapedirs`` and friends) and a scipy sparse ``J_regressor``; they are unpickled **without chumpy** by
    :mod:`contrack.core.safe_pickle`, which maps every chumpy class to a small stand-in that keeps the pickled
    array data and refuses any other global (no code from the file runs). Plain-numpy pickles (such as the
    generated model of :mod:`contrack.human.synthetic_mano`) load the same way.

Forward pass (:func:`mano_forward`), vectorised over frames ``T``:

1. hand pose: PCA coefficients ``c`` (n < 45, or ``use_pca=True``) give ``c @ hands_components[:n]``;
   a full pose is 15 axis-angle vectors (45 values). Unless ``flat_hand_mean`` the model's ``hands_mean``
   is added (the smplx / manopth convention).
2. shape: ``v_shaped = v_template + shapedirs . betas`` (``v_template`` may be a personal template).
3. rest joints ``J = J_regressor @ v_shaped`` (16).
4. pose blend shapes: ``v_posed = v_shaped + posedirs . vec(R_1..15 - I)`` (135 values, row-major).
5. kinematic chain: ``G_i = G_parent(i) [R_i | J_i - J_parent(i)]``, root ``[R_0 | J_0]``: the global
   rotation pivots about the rest wrist joint, not the origin.
6. skinning: ``v = sum_j w_vj (G_j [v_posed - J_j; 1])`` and ``+ transl`` on vertices and joints.

Keypoints (21): the 16 MANO joints, then the fingertips thumb, index, middle, ring, pinky taken at the
tip vertices (:data:`TIP_VERTEX_IDS`, the smplx / ARCTIC convention 744, 320, 443, 554, 671). The MANO
joint order is wrist; index 1-3; middle 1-3; pinky 1-3; ring 1-3; thumb 1-3 (1 = proximal joint).
:data:`OPENPOSE_FROM_MANO` reorders our 21 keypoints into the common OpenPose hand order.

Left-hand shape fix: the released ``MANO_LEFT.pkl`` has the x-component of ``shapedirs`` with the sign of
the right model, so equal betas do not give mirrored shapes (smplx issue 48). :func:`fix_left_shapedirs`
flips it (guarded as in common practice); apply it only for data fitted with the fix (ARCTIC was not).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from contrack.core.errors import UserError, field_error
from contrack.core.safe_pickle import load_pickle, plain_value

Side = Literal["left", "right"]

N_VERTICES = 778
N_FACES = 1538
N_MANO_JOINTS = 16
N_KEYPOINTS = 21
N_BETAS = 10
N_POSE = 45

# Three joints per finger and row (the formatter would put each name on a line of its own).
# fmt: off
JOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "index1", "index2", "index3",
    "middle1", "middle2", "middle3",
    "pinky1", "pinky2", "pinky3",
    "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
)
"""MANO joints (1 = proximal joint of the finger: MCP, or CMC for the thumb)."""
# fmt: on

PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)
"""Parent of each MANO joint (-1 for the wrist)."""

TIP_NAMES: tuple[str, ...] = ("thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip")

KEYPOINT_NAMES: tuple[str, ...] = JOINT_NAMES + TIP_NAMES
"""Our 21 keypoints: the 16 MANO joints, then the five fingertips (thumb, index, middle, ring, pinky)."""

TIP_VERTEX_IDS: tuple[int, ...] = (744, 320, 443, 554, 671)
"""Fingertip vertices (thumb, index, middle, ring, pinky): the smplx ``vertex_ids['mano']`` convention,
also used by ARCTIC's 21 joints."""

TIP_VERTEX_IDS_MANOPTH: tuple[int, ...] = (745, 317, 444, 556, 673)
"""manopth's (right-hand) fingertip vertices, for comparison with data made with manopth."""

OPENPOSE_FROM_MANO: tuple[int, ...] = (0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20)
"""``openpose[k] = ours[OPENPOSE_FROM_MANO[k]]``: OpenPose order is wrist, then thumb, index, middle,
ring, pinky, each from the proximal joint to the tip."""

MANO_FROM_OPENPOSE: tuple[int, ...] = tuple(int(i) for i in np.argsort(OPENPOSE_FROM_MANO))
"""Inverse of :data:`OPENPOSE_FROM_MANO`: ``ours[k] = openpose[MANO_FROM_OPENPOSE[k]]``."""

_REQUIRED_SHAPES: dict[str, tuple[int, ...]] = {
    "v_template": (N_VERTICES, 3),
    "f": (-1, 3),
    "weights": (N_VERTICES, N_MANO_JOINTS),
    "J_regressor": (N_MANO_JOINTS, N_VERTICES),
    "kintree_table": (2, N_MANO_JOINTS),
    "shapedirs": (N_VERTICES, 3, -1),
    "posedirs": (N_VERTICES, 3, 9 * (N_MANO_JOINTS - 1)),
    "hands_components": (-1, N_POSE),
    "hands_mean": (N_POSE,),
}


# ---------------------------------------------------------------------------------------------------------
# Loading without chumpy (and without running code from the file)


def _to_plain(value: Any) -> Any:
    value = plain_value(value)
    if hasattr(value, "toarray") and callable(value.toarray):  # a real scipy sparse matrix
        return np.asarray(value.toarray())
    return value


def load_mano_pickle(path: str | Path) -> dict[str, Any]:
    """Unpickle a MANO model file into a dict of numpy arrays (and strings), without chumpy.

    The pickle goes through :mod:`contrack.core.safe_pickle` (numpy, scipy.sparse and chumpy classes only;
    anything else is refused before it runs). Chumpy objects become their arrays, scipy sparse matrices
    become dense arrays.
    """
    path = Path(path)
    if not path.is_file():
        raise field_error(
            path, "file", "MANO model file not found", "MANO_RIGHT.pkl / MANO_LEFT.pkl from the MANO site"
        )
    raw = load_pickle(path, expected="a MANO model pickle")
    if not isinstance(raw, dict):
        raise field_error(path, "file", f"holds a {type(raw).__name__}", "a dict of MANO arrays")
    out: dict[str, Any] = {}
    for key, value in raw.items():
        try:
            out[str(key)] = _to_plain(value)
        except ValueError as exc:
            if str(key) in _REQUIRED_SHAPES:
                raise field_error(path, str(key), str(exc), "an array (or a chumpy Ch holding one)") from None
            out[str(key)] = None  # an optional entry we cannot evaluate without chumpy
    return out


# ---------------------------------------------------------------------------------------------------------
# The model


@dataclass(frozen=True, eq=False)
class ManoModel:
    """A MANO hand model (all arrays float64 / int64).

    Attributes:
        side: ``"left"`` or ``"right"``.
        v_template: (778, 3) template vertices (m).
        faces: (1538, 3) triangle vertex indices.
        weights: (778, 16) skinning weights.
        J_regressor: (16, 778) dense joint regressor.
        parents: (16,) parent joint index, -1 for the root.
        shapedirs: (778, 3, B) shape blend shapes (B = 10 for MANO).
        posedirs: (778, 3, 135) pose blend shapes over ``vec(R_j - I)``, j = 1..15.
        hands_components: (C, 45) PCA basis of the hand pose, one component per row.
        hands_mean: (45,) mean hand pose (axis-angle).
        path: the file it was loaded from, if any.
        tip_vertex_ids: (5,) fingertip vertices (thumb, index, middle, ring, pinky).
    """

    side: Side
    v_template: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    J_regressor: np.ndarray
    parents: np.ndarray
    shapedirs: np.ndarray
    posedirs: np.ndarray
    hands_components: np.ndarray
    hands_mean: np.ndarray
    path: Path | None = None
    tip_vertex_ids: tuple[int, ...] = TIP_VERTEX_IDS
    extras: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def is_right(self) -> bool:
        return self.side == "right"

    def rest_joints(self, betas: np.ndarray | None = None, v_template: np.ndarray | None = None) -> np.ndarray:
        """Rest-pose joints (16, 3) for one shape (betas or a personal template)."""
        return self.J_regressor @ self.shaped_template(betas, v_template)

    def shaped_template(self, betas: np.ndarray | None = None, v_template: np.ndarray | None = None) -> np.ndarray:
        """``v_template + shapedirs . betas`` for one shape, (778, 3)."""
        vt = self.v_template if v_template is None else np.asarray(v_template, np.float64)
        if betas is None:
            return vt.copy()
        b = np.asarray(betas, np.float64).reshape(-1)
        return vt + self.shapedirs[..., : b.size] @ b

    def forward(self, **kwargs: Any) -> ManoOutput:
        """Shorthand for :func:`mano_forward` with this model."""
        return mano_forward(self, **kwargs)


def _side_from_name(path: Path) -> Side | None:
    name = path.name.upper()
    if "LEFT" in name:
        return "left"
    if "RIGHT" in name:
        return "right"
    return None


def _check_shape(path: Path, key: str, arr: np.ndarray, expected: tuple[int, ...]) -> None:
    ok = arr.ndim == len(expected) and all(e < 0 or e == s for e, s in zip(expected, arr.shape))
    if not ok:
        pretty = "(" + ", ".join("N" if e < 0 else str(e) for e in expected) + ")"
        raise field_error(path, key, f"shape {tuple(arr.shape)}", pretty)


def mano_model_from_dict(data: dict[str, Any], side: Side, path: str | Path | None = None) -> ManoModel:
    """Build a :class:`ManoModel` from the dict of a MANO pickle, checking every key and shape."""
    where = Path(path) if path is not None else Path("<MANO model>")
    arrays: dict[str, np.ndarray] = {}
    for key, expected in _REQUIRED_SHAPES.items():
        if key not in data:
            raise field_error(where, key, "missing", "a MANO model pickle with " + ", ".join(_REQUIRED_SHAPES))
        try:
            arr = np.asarray(_to_plain(data[key]))
        except Exception:  # noqa: BLE001 - any unconvertible object
            raise field_error(where, key, f"not an array ({type(data[key]).__name__})", "a numeric array") from None
        _check_shape(where, key, arr, expected)
        if not np.issubdtype(arr.dtype, np.number):
            raise field_error(where, key, f"dtype {arr.dtype}", "numeric")
        arrays[key] = arr
    parents = arrays["kintree_table"][0].astype(np.int64)
    parents[0] = -1
    if tuple(parents.tolist()) != PARENTS:
        raise field_error(where, "kintree_table", f"parents {parents.tolist()}", f"the MANO tree {list(PARENTS)}")
    faces = arrays["f"].astype(np.int64)
    if faces.min() < 0 or faces.max() >= N_VERTICES:
        raise field_error(where, "f", "vertex index out of range", f"0..{N_VERTICES - 1}")
    extras = {k: v for k, v in data.items() if k not in _REQUIRED_SHAPES}
    return ManoModel(
        side=side,
        v_template=arrays["v_template"].astype(np.float64),
        faces=faces,
        weights=arrays["weights"].astype(np.float64),
        J_regressor=arrays["J_regressor"].astype(np.float64),
        parents=parents,
        shapedirs=arrays["shapedirs"].astype(np.float64),
        posedirs=arrays["posedirs"].astype(np.float64),
        hands_components=arrays["hands_components"].astype(np.float64),
        hands_mean=arrays["hands_mean"].astype(np.float64).reshape(N_POSE),
        path=Path(path) if path is not None else None,
        extras=extras,
    )


def find_mano_file(location: str | Path, side: Side) -> Path:
    """The ``MANO_{RIGHT,LEFT}.pkl`` file for ``side`` at ``location``.

    ``location`` may be the file itself, a folder holding it, or a folder with a ``mano/`` or
    ``models/`` subfolder holding it (the smplx and MANO-download layouts).
    """
    location = Path(location)
    name = f"MANO_{side.upper()}.pkl"
    if location.is_file():
        return location
    candidates = [
        location / name,
        location / "mano" / name,
        location / "models" / name,
        location / "models" / "mano" / name,
    ]
    for cand in candidates:
        if cand.is_file():
            return cand
    raise field_error(
        location, name, "MANO model file not found", f"{name} in this folder or its mano/ or models/ subfolder"
    )


def load_mano(location: str | Path, side: Side | None = None, *, fix_left_shapedirs: bool = False) -> ManoModel:
    """Load a MANO model from a ``.pkl`` file or a folder holding ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``.

    Args:
        location: the pickle, or a folder (see :func:`find_mano_file`).
        side: which hand; taken from the file name (``LEFT`` / ``RIGHT``) when omitted.
        fix_left_shapedirs: for a left model, flip the x-component of ``shapedirs`` (see the module doc).
            Applied unconditionally here; use :func:`fix_left_shapedirs` for the guarded variant.

    Raises:
        UserError: missing file, unreadable pickle, missing key or wrong shape.
    """
    location = Path(location)
    if location.is_dir():
        if side is None:
            raise UserError(f"{location}: side: not given (expected 'left' or 'right' when loading from a folder)")
        path = find_mano_file(location, side)
    else:
        path = location
        if not path.is_file():
            raise field_error(path, "file", "MANO model file not found", "MANO_RIGHT.pkl / MANO_LEFT.pkl")
        side = side or _side_from_name(path)
        if side is None:
            raise field_error(path, "side", "not in the file name", "side='left' or 'right'")
    model = mano_model_from_dict(load_mano_pickle(path), side, path)
    if fix_left_shapedirs and side == "left":
        model = _flip_shapedirs_x(model)
    return model


def _flip_shapedirs_x(model: ManoModel) -> ManoModel:
    sd = model.shapedirs.copy()
    sd[:, 0, :] *= -1.0
    return replace(model, shapedirs=sd)


def fix_left_shapedirs(left: ManoModel, right: ManoModel | None = None) -> ManoModel:
    """Apply the left-hand shapedirs fix when the left model still has the right model's x-sign.

    With ``right`` given, flips only if ``sum |left.shapedirs[:,0] - right.shapedirs[:,0]| < 1`` (the
    usual guard: the file has the bug); without it, flips unconditionally. A right model is returned as is.
    """
    if left.side != "left":
        return left
    if right is not None and np.abs(left.shapedirs[:, 0, :] - right.shapedirs[:, 0, :]).sum() >= 1.0:
        return left
    return _flip_shapedirs_x(left)


# ---------------------------------------------------------------------------------------------------------
# Forward pass


@dataclass(frozen=True, eq=False)
class ManoOutput:
    """Result of :func:`mano_forward` for T frames (float64).

    Attributes:
        vertices: (T, 778, 3) posed vertices.
        joints: (T, 16, 3) posed MANO joints.
        keypoints: (T, 21, 3) joints then fingertips (thumb, index, middle, ring, pinky).
        joint_rotations: (T, 16, 3, 3) world rotation of each joint frame (index 0: the wrist).
        full_pose: (T, 16, 3) axis-angle per joint actually applied (global orient, then the hand pose
            including ``hands_mean`` unless ``flat_hand_mean``).
        rest_joints: (T, 16, 3) shaped rest-pose joints.
    """

    vertices: np.ndarray
    joints: np.ndarray
    keypoints: np.ndarray
    joint_rotations: np.ndarray
    full_pose: np.ndarray
    rest_joints: np.ndarray

    @property
    def wrist_position(self) -> np.ndarray:
        return self.joints[:, 0]

    @property
    def wrist_rotation(self) -> np.ndarray:
        return self.joint_rotations[:, 0]


def _batch(x: Any, width: tuple[int, ...], name: str) -> np.ndarray | None:
    if x is None:
        return None
    a = np.asarray(x, dtype=np.float64)
    if a.shape == width:
        a = a[None]
    if a.shape[1:] != width:
        raise ValueError(f"{name}: shape {a.shape}, expected (T, {', '.join(map(str, width))})")
    return a


def hand_pose_to_full(
    model: ManoModel, hand_pose: np.ndarray, *, flat_hand_mean: bool, use_pca: bool | None = None
) -> np.ndarray:
    """Full axis-angle hand pose (T, 45) from PCA coefficients or a full pose, with the mean applied."""
    hp = np.asarray(hand_pose, np.float64)
    if hp.ndim == 1:
        hp = hp[None]
    n = hp.shape[1]
    pca = (n != N_POSE) if use_pca is None else use_pca
    if pca:
        if n > model.hands_components.shape[0]:
            raise ValueError(f"hand_pose: {n} PCA coefficients, the model has {model.hands_components.shape[0]}")
        full = hp @ model.hands_components[:n]
    else:
        if n != N_POSE:
            raise ValueError(f"hand_pose: {n} values, expected 45 for a full axis-angle pose")
        full = hp.copy()
    if not flat_hand_mean:
        full = full + model.hands_mean
    return full


def mano_forward(
    model: ManoModel,
    *,
    global_orient: Any = None,
    hand_pose: Any = None,
    betas: Any = None,
    transl: Any = None,
    v_template: Any = None,
    flat_hand_mean: bool = False,
    use_pca: bool | None = None,
    chunk: int = 256,
) -> ManoOutput:
    """Posed MANO hand for a batch of frames.

    Args:
        model: the hand model.
        global_orient: (T, 3) or (3,) wrist axis-angle (default zeros).
        hand_pose: (T, n) PCA coefficients (n < 45 or ``use_pca=True``) or (T, 45) axis-angle of joints
            1..15 (default zeros).
        betas: (T, B) or (B,) shape coefficients (default zeros).
        transl: (T, 3) or (3,) translation added to vertices and joints (default zeros).
        v_template: (778, 3) or (T, 778, 3) personal template replacing the model's (betas still apply).
        flat_hand_mean: if False (smplx default) the model's ``hands_mean`` is added to the hand pose.
        use_pca: force PCA (True) or full (False) interpretation of ``hand_pose``; default by its width.
        chunk: frames processed at once (bounds memory).

    Returns:
        :class:`ManoOutput` with T frames (T = 1 when every input is a single frame).
    """
    go = _batch(global_orient, (3,), "global_orient")
    tr = _batch(transl, (3,), "transl")
    bt = None if betas is None else np.asarray(betas, np.float64)
    if bt is not None and bt.ndim == 1:
        bt = bt[None]
    if bt is not None and bt.shape[1] > model.shapedirs.shape[2]:
        raise ValueError(f"betas: {bt.shape[1]} values, the model has {model.shapedirs.shape[2]} shape directions")
    vt = None if v_template is None else np.asarray(v_template, np.float64)
    if vt is not None and vt.ndim == 2:
        vt = vt[None]
    if vt is not None and vt.shape[1:] != (N_VERTICES, 3):
        raise ValueError(f"v_template: shape {vt.shape}, expected (778, 3)")
    hp = None if hand_pose is None else np.asarray(hand_pose, np.float64)
    if hp is not None and hp.ndim == 1:
        hp = hp[None]
    sizes = {len(a) for a in (go, tr, bt, vt, hp) if a is not None}
    sizes.discard(1)
    if len(sizes) > 1:
        raise ValueError(f"inputs disagree on the number of frames: {sorted(sizes)}")
    T = sizes.pop() if sizes else 1

    full = np.zeros((T, N_MANO_JOINTS, 3))
    if go is not None:
        full[:, 0] = go
    if hp is None:
        hp = np.zeros((1, N_POSE))
        use_pca = False
    full[:, 1:] = hand_pose_to_full(model, hp, flat_hand_mean=flat_hand_mean, use_pca=use_pca).reshape(-1, 15, 3)

    outs = [
        _forward_chunk(
            model,
            full[s : s + chunk],
            None if bt is None else (bt if len(bt) == 1 else bt[s : s + chunk]),
            None if vt is None else (vt if len(vt) == 1 else vt[s : s + chunk]),
        )
        for s in range(0, T, chunk)
    ]
    verts, joints, rots, rest = (np.concatenate(x) for x in zip(*outs))
    if tr is not None:
        verts = verts + tr[:, None]
        joints = joints + tr[:, None]
    tips = verts[:, list(model.tip_vertex_ids)]
    return ManoOutput(
        vertices=verts,
        joints=joints,
        keypoints=np.concatenate([joints, tips], axis=1),
        joint_rotations=rots,
        full_pose=full,
        rest_joints=rest,
    )


def _linear_op(matrix: np.ndarray) -> Any:
    """A sparse CSR copy when the matrix is mostly zeros (our model's weights and posedirs), else itself."""
    import scipy.sparse as sp

    return sp.csr_matrix(matrix) if np.count_nonzero(matrix) < 0.3 * matrix.size else np.ascontiguousarray(matrix)


_OPS: dict[int, tuple[ManoModel, Any, Any]] = {}


def _model_ops(model: ManoModel) -> tuple[Any, Any]:
    """(weights (778,16), posedirs (2334,135)) as fast linear operators, cached per model object."""
    hit = _OPS.get(id(model))
    if hit is None or hit[0] is not model:
        if len(_OPS) > 32:
            _OPS.clear()
        hit = (model, _linear_op(model.weights), _linear_op(model.posedirs.reshape(N_VERTICES * 3, -1)))
        _OPS[id(model)] = hit
    return hit[1], hit[2]


def _forward_chunk(
    model: ManoModel, full: np.ndarray, betas: np.ndarray | None, v_template: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    T = len(full)
    W_op, P_op = _model_ops(model)
    base = model.v_template[None] if v_template is None else v_template
    if betas is not None:
        sd = model.shapedirs[..., : betas.shape[1]].reshape(N_VERTICES * 3, -1)
        v_shaped = base + (betas @ sd.T).reshape(-1, N_VERTICES, 3)
    else:
        v_shaped = base
    if v_shaped.shape[0] == 1:
        J = np.broadcast_to(model.J_regressor @ v_shaped[0], (T, N_MANO_JOINTS, 3))
    else:
        J = np.matmul(model.J_regressor, v_shaped)  # (T,16,3)

    R = Rotation.from_rotvec(full.reshape(-1, 3)).as_matrix().reshape(T, N_MANO_JOINTS, 3, 3)
    pose_feat = (R[:, 1:] - np.eye(3)).reshape(T, -1)  # (T,135), row-major per joint
    # Work in a (coordinate, vertex, frame) layout so every step below reads contiguous rows.
    offsets = np.asarray(P_op @ pose_feat.T).reshape(N_VERTICES, 3, T).transpose(1, 0, 2)
    v_posed = v_shaped.transpose(2, 1, 0) + offsets  # (3, 778, T)

    # Kinematic chain, vectorised over frames (one step per joint, parents come first).
    G_R = np.empty((T, N_MANO_JOINTS, 3, 3))
    G_t = np.empty((T, N_MANO_JOINTS, 3))
    G_R[:, 0] = R[:, 0]
    G_t[:, 0] = J[:, 0]
    for j in range(1, N_MANO_JOINTS):
        p = model.parents[j]
        G_R[:, j] = G_R[:, p] @ R[:, j]
        G_t[:, j] = G_t[:, p] + np.einsum("tab,tb->ta", G_R[:, p], J[:, j] - J[:, p])
    # Relative transforms A_j = G_j * [I | -J_j]: map rest-pose points to posed points.
    A_t = G_t - np.einsum("tjab,tjb->tja", G_R, J)
    A = np.concatenate([G_R, A_t[..., None]], axis=-1).reshape(T, N_MANO_JOINTS, 12)
    # Blend the 16 transforms per vertex with one matrix product, then apply them component-wise.
    Wv = np.asarray(W_op @ A.transpose(1, 2, 0).reshape(N_MANO_JOINTS, -1)).reshape(N_VERTICES, 12, T)
    x, y, z = v_posed
    rows = [Wv[:, 4 * r] * x + Wv[:, 4 * r + 1] * y + Wv[:, 4 * r + 2] * z + Wv[:, 4 * r + 3] for r in range(3)]
    verts = np.ascontiguousarray(np.stack(rows, axis=-1).transpose(1, 0, 2))
    return verts, G_t, G_R, J


def rest_wrist(model: ManoModel, betas: Any = None, v_template: Any = None) -> np.ndarray:
    """Rest wrist joint J_0 (3,): the pivot of ``global_orient``; posed wrist = J_0 + transl."""
    return model.rest_joints(betas, v_template)[0]


def transl_from_wrist(
    model: ManoModel, wrist_position: np.ndarray, betas: Any = None, v_template: Any = None
) -> np.ndarray:
    """MANO ``transl`` that puts the posed wrist joint at ``wrist_position`` (..., 3)."""
    return np.asarray(wrist_position, np.float64) - rest_wrist(model, betas, v_template)


__all__ = [
    "JOINT_NAMES",
    "KEYPOINT_NAMES",
    "MANO_FROM_OPENPOSE",
    "N_FACES",
    "N_MANO_JOINTS",
    "N_KEYPOINTS",
    "N_VERTICES",
    "OPENPOSE_FROM_MANO",
    "PARENTS",
    "TIP_NAMES",
    "TIP_VERTEX_IDS",
    "TIP_VERTEX_IDS_MANOPTH",
    "ManoModel",
    "ManoOutput",
    "Side",
    "find_mano_file",
    "fix_left_shapedirs",
    "hand_pose_to_full",
    "load_mano",
    "load_mano_pickle",
    "mano_forward",
    "mano_model_from_dict",
    "rest_wrist",
    "transl_from_wrist",
]
