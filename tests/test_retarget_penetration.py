"""Hand-object penetration depth (python-fcl) on crafted cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from contrack.datasets.clip import ObjectTrack
from contrack.retarget.diagnostics import SceneKinematics, compute_diagnostics
from contrack.retarget.ik import ARM_NEUTRAL
from contrack.retarget.penetration import PenetrationMeter, Primitive, primitives_of
from contrack.retarget.targets import targets_from_fk
from contrack.robot.kinematics import RobotKinematics

BOX = trimesh.creation.box(extents=[0.1, 0.1, 0.1])  # top face at z = 0.05
LYING = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # geom z axis -> world y


ORIGIN = np.zeros(3)
IDENTITY = np.eye(3)


def _depth(primitive: Primitive, pos, rot, mesh=BOX, obj_pos=ORIGIN, obj_rot=IDENTITY) -> float:
    meter = PenetrationMeter([primitive], [(mesh.vertices, mesh.faces)])
    return float(
        meter.depth(
            np.asarray(pos, float)[None, None],
            np.asarray(rot, float)[None, None],
            obj_pos[None, None],
            obj_rot[None, None],
        )[0, 0]
    )


@pytest.mark.parametrize("depth_mm", [0.5, 3.0, 6.0, 12.0])
def test_capsule_pushed_into_a_box(depth_mm):
    capsule = Primitive("capsule", np.array([0.02, 0.01]))  # half-length 2 cm, radius 1 cm, lying flat
    d = depth_mm / 1000
    assert _depth(capsule, [0.01, 0.02, 0.05 + 0.01 - d], LYING) == pytest.approx(d, abs=1e-6)


def test_capsule_clear_of_the_box_reports_zero():
    capsule = Primitive("capsule", np.array([0.02, 0.01]))
    assert _depth(capsule, [0.0, 0.0, 0.05 + 0.012], LYING) == 0.0


def test_box_primitive_and_posed_object():
    box = Primitive("box", np.array([0.01, 0.015, 0.01]))
    rot = Rotation.from_rotvec([0.3, 0.5, -0.2]).as_matrix()
    trans = np.array([0.2, -0.1, 0.4])
    local = np.array([0.0, 0.01, 0.05 + 0.01 - 0.003])  # 3 mm into the top face, in the object frame
    assert _depth(box, rot @ local + trans, rot, obj_pos=trans, obj_rot=rot) == pytest.approx(0.003, abs=1e-6)


def test_capsule_on_a_curved_surface():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    capsule = Primitive("capsule", np.array([0.02, 0.01]))
    assert _depth(capsule, [0.0, 0.0, 0.057], LYING, mesh=sphere) == pytest.approx(0.003, abs=2e-4)


def test_model_primitives_are_capsules_and_boxes():
    kin = SceneKinematics([1], np.zeros((1, 3)))
    prims = primitives_of(kin.model, kin.ids.collision_geom.reshape(-1))
    assert [p.kind for p in prims].count("box") == 2 and [p.kind for p in prims].count("capsule") == 10


def test_palm_pressed_into_an_object_reports_its_depth():
    """A slab 4 mm into the palm face (+y of the right palm frame), clear of the fingers and thumb."""
    q = np.r_[ARM_NEUTRAL, np.zeros(12)][None, None]
    kin = RobotKinematics([1], np.zeros((1, 3)))
    fk = kin.fk(q)
    palm_p, palm_r = fk.palm_pos[0, 0], fk.palm_rot[0, 0]
    slab = trimesh.creation.box(extents=[0.04, 0.04, 0.06])  # object frame = palm frame, shifted
    centre_local = np.array([-0.02, 0.025 - 0.004 + 0.02, -0.05])  # its -y face 4 mm inside the palm box
    track = ObjectTrack(
        translations=(palm_p + palm_r @ centre_local)[None],
        orientations_xyzw=Rotation.from_matrix(palm_r).as_quat()[None],
        vertices=slab.vertices,
        faces=slab.faces,
    )
    diag = compute_diagnostics(q[:, :, :], targets_from_fk(fk), [1], np.zeros((1, 3)), [track])
    assert diag.penetration_depth[0, 0] == pytest.approx(0.004, abs=2e-4)
    assert diag.tip_error.max() < 1e-9 and diag.wrist_position_error.max() < 1e-9


# ---- the meter's side test and depth (issue 16: the old meter read r + d outside edges, plane depths) ----


def _capsule_sd(mesh: trimesh.Trimesh, centre, axis, half: float, radius: float, max_distance: float = 0.05) -> float:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, axis)
    x /= np.linalg.norm(x)
    rot = np.stack([x, np.cross(axis, x), axis], axis=1)  # geom z = the capsule axis
    meter = PenetrationMeter([Primitive("capsule", np.array([half, radius]))], [(mesh.vertices, mesh.faces)])
    sd = meter.signed_distance(
        np.asarray(centre, float)[None, None],
        rot[None, None],
        np.zeros((1, 1, 3)),
        np.eye(3)[None, None],
        max_distance=max_distance,
    )
    return float(sd[0, 0, 0])


def test_capsule_beyond_a_cylinder_rim_reads_its_gap():
    """The nearest mesh point is a rim vertex: a face normal there says 'inside' (the old meter: r + d)."""
    cylinder = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32)  # rim vertex at (0.03, 0, 0.05)
    sd = _capsule_sd(cylinder, [0.04, 0.0, 0.08], [0, 0, 1], half=0.02, radius=0.01)  # core end at (0.04, 0, 0.06)
    assert sd == pytest.approx(np.hypot(0.01, 0.01) - 0.01, abs=1e-7)


@pytest.mark.parametrize("toward", [0.3, 0.7])
def test_capsule_beyond_a_knife_edge_reads_its_gap(toward):
    """A wedge with a 20 degree edge; a small capsule 10 mm beyond the edge, off toward one face. The face
    normal of either face can point away from it (the old meter read r + d = 12 mm of penetration)."""
    half_angle = np.radians(10.0)
    zb = 0.1 * np.tan(half_angle)
    section = [(0.05, 0.0), (-0.05, zb), (-0.05, -zb)]
    wedge = trimesh.convex.convex_hull(np.array([[x, y, z] for y in (-0.05, 0.05) for x, z in section]))
    n1 = np.array([np.sin(half_angle), 0.0, np.cos(half_angle)])
    d = toward * n1 + (1 - toward) * n1 * [1, 0, -1]
    centre = np.array([0.05, 0.0, 0.0]) + 0.01 * d / np.linalg.norm(d)
    assert _capsule_sd(wedge, centre, [0, 1, 0], half=1e-4, radius=0.002) == pytest.approx(0.008, abs=1e-7)


def _box_sdf(p: np.ndarray, half: float) -> np.ndarray:
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def test_capsule_sunk_past_a_cube_edge_reads_its_deepest_point():
    """The core crosses the top face and its deepest point lies near the side face: the depth is
    r + max(-sdf) over the core (analytic box SDF, densely sampled), not the depth below the top plane."""
    cube = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    centre, axis, half, radius = np.array([0.035, 0.0, 0.046]), np.array([1.0, 0.0, -0.3]), 0.02, 0.005
    u = axis / np.linalg.norm(axis)
    core = centre + np.linspace(-half, half, 20001)[:, None] * u
    expected = -(radius + max(-_box_sdf(core, 0.05).min(), 0.0))
    assert _capsule_sd(cube, centre, axis, half, radius) == pytest.approx(expected, abs=6e-5)


def test_open_mesh_side_comes_from_the_winding_number():
    """A box without its top (an open cup): beside a wall is outside, through a wall is inside."""
    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    cup = trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.5], process=False)
    assert not cup.is_watertight
    assert _capsule_sd(cup, [0.0, 0.05 + 0.003 + 0.008, 0.0], [1, 0, 0], half=0.02, radius=0.008) == pytest.approx(
        0.003, abs=1e-7
    )
    assert _capsule_sd(cup, [0.0, 0.05 - 0.003 + 0.008, 0.0], [1, 0, 0], half=0.02, radius=0.008) == pytest.approx(
        -0.003, abs=6e-5
    )


def test_meter_agrees_with_mujoco_on_a_convex_object():
    """Capsules near a box (closed, convex): the meter's signed distance equals MuJoCo's mj_geomDistance."""
    import mujoco

    box = trimesh.creation.box(extents=[0.1, 0.06, 0.08])
    spec = mujoco.MjSpec()
    spec.option.ccd_iterations, spec.option.ccd_tolerance = 200, 1e-10
    mesh = spec.add_mesh(name="box")
    mesh.uservert = box.vertices.reshape(-1).astype(np.float32)
    mesh.userface = box.faces.reshape(-1).astype(np.int32)
    spec.worldbody.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="box")
    body = spec.worldbody.add_body(name="capsule", mocap=True)
    body.add_geom(name="capsule", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.008, 0.02, 0.0])
    model = spec.compile()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(40):
        rot = Rotation.random(random_state=rng).as_matrix()
        centre = rng.uniform(-1, 1, 3) * np.array([0.07, 0.05, 0.06])
        data.mocap_pos[0], data.mocap_quat[0] = centre, Rotation.from_matrix(rot).as_quat()[[3, 0, 1, 2]]
        mujoco.mj_kinematics(model, data)
        truth = mujoco.mj_geomDistance(model, data, 0, 1, 0.05, np.zeros(6))
        if not -0.002 < truth < 0.02:  # clear or shallow: where both define the same depth
            continue
        ours = _capsule_sd(box, centre, rot[:, 2], 0.02, 0.008)
        assert ours == pytest.approx(truth, abs=1e-4), (centre, truth, ours)
        checked += 1
    assert checked >= 10
