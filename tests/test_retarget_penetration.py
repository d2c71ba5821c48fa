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
