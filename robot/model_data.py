"""Kinematic, inertial and geometric tables of the xArm7 + XHAND1, as plain data.

Every number is a fact from the release URDFs (``xarm_xhand_{left,right}.urdf``) as summarised in
``docs/robot.md``:

* arm joint origins: docs/robot.md#joints-and-limits (UFACTORY xarm_ros; the release writes ``1.5708``, not pi/2, and
  so do we, so that our forward kinematics reproduce the release's);
* arm inertials: docs/robot.md#inertials (``xarm7_type7_HT_BR2.yaml``);
* hand joint origins (XHAND1 revision XH-B): docs/robot.md#joints-and-limits, docs/robot.md#frames and
  docs/robot.md#left-and-right-hands;
* hand inertials: docs/robot.md#inertials (XH-B; the release URDF replaces most hand inertia tensors with a
  dummy 1e-4 diagonal, we keep the real ones);
* collision primitives: sized from the mesh bounding boxes of docs/robot.md#collision-primitives.

The left hand is the mirror image of the right across the hand's x-z plane
(docs/robot.md#left-and-right-hands); :func:`mirror_joint` applies that mirror to a right-hand joint, while
masses and tip offsets are given per side because the source files differ there. The module imports
nothing but the standard library.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

Vec3 = tuple[float, float, float]
Inertia6 = tuple[float, float, float, float, float, float]
"""A full inertia tensor about the COM in the link frame: ``(ixx, iyy, izz, ixy, ixz, iyz)``."""


@dataclass(frozen=True)
class JointData:
    """One revolute joint: the child body is placed at ``xyz``/``rpy`` in the parent frame and turns about ``axis``.

    ``parent`` and ``child`` are link names without the side prefix (``link3``, ``hand_mid_link1``); ``name``
    is the joint name without the side prefix.
    """

    name: str
    parent: str
    child: str
    xyz: Vec3
    rpy: Vec3
    axis: Vec3


@dataclass(frozen=True)
class InertialData:
    """Mass (kg), centre of mass (m, link frame) and full inertia about the COM (kg m^2, link-frame axes)."""

    mass: float
    com: Vec3
    inertia: Inertia6


def mirror_joint(joint: JointData) -> JointData:
    """The left-hand twin of a right-hand joint: mirror across the hand x-z plane (docs/robot.md#left-and-right-hands).

    Points map (x, y, z) -> (x, -y, z); rotation axes, being pseudo-vectors, map (x, y, z) -> (-x, y, -z);
    fixed-axis rpy angles map (r, p, y) -> (-r, p, -y).
    """
    x, y, z = joint.xyz
    ax, ay, az = joint.axis
    r, p, yaw = joint.rpy
    return replace(joint, xyz=(x, -y, z), axis=(-ax + 0.0, ay, -az + 0.0), rpy=(-r + 0.0, p, -yaw + 0.0))


# The tables below keep one joint / link per row (hand-aligned); the formatter would spread each over 5-8 lines.
# fmt: off
# ---- xArm7 ----------------------------------------------------------------------------------------

ARM_BASE_LINK = "link_base"
ARM_LINKS: tuple[str, ...] = tuple(f"link{i}" for i in range(1, 8))

ARM_JOINTS: tuple[JointData, ...] = (
    JointData("joint1", "link_base", "link1", (0.0, 0.0, 0.267), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    JointData("joint2", "link1", "link2", (0.0, 0.0, 0.0), (-1.5708, 0.0, 0.0), (0.0, 0.0, 1.0)),
    JointData("joint3", "link2", "link3", (0.0, -0.293, 0.0), (1.5708, 0.0, 0.0), (0.0, 0.0, 1.0)),
    JointData("joint4", "link3", "link4", (0.0525, 0.0, 0.0), (1.5708, 0.0, 0.0), (0.0, 0.0, 1.0)),
    JointData("joint5", "link4", "link5", (0.0775, -0.3425, 0.0), (1.5708, 0.0, 0.0), (0.0, 0.0, 1.0)),
    JointData("joint6", "link5", "link6", (0.0, 0.0, 0.0), (1.5708, 0.0, 0.0), (0.0, 0.0, 1.0)),
    JointData("joint7", "link6", "link7", (0.076, 0.097, 0.0), (-1.5708, 0.0, 0.0), (0.0, 0.0, 1.0)),
)
"""xArm7 joints in clip order (docs/robot.md#joints-and-limits). All axes are the local z axis."""

ARM_INERTIALS: dict[str, InertialData] = {
    "link_base": InertialData(
        0.88556, (-0.021131, -0.0016302, 0.056488),
        (0.0030595, 0.0037783, 0.0020125, 0.00012259, -0.00062705, 0.00027023)),
    "link1": InertialData(
        2.382, (-0.0002, 0.02905, -0.01233),
        (0.0056905, 0.0049566, 0.003316654, -1.579e-05, 5.125e-06, -0.000873378)),
    "link2": InertialData(
        1.869, (0.00022, -0.12856, 0.01735),
        (0.0095989, 0.00382472, 0.007565669, 1.541e-06, 5.56e-06, -0.00317156)),
    "link3": InertialData(
        1.6383, (0.0466, -0.02463, -0.00768),
        (0.00310955, 0.00264483, 0.0026624, 0.00030837, -0.00058453, 0.000338893)),
    "link4": InertialData(
        1.7269, (0.07047, -0.11575, 0.012),
        (0.005889, 0.00359703, 0.00543244, 0.00137112, 0.00088143, -0.001762155)),
    "link5": InertialData(
        1.3203, (-0.00032, 0.01604, -0.026),
        (0.00534665, 0.0049779, 0.0013624, 1.5117e-05, -3.69e-07, -0.00022132)),
    "link6": InertialData(
        1.325, (0.06469, 0.03278, 0.02141),
        (0.0014745, 0.0019037, 0.0023652, -0.000488, 0.0002953, 0.00014749)),
    "link7": InertialData(
        0.17, (0.0, -0.00677, -0.01098),
        (9.3e-05, 5.87e-05, 0.000132, 0.0, 0.0, -3.6e-06)),
}
"""Arm link inertials (docs/robot.md#inertials). ``link_base`` is welded to the world, so its mass only
matters for display."""

ARM_VISUAL_BOXES: dict[str, tuple[Vec3, Vec3]] = {
    "link_base": ((-0.0923, -0.0630, 0.0), (0.0629, 0.0630, 0.1548)),
    "link1": ((-0.0485, -0.0566, -0.1120), (0.0484, 0.0753, 0.0481)),
    "link2": ((-0.0476, -0.1918, -0.0422), (0.0474, 0.0474, 0.1190)),
    "link3": ((-0.0424, -0.0672, -0.1011), (0.0949, 0.0691, 0.0428)),
    "link4": ((-0.0427, -0.1692, -0.0425), (0.1203, 0.0427, 0.1069)),
    "link5": ((-0.0424, -0.0426, -0.1730), (0.0424, 0.0864, 0.0375)),
    "link6": ((-0.0375, -0.0375, -0.0375), (0.1135, 0.0685, 0.0579)),
    "link7": ((-0.0374, -0.0516, -0.0280), (0.0374, 0.0374, 0.0)),
}
"""Bounding boxes (min, max) of the arm's visual meshes in each link frame, for visual primitives
(docs/robot.md#collision-primitives)."""

# ---- XHAND1 ---------------------------------------------------------------------------------------

PALM = "hand_link"

RIGHT_HAND_JOINTS: tuple[JointData, ...] = (
    JointData("hand_thumb_bend_joint", "hand_link", "hand_thumb_bend_link",
              (0.0228, 0.0095, -0.0305), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    JointData("hand_thumb_rota_joint1", "hand_thumb_bend_link", "hand_thumb_rota_link1",
              (0.028599, 0.0083177, 0.00178), (0.2618, 0.0, 0.0407), (0.0, 1.0, 0.0)),
    JointData("hand_thumb_rota_joint2", "hand_thumb_rota_link1", "hand_thumb_rota_link2",
              (0.0553, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    JointData("hand_index_bend_joint", "hand_link", "hand_index_bend_link",
              (0.0265, 0.0065, -0.0899), (0.0, 0.0, 0.0), (0.0, -1.0, 0.0)),
    JointData("hand_index_joint1", "hand_index_bend_link", "hand_index_rota_link1",
              (0.0, 0.0, -0.0178), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    JointData("hand_index_joint2", "hand_index_rota_link1", "hand_index_rota_link2",
              (0.0, 0.0, -0.0558), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    JointData("hand_mid_joint1", "hand_link", "hand_mid_link1",
              (0.004, 0.0065, -0.1082), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    JointData("hand_mid_joint2", "hand_mid_link1", "hand_mid_link2",
              (0.0, 0.0, -0.0558), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    JointData("hand_ring_joint1", "hand_link", "hand_ring_link1",
              (-0.016, 0.0065, -0.1052), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    JointData("hand_ring_joint2", "hand_ring_link1", "hand_ring_link2",
              (0.0, 0.0, -0.0558), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    JointData("hand_pinky_joint1", "hand_link", "hand_pinky_link1",
              (-0.036, 0.0065, -0.1022), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    JointData("hand_pinky_joint2", "hand_pinky_link1", "hand_pinky_link2",
              (0.0, 0.0, -0.0558), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
)
"""Right-hand joints in clip order (docs/robot.md#joints-and-limits). Left: :func:`mirror_joint` of each
(docs/robot.md#left-and-right-hands)."""

HAND_JOINTS: dict[str, tuple[JointData, ...]] = {
    "right": RIGHT_HAND_JOINTS,
    "left": tuple(mirror_joint(j) for j in RIGHT_HAND_JOINTS),
}

TIP_PARENTS: dict[str, str] = {
    "thumb": "hand_thumb_rota_link2",
    "index": "hand_index_rota_link2",
    "middle": "hand_mid_link2",
    "ring": "hand_ring_link2",
    "pinky": "hand_pinky_link2",
}
"""The distal link each fingertip frame is fixed to (docs/robot.md#frames)."""

TIP_OFFSETS: dict[str, dict[str, Vec3]] = {
    "right": {
        "thumb": (0.0502276499414862, 0.0, 0.0),
        "index": (0.0, 0.0, -0.0422482924089416),
        "middle": (0.0, 0.0, -0.0422482924089417),
        "ring": (0.0, 0.0, -0.0422482924089403),
        "pinky": (0.0, 0.0, -0.0422482924089404),
    },
    "left": {
        "thumb": (0.0499881470979494, 0.0, 0.0),
        "index": (0.0, 0.0, -0.0422482924089404),
        "middle": (0.0, 0.0, -0.0422482924089403),
        "ring": (0.0, 0.0, -0.0422482924089404),
        "pinky": (0.0, 0.0, -0.0422482924089405),
    },
}
"""Fingertip frame origins in their distal link (identity rotation), per side (docs/robot.md#frames,
docs/robot.md#left-and-right-hands)."""

EE_OFFSET: Vec3 = (0.0, 0.0, -0.065)
"""``*_hand_ee_link``: a marker on the palm axis (docs/robot.md#frames)."""

_R_LINK1 = InertialData(0.06298297, (3.58049083993136e-05, 0.000530417592106078, -0.0332784671157236),
                        (0.00001738, 0.00001686, 0.0000032, 0.00000000001, 0.00000028, 0.00000019))
_R_LINK2 = InertialData(0.01624108, (-0.000248364601983051, 0.00119905076177324, -0.0213789908421273),
                        (0.00000281, 0.00000287, 0.00000086, 0.00000000001, 0.00000012, 0.00000007))
_L_LINK1 = InertialData(0.06298297, (-3.58049083604185e-05, -0.00053041759210529, -0.0332784671157223),
                        (0.00001738, 0.00001686, 0.0000032, 0.00000000001, -0.00000028, -0.00000019))
_L_LINK2 = InertialData(0.01588724, (0.000248361662016118, -0.00119905190206697, -0.0213789854478661),
                        (0.00000277, 0.00000283, 0.00000085, 0.00000000001, -0.00000012, -0.00000007))

HAND_INERTIALS: dict[str, dict[str, InertialData]] = {
    "right": {
        "hand_link": InertialData(
            0.53903004, (-0.00366836214548078, 0.0100351220466308, -0.0582695185384578),
            (0.00046462, 0.00064214, 0.00027541, 0.00000004, -0.00005128, 0.00000217)),
        "hand_thumb_bend_link": InertialData(
            0.01174632, (0.0144358799903648, -0.00116534489100676, -5.40665183231849e-05),
            (0.00000062, 0.0000016, 0.00000162, -0.00000004, -0.00000007, 0.00000000001)),
        "hand_thumb_rota_link1": InertialData(
            0.13266642, (0.0287681482733488, -0.00036176529547633, -0.00133929681686046),
            (0.00001699, 0.00003679, 0.00004374, -0.00000791, -0.00000182, -0.00000196)),
        "hand_thumb_rota_link2": InertialData(
            0.04336091, (0.0225340009927979, -0.000881600697645881, -0.000614548321208525),
            (0.00000388, 0.00000902, 0.00001046, 0.00000000001, 0.00000015, -0.00000042)),
        "hand_index_bend_link": InertialData(
            0.06910833, (0.000118997558760787, -0.000715851164577269, -0.0111903014853532),
            (0.0000174, 0.00001677, 0.00000345, 0.00000001, 0.00000014, -0.00000012)),
        "hand_index_rota_link1": InertialData(
            0.06298297, (0.000133008106573459, 0.000632930512954057, -0.0355868719939061), _R_LINK1.inertia),
        "hand_index_rota_link2": InertialData(
            0.01588724, (-0.000248361661985549, 0.00119905190206764, -0.0213789854478675),
            (0.00000277, 0.00000283, 0.00000085, 0.00000000001, 0.00000012, 0.00000007)),
        "hand_mid_link1": _R_LINK1,
        "hand_mid_link2": _R_LINK2,
        "hand_ring_link1": _R_LINK1,
        "hand_ring_link2": _R_LINK2,
        "hand_pinky_link1": _R_LINK1,
        "hand_pinky_link2": _R_LINK2,
    },
    "left": {
        "hand_link": InertialData(
            0.53910397, (-0.00332669287155695, -0.0101781679017775, -0.0570610488181998),
            (0.00046461, 0.00064437, 0.00027759, -0.0000027, -0.00005111, -0.00000218)),
        "hand_thumb_bend_link": InertialData(
            0.0118729, (0.0144315029292586, 0.00116653625408803, -6.50665966587562e-05),
            (0.00000062, 0.0000016, 0.00000162, 0.00000004, -0.00000008, 0.00000000001)),
        "hand_thumb_rota_link1": InertialData(
            0.13268494, (0.028699400584835, 0.000353013004294657, -0.0013521057380018),
            (0.00001702, 0.00003592, 0.00004285, 0.00000762, -0.00000176, 0.00000197)),
        "hand_thumb_rota_link2": InertialData(
            0.03536566, (0.0228414266462457, 0.000460794125797265, -0.000578251645405752),
            (0.00000353, 0.00000785, 0.00000898, -0.0000001, 0.00000021, 0.00000038)),
        "hand_index_bend_link": InertialData(
            0.06910833, (-0.000388464456994867, 0.000992075604557427, -0.00970333167554097),
            (0.0000174, 0.00001677, 0.00000345, 0.00000000001, 0.00000000001, 0.00000013)),
        "hand_index_rota_link1": _L_LINK1,
        "hand_index_rota_link2": _L_LINK2,
        "hand_mid_link1": _L_LINK1,
        "hand_mid_link2": _L_LINK2,
        "hand_ring_link1": _L_LINK1,
        "hand_ring_link2": _L_LINK2,
        "hand_pinky_link1": _L_LINK1,
        "hand_pinky_link2": _L_LINK2,
    },
}
"""Hand link inertials (docs/robot.md#inertials, XH-B). The massless marker/cover links (tips, ee,
``*back*``) are omitted."""

# Collision primitives. Each collision link gets one primitive fitted to its mesh bounding box
# (docs/robot.md#collision-primitives, right hand; the left boxes are mirrored in y). The fitting rule is in mjcf.py.
HAND_COLLISION_BOXES_RIGHT: dict[str, tuple[Vec3, Vec3, str]] = {
    # link: (bbox min, bbox max, primitive); "box", or "capsule-<axis>" with the capsule axis.
    "hand_link": ((-0.0502, -0.0250, -0.1176), (0.0436, 0.0250, 0.0), "box"),
    "hand_index_bend_link": ((-0.0080, -0.0160, -0.0273), (0.0080, 0.0095, 0.0035), "box"),
    "hand_thumb_rota_link1": ((-0.0105, -0.0178, -0.0121), (0.0671, 0.0172, 0.0116), "capsule-x"),
    "hand_thumb_rota_link2": ((-0.0080, -0.0168, -0.0111), (0.0512, 0.0168, 0.0080), "capsule-x"),
    "hand_index_rota_link1": ((-0.0080, -0.0116, -0.0666), (0.0080, 0.0111, -0.0105), "capsule-z"),
    "hand_index_rota_link2": ((-0.0086, -0.0080, -0.0424), (0.0084, 0.0106, 0.0080), "capsule-z"),
    "hand_mid_link1": ((-0.0082, -0.0121, -0.0666), (0.0080, 0.0111, 0.0080), "capsule-z"),
    "hand_mid_link2": ((-0.0086, -0.0080, -0.0424), (0.0084, 0.0106, 0.0080), "capsule-z"),
    "hand_ring_link1": ((-0.0082, -0.0121, -0.0666), (0.0080, 0.0111, 0.0080), "capsule-z"),
    "hand_ring_link2": ((-0.0086, -0.0080, -0.0424), (0.0084, 0.0106, 0.0080), "capsule-z"),
    "hand_pinky_link1": ((-0.0082, -0.0121, -0.0666), (0.0080, 0.0111, 0.0080), "capsule-z"),
    "hand_pinky_link2": ((-0.0086, -0.0080, -0.0424), (0.0084, 0.0106, 0.0080), "capsule-z"),
}
# fmt: on


def hand_collision_boxes(side: str) -> dict[str, tuple[Vec3, Vec3, str]]:
    """Collision bounding boxes of one hand: the right-hand table, mirrored in y for the left
    (docs/robot.md#collision-primitives)."""
    if side == "right":
        return dict(HAND_COLLISION_BOXES_RIGHT)
    return {
        link: ((lo[0], -hi[1], lo[2]), (hi[0], -lo[1], hi[2]), kind)
        for link, (lo, hi, kind) in HAND_COLLISION_BOXES_RIGHT.items()
    }
