"""The synthetic hand-object scenes behind ``contrack synth grab`` and ``contrack synth arctic``.

Three scenes, each a key-framed object track, solved grasps (:func:`~contrack.datasets.synth_common.solve_grasp`)
and hand tracks that are rigidly attached to the object (or object part) while holding:

* ``handover`` (GRAB layout, 3 s at 120 fps): a 6 cm cube rests on the table; the right hand grasps it
  from above (thumb on the near face, index and middle on the far face), lifts it and rolls it 90 deg
  to the middle; the left hand takes it from the left (pads on the two faces the right hand left free),
  the right hand lets go, and the left hand rolls it on and puts it down on the table, then lets go.
* ``inhand`` (GRAB layout, 3 s at 120 fps): the right hand picks the cube up in a tip pinch (thumb and
  index on opposite face centres), twirls it 90 deg about the pinch axis while the hand stays still
  (the pads stay on the face centres, the swept cube clears every other finger), puts it down rotated.
* ``lid`` (ARCTIC layout, 4 s at 30 fps): a box with a hinged lid on the table; the right hand pinches the
  lid's front overhang (thumb below, index and middle on top) and opens it to 1.5 rad. The left hand rests.

Everything is deterministic for a seed (the seed jitters the subject's shape and the object positions).
:func:`measure_truth` records the contact truth: per frame, per hand, per object part, the minimum
signed distance of each of the 15 finger segments to the exact (analytic) shape.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from contrack.datasets.synth_common import (
    Box,
    Cylinder,
    Grasp,
    HalfSpace,
    HandKey,
    PadContact,
    SynthHand,
    contact_truth,
    frame_from_axes,
    hand_track,
    relaxed_theta,
    rigid_track,
    segment_min_distance,
    solve_grasp,
    union,
    vector_track,
)
from contrack.human.mano import ManoModel
from contrack.human.segments import SEGMENT_NAMES, vertex_segments
from contrack.human.synthetic_mano import DOF_NAMES, synthetic_mano

GRAB_TABLE_Z = 0.76
"""Table top height in the synthetic GRAB world (before the reader's shift to z = 0)."""

CUBE_NAME = "cubesmall"
CUBE_HALF = 0.03


@dataclass
class SceneHand:
    """One hand's motion in a scene (wrist pose, finger DOFs) and what it was designed to do."""

    hand: SynthHand
    R: Rotation  # (T,) wrist rotation
    p: np.ndarray  # (T, 3) wrist position
    theta: np.ndarray  # (T, 24) DOF angles
    grasps: list[dict] = field(default_factory=list)  # {"frames": [a, b), "part": i, "segments": [...]}


@dataclass
class ScenePart:
    """A rigid object (part): analytic shape in its frame, mesh, and its world track."""

    name: str
    shape: Box
    vertices: np.ndarray
    faces: np.ndarray
    R: Rotation  # (T,)
    p: np.ndarray  # (T, 3)


@dataclass
class Scene:
    name: str  # sequence id, e.g. "s1/cubesmall_pass_1"
    fps: float
    n_frames: int
    parts: list[ScenePart]
    hands: dict[str, SceneHand]
    support_z: float  # table / ground height in the scene's world
    articulation: np.ndarray | None = None  # (T,) hinge angle between parts 0 and 1
    info: dict = field(default_factory=dict)


def subject_hands(seed: int, *, arctic: bool = False) -> dict[str, SynthHand]:
    """The subject's two hands on the generated model (shape jittered by the seed).

    GRAB style: personal templates, the left the exact mirror of the right. ARCTIC style: betas on each
    model as released (the left without the shapedirs fix), as ARCTIC computes its hands.
    """
    rng = np.random.default_rng(1000 + seed)
    betas = np.clip(rng.normal(0.0, 0.5, 10), -1.0, 1.0)
    right, left = synthetic_mano("right"), synthetic_mano("left")
    vt_r = right.shaped_template(betas)
    if arctic:
        return {
            "right": SynthHand("right", right, vt_r, betas),
            "left": SynthHand("left", left, left.shaped_template(betas), betas),
        }
    return {
        "right": SynthHand("right", right, vt_r, betas),
        "left": SynthHand("left", left, vt_r * np.array([-1.0, 1.0, 1.0]), betas),
    }


def _preshape(grasp: np.ndarray, opening: float = 0.45) -> np.ndarray:
    """Grasp DOFs opened up (less flexion, thumb abducted): the aperture before closing."""
    th = grasp.copy()
    for i, n in enumerate(DOF_NAMES):
        if n.endswith("_flex"):
            th[i] -= opening * (1.0 if n.endswith("1_flex") else 0.5)
    th[DOF_NAMES.index("thumb1_abd")] += 0.3
    return np.maximum(th, np.minimum(grasp, -0.1))


def _rest_pose(hand: SynthHand, position: tuple[float, float, float]) -> HandKey:
    d_r, n_r = hand.rest_axes()
    R = frame_from_axes(d_r, n_r, np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]))
    return HandKey(0, "world", R, np.asarray(position, float))


def _rel(grasp: Grasp, back_off: np.ndarray | None = None) -> tuple[Rotation, np.ndarray]:
    p = grasp.p if back_off is None else grasp.p + back_off
    return grasp.R, p


def _hand_motion(
    hand: SynthHand, keys: list[HandKey], finger_keys: list[tuple[int, np.ndarray]], part: ScenePart, T: int
) -> tuple[Rotation, np.ndarray, np.ndarray]:
    R, p = hand_track(keys, part.R, part.p, T)
    theta = vector_track([f for f, _ in finger_keys], np.stack([t for _, t in finger_keys]), T)
    return R, p, theta


def _cube_part(p0: np.ndarray, frames: list[int], rots: list[Rotation], pos: list[np.ndarray], T: int) -> ScenePart:
    shape = Box((CUBE_HALF,) * 3)
    v, f = shape.mesh(0.006)
    R, p = rigid_track(frames, rots, np.asarray(pos), T)
    return ScenePart(CUBE_NAME, shape, v, f, R, p)


# ---------------------------------------------------------------------------------------------------------
# Scenes


def scene_handover(seed: int = 0) -> Scene:
    """Bimanual hand-over of the cube (GRAB layout, sequence ``s1/cubesmall_pass_1``)."""
    rng = np.random.default_rng(seed)
    hands = subject_hands(seed)
    T, h, z = 360, CUBE_HALF, GRAB_TABLE_Z
    jit = rng.uniform(-0.01, 0.01, 2)
    p0 = np.array([0.45 + jit[0], -0.12 + jit[1], z + h])
    p_h = np.array([0.45, 0.0, z + 0.25])
    p1 = np.array([0.45 - jit[1], 0.14 + jit[0], z + h])
    I = Rotation.identity()
    roll = Rotation.from_euler("x", 90, degrees=True)
    final = Rotation.from_euler("z", 90, degrees=True) * Rotation.from_euler("x", 180, degrees=True)
    cube = _cube_part(
        p0,
        [0, 75, 95, 150, 215, 275, 295, 359],
        [I, I, I, roll, roll, final, final, final],
        [p0, p0, p0 + [0, 0, 0.07], p_h, p_h, p1 + [0, 0, 0.05], p1, p1],
        T,
    )
    cube_sdf = cube.shape.sdf
    # Right: from above (object upright on the table), thumb on the near (-x) face, index + middle far (+x).
    g_r = solve_grasp(
        hands["right"],
        [
            PadContact("thumb", (-h, 0.010, 0.004), (-1.0, 0.0, 0.0)),
            PadContact("index", (h, 0.012, 0.006), (1.0, 0.0, 0.0)),
            PadContact("middle", (h, -0.008, 0.004), (1.0, 0.0, 0.0)),
        ],
        union(cube_sdf, HalfSpace((0, 0, 1), -h).sdf),
        palm_target=np.array([-0.005, 0.0, h + 0.022]),
        finger_dir=np.array([1.0, 0.0, 0.0]),
        palm_normal=np.array([0.0, 0.0, -1.0]),
    )
    # Left: from the object's -z side (the left side at the hand-over), pads on the free +-y faces.
    g_l = solve_grasp(
        hands["left"],
        [
            PadContact("thumb", (0.002, -h, -0.010), (0.0, -1.0, 0.0)),
            PadContact("index", (0.010, h, -0.010), (0.0, 1.0, 0.0)),
            PadContact("middle", (-0.009, h, -0.011), (0.0, 1.0, 0.0)),
        ],
        cube_sdf,
        palm_target=np.array([0.0, 0.0, -h - 0.022]),
        finger_dir=np.array([0.0, 1.0, 0.0]),
        palm_normal=np.array([0.0, 0.0, 1.0]),
    )
    relax = relaxed_theta()
    pre_r, pre_l = _preshape(g_r.theta), _preshape(g_l.theta)
    rest_r = _rest_pose(hands["right"], (0.28, -0.26, z + 0.075))
    rest_l = _rest_pose(hands["left"], (0.28, 0.26, z + 0.075))
    up = np.array([0.0, 0.0, 0.06])
    R_r, P_r, th_r = _hand_motion(
        hands["right"],
        [
            rest_r,
            HandKey(12, "hold"),
            HandKey(45, "object", *_rel(g_r, up)),
            HandKey(58, "object", *_rel(g_r)),
            HandKey(72, "follow"),
            HandKey(212, "follow"),
            HandKey(228, "offset", p=cube.R[212].apply(up)),
            HandKey(265, "world", rest_r.R, rest_r.p),
        ],
        [
            (0, relax),
            (12, relax),
            (45, pre_r),
            (58, pre_r),
            (70, g_r.theta),
            (200, g_r.theta),
            (210, pre_r),
            (228, pre_r),
            (265, relax),
        ],
        cube,
        T,
    )
    R_l, P_l, th_l = _hand_motion(
        hands["left"],
        [
            rest_l,
            HandKey(130, "hold"),
            HandKey(165, "object", *_rel(g_l, -up)),
            HandKey(177, "object", *_rel(g_l)),
            HandKey(190, "follow"),
            HandKey(307, "follow"),
            HandKey(322, "offset", p=cube.R[307].apply(-up)),
            HandKey(350, "world", rest_l.R, rest_l.p),
        ],
        [
            (0, relax),
            (130, relax),
            (165, pre_l),
            (177, pre_l),
            (188, g_l.theta),
            (295, g_l.theta),
            (305, pre_l),
            (322, pre_l),
            (350, relax),
        ],
        cube,
        T,
    )
    designed = ["thumb_distal", "index_distal", "middle_distal"]
    return Scene(
        name=f"s1/{CUBE_NAME}_pass_1",
        fps=120.0,
        n_frames=T,
        parts=[cube],
        hands={
            "left": SceneHand(hands["left"], R_l, P_l, th_l, [{"frames": [188, 295], "part": 0, "segments": designed}]),
            "right": SceneHand(
                hands["right"], R_r, P_r, th_r, [{"frames": [70, 200], "part": 0, "segments": designed}]
            ),
        },
        support_z=z,
        info={
            "intent": "pass",
            "grasp_error_m": max(g_r.contact_error, g_l.contact_error),
            "grasp_penetration_m": max(g_r.penetration, g_l.penetration),
        },
    )


def scene_inhand(seed: int = 0) -> Scene:
    """Single-hand in-hand rotation of the cube (GRAB layout, sequence ``s1/cubesmall_inspect_1``)."""
    rng = np.random.default_rng(seed + 1)
    hands = subject_hands(seed)
    T, h, z = 360, CUBE_HALF, GRAB_TABLE_Z
    jit = rng.uniform(-0.01, 0.01, 2)
    p0 = np.array([0.45 + jit[0], -0.08 + jit[1], z + h])
    lift = p0 + [0.0, 0.0, 0.12]
    I = Rotation.identity()
    turned = Rotation.from_euler("x", 90, degrees=True)
    cube = _cube_part(
        p0,
        [0, 95, 140, 150, 250, 262, 310, 359],
        [I, I, I, I, turned, turned, turned, turned],
        [p0, p0, lift, lift, lift, lift, p0, p0],
        T,
    )
    # Tip pinch on the +-x face centres; every other vertex clears the cube swept about the x axis.
    swept = Cylinder((1.0, 0.0, 0.0), h * np.sqrt(2.0) + 0.001, h)
    curled = relaxed_theta(0.5, 0.3)
    for n in ("middle", "ring", "pinky"):
        for k in (1, 2, 3):
            curled[DOF_NAMES.index(f"{n}{k}_flex")] = 1.3
    g = solve_grasp(
        hands["right"],
        [PadContact("thumb", (-h, 0.0, 0.0), (-1.0, 0.0, 0.0)), PadContact("index", (h, 0.0, 0.0), (1.0, 0.0, 0.0))],
        union(swept.sdf, HalfSpace((0, 0, 1), -h).sdf),
        palm_target=np.array([-0.012, 0.0, h * np.sqrt(2.0) + 0.034]),
        finger_dir=np.array([1.0, 0.0, 0.0]),
        palm_normal=np.array([0.0, 0.0, -1.0]),
        theta0=curled,
        clearance=0.007,
        exempt_segments=("thumb_middle", "thumb_distal", "index_middle", "index_distal"),
    )
    relax = relaxed_theta()
    pre = _preshape(g.theta)
    rest = _rest_pose(hands["right"], (0.28, -0.26, z + 0.075))
    up = np.array([0.0, 0.0, 0.07])
    R_r, P_r, th_r = _hand_motion(
        hands["right"],
        [
            rest,
            HandKey(15, "hold"),
            HandKey(55, "object", *_rel(g, up)),
            HandKey(70, "object", *_rel(g)),
            HandKey(150, "follow"),
            HandKey(262, "hold"),
            HandKey(325, "follow"),
            HandKey(340, "offset", p=up),
            HandKey(359, "world", rest.R, rest.p),
        ],
        [
            (0, relax),
            (15, relax),
            (55, pre),
            (70, pre),
            (83, g.theta),
            (312, g.theta),
            (324, pre),
            (340, pre),
            (359, relax),
        ],
        cube,
        T,
    )
    left = hands["left"]
    rest_l = _rest_pose(left, (0.28, 0.26, z + 0.075))
    R_l, P_l, th_l = _hand_motion(left, [rest_l], [(0, relax)], cube, T)
    return Scene(
        name=f"s1/{CUBE_NAME}_inspect_1",
        fps=120.0,
        n_frames=T,
        parts=[cube],
        hands={
            "left": SceneHand(left, R_l, P_l, th_l, []),
            "right": SceneHand(
                hands["right"],
                R_r,
                P_r,
                th_r,
                [{"frames": [83, 312], "part": 0, "segments": ["thumb_distal", "index_distal"]}],
            ),
        },
        support_z=z,
        info={
            "intent": "inspect",
            "grasp_error_m": g.contact_error,
            "grasp_penetration_m": g.penetration,
            "rotation_frames": [150, 250],
        },
    )


# Box with a hinged lid, in the box frame B (origin on the hinge line at the back top edge, z up).
BOX_BASE = Box((0.080, 0.060, 0.035), (-0.080, 0.0, -0.035))
BOX_LID = Box((0.0945, 0.064, 0.007), (-0.0905, 0.0, 0.007))
B_TO_CANONICAL = Rotation.from_euler("x", -90, degrees=True)
"""Canonical ARCTIC coordinates of box-frame points: (x, y, z) -> (x, z, -y); the hinge is canonical z."""


def _box_part(name: str, shape: Box, R: Rotation, p: np.ndarray) -> ScenePart:
    v, f = shape.mesh(0.008)
    return ScenePart(name, shape, v, f, R, p)


def scene_lid(seed: int = 0) -> Scene:
    """A right hand opens a hinged box lid (ARCTIC layout, sequence ``s01/box_use_01``)."""
    rng = np.random.default_rng(seed + 2)
    hands = subject_hands(seed, arctic=True)
    T = 120
    origin = np.array([0.60 + rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), 2 * BOX_BASE.half[2]])
    angle = vector_track([0, 45, 85, 119], np.array([[0.0], [0.0], [1.5], [1.5]]), T)[:, 0]
    # Parts are tracked in the box frame B (world-aligned at rest): bottom fixed, lid rotated about +y_B.
    R_bottom = Rotation.concatenate([Rotation.identity()] * T)
    R_lid = Rotation.from_rotvec(angle[:, None] * np.array([0.0, 1.0, 0.0]))
    P = np.repeat(origin[None], T, axis=0)
    bottom, lid = _box_part("box_bottom", BOX_BASE, R_bottom, P), _box_part("box_top", BOX_LID, R_lid, P)
    front = BOX_LID.center[0] - BOX_LID.half[0]
    top = 2 * BOX_LID.half[2]
    scene_sdf = union(BOX_BASE.sdf, BOX_LID.sdf, HalfSpace((0, 0, 1), -2 * BOX_BASE.half[2]).sdf)
    g = solve_grasp(
        hands["right"],
        [
            PadContact("thumb", (front + 0.011, 0.002, 0.0), (0.0, 0.0, -1.0)),
            PadContact("index", (front + 0.012, 0.012, top), (0.0, 0.0, 1.0)),
            PadContact("middle", (front + 0.014, -0.008, top), (0.0, 0.0, 1.0)),
        ],
        scene_sdf,
        palm_target=np.array([front - 0.045, 0.0, top + 0.03]),
        finger_dir=np.array([1.0, 0.0, -0.3]),
        palm_normal=np.array([0.3, 0.0, -1.0]),
    )
    # The grasp is in box coordinates relative to the hinge origin; its world pose at rest adds `origin`.
    g_world = Grasp(g.R, g.p + origin, g.theta, g.contact_error, g.penetration)
    relax = relaxed_theta()
    pre = _preshape(g.theta, 0.35)
    rest_r = _rest_pose(hands["right"], (0.35, -0.22, 0.075))
    back = np.array([-0.06, 0.0, 0.03])
    R_r, P_r, th_r = _hand_motion(
        hands["right"],
        [
            rest_r,
            HandKey(6, "hold"),
            HandKey(28, "object", g_world.R, g.p + back),
            HandKey(36, "object", g_world.R, g.p),
            HandKey(45, "follow"),
            HandKey(100, "follow"),
            HandKey(110, "offset", p=R_lid[100].apply(back)),
            HandKey(119, "hold"),
        ],
        [(0, relax), (6, relax), (28, pre), (36, pre), (44, g.theta), (95, g.theta), (101, pre), (119, pre)],
        lid,
        T,
    )
    left = hands["left"]
    rest_l = _rest_pose(left, (0.36, 0.22, 0.075))
    R_l, P_l, th_l = _hand_motion(left, [rest_l], [(0, relax)], lid, T)
    return Scene(
        name="s01/box_use_01",
        fps=30.0,
        n_frames=T,
        parts=[bottom, lid],
        hands={
            "right": SceneHand(
                hands["right"],
                R_r,
                P_r,
                th_r,
                [{"frames": [44, 95], "part": 1, "segments": ["thumb_distal", "index_distal", "middle_distal"]}],
            ),
            "left": SceneHand(left, R_l, P_l, th_l, []),
        },
        support_z=0.0,
        articulation=angle,
        info={
            "intent": "use",
            "grasp_error_m": g.contact_error,
            "grasp_penetration_m": g.penetration,
            "hinge_axis_box_frame": [0.0, 1.0, 0.0],
        },
    )


# ---------------------------------------------------------------------------------------------------------
# Truth


@dataclass
class HandState:
    """MANO output of a scene hand for all frames, plus the parameters that made it."""

    vertices: np.ndarray
    global_orient: np.ndarray
    transl: np.ndarray
    fullpose: np.ndarray


def hand_state(sh: SceneHand) -> HandState:
    out = sh.hand.forward(sh.R, sh.p, sh.theta)
    return HandState(out.vertices, sh.R.as_rotvec(), sh.p - sh.hand.J0, sh.theta @ sh.hand.D)


def measure_truth(scene: Scene, states: dict[str, HandState]) -> tuple[dict, dict[str, np.ndarray]]:
    """(JSON summary, arrays) of the contacts the scene produces at the 5 mm threshold.

    Per hand: ``contact_frames`` / ``segments`` over all object parts (see
    :func:`~contrack.datasets.synth_common.contact_truth`), ``objects`` with the same per part, and the
    ``designed_grasps`` (frames and the pads the generator placed on the surface).
    """
    summary: dict = {
        "frames": scene.n_frames,
        "fps": scene.fps,
        "objects": [p.name for p in scene.parts],
        "support_z_raw": scene.support_z,
        "hands": {},
        **scene.info,
    }
    arrays: dict[str, np.ndarray] = {}
    for side, sh in scene.hands.items():
        seg = vertex_segments(sh.hand.model)
        per_part, dists = {}, []
        for i, part in enumerate(scene.parts):
            d = segment_min_distance(states[side].vertices, seg, part.R, part.p, part.shape.sdf)
            arrays[f"{scene.name}/{side}/object_{i}/segment_min_distance"] = d.astype(np.float32)
            per_part[str(i)] = contact_truth(d)
            dists.append(d)
        overall = contact_truth(np.min(np.stack(dists), axis=0))
        summary["hands"][side] = {**overall, "designed_grasps": sh.grasps, "objects": per_part}
    summary["segment_names"] = list(SEGMENT_NAMES)
    return summary, arrays


def hand_models(scene: Scene) -> dict[str, ManoModel]:
    return {side: sh.hand.model for side, sh in scene.hands.items()}


__all__ = [
    "BOX_BASE",
    "BOX_LID",
    "B_TO_CANONICAL",
    "CUBE_HALF",
    "CUBE_NAME",
    "GRAB_TABLE_Z",
    "HandState",
    "Scene",
    "SceneHand",
    "ScenePart",
    "hand_state",
    "measure_truth",
    "scene_handover",
    "scene_inhand",
    "scene_lid",
    "subject_hands",
]
