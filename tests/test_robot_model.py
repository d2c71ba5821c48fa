"""The project's MuJoCo model of the xArm7 + XHAND1: structure, contacts, actuators, physics sanity, CLI.

Needs no shared data: reference numbers come from ``docs/robot.md`` (sections Inertials,
Zero-pose check and Mounting) and from :mod:`contrack.robot.spec`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import h5py
import mujoco
import numpy as np
import pytest

from contrack.cli import robot_cmd
from contrack.core.errors import UserError
from contrack.robot import spec as rs
from contrack.robot.kinematics import RobotKinematics
from contrack.robot.mjcf import (
    COLLISION_GROUP,
    ROBOT_CONAFFINITY,
    ROBOT_CONTYPE,
    RobotModelConfig,
    robot_spec,
)
from contrack.robot.scene import add_free_body, build_robot_spec, object_contact_kwargs

BIMANUAL = ([1, 0], np.array([[0.0, -0.4, 0.0], [0.0, 0.4, 0.0]]))
LAYOUTS = {
    "left": ([0], np.zeros((1, 3))),
    "right": ([1], np.zeros((1, 3))),
    "bimanual": BIMANUAL,
    "bimanual_left_first": ([0, 1], np.array([[0.0, 0.4, 0.0], [0.0, -0.4, 0.0]])),
}

ARM_HOME = np.array([0.0, -0.247, 0.0, 0.909, 0.0, 1.15644, 0.0])
"""Menagerie's xArm7 ``home`` keyframe (docs/robot.md#neutral-postures): hand in front of the base, above the ground."""


def reference_pose(side: str) -> np.ndarray:
    """Arm at home, every hand joint at 40 % of its range: a relaxed half-closed hand (19,)."""
    lim = rs.joint_limits(side)
    hand = lim.lower[rs.HAND_SLICE] + 0.4 * (lim.upper[rs.HAND_SLICE] - lim.lower[rs.HAND_SLICE])
    return np.concatenate([ARM_HOME, hand])


def compile_scene(name: str, config: RobotModelConfig | None = None):
    is_rhand, base = LAYOUTS[name]
    spec, layout = build_robot_spec(is_rhand, base, config=config)
    model = spec.compile()
    return model, mujoco.MjData(model), layout, layout.bind(model)


def robot_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    return np.array(
        [
            g
            for g in range(model.ngeom)
            if model.geom(g).name != "ground" and (model.geom_contype[g] or model.geom_conaffinity[g])
        ]
    )


# ---- structure ------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(LAYOUTS))
def test_scene_compiles_with_expected_layout(name):
    model, _, layout, ids = compile_scene(name)
    n_hands = len(LAYOUTS[name][0])
    assert model.nq == model.nv == model.nu == rs.N_ARM_HAND * n_hands
    assert model.opt.timestep == pytest.approx(1.0 / 120.0)
    np.testing.assert_allclose(model.opt.gravity, [0.0, 0.0, -9.81])
    assert ids.qpos_adr.shape == ids.dof_adr.shape == ids.actuator_id.shape == (n_hands, rs.N_ARM_HAND)
    assert ids.tip_site.shape == (n_hands, 5) and ids.collision_geom.shape == (n_hands, 12)
    for h, side in enumerate(layout.sides):
        assert side == rs.side_of(LAYOUTS[name][0][h])
        assert [model.joint(j).name for j in ids.joint_id[h]] == rs.model_joint_names(side)
        assert [model.actuator(a).name for a in ids.actuator_id[h]] == rs.model_joint_names(side)
        np.testing.assert_array_equal(model.actuator_trnid[ids.actuator_id[h], 0], ids.joint_id[h])
        assert model.body(ids.palm_body[h]).name == f"{side}_hand_link"
        assert [model.site(s).name for s in ids.tip_site[h]] == [rs.TIP_LINKS[f].format(side=side) for f in rs.FINGERS]
        base_body = model.body(f"{side}_link_base")
        np.testing.assert_allclose(model.body_pos[base_body.id], LAYOUTS[name][1][h])
        np.testing.assert_allclose(model.body_quat[base_body.id], [1, 0, 0, 0])


def test_duplicate_side_rejected():
    with pytest.raises(ValueError):
        build_robot_spec([1, 1], np.zeros((2, 3)))


@pytest.mark.parametrize("side", rs.SIDES)
def test_masses_are_physical(side):
    model = robot_spec(side).compile()
    for b in range(1, model.nbody):
        assert model.body_mass[b] > 1e-3, model.body(b).name
        inertia = model.body_inertia[b]
        assert (inertia > 0).all(), model.body(b).name
        assert inertia.sum() >= 2 * inertia.max() - 1e-12, model.body(b).name  # triangle inequality
    hand = [b for b in range(model.nbody) if "_hand_" in model.body(b).name]
    arm = [model.body(f"{side}_link{i}").id for i in range(1, 8)]
    # XHAND1: 1.1 kg (the XH-B links sum to 1.1125 / 1.1037 kg); xArm7 links 1-7 (docs/robot.md#inertials).
    assert model.body_mass[hand].sum() == pytest.approx(1.1, abs=0.02)
    assert model.body_mass[arm].sum() == pytest.approx(10.4315, abs=1e-6)


@pytest.mark.parametrize("side", rs.SIDES)
def test_zero_pose_frames_match_notes(side):
    """Notes 1.10 (tips in the palm frame at q = 0) and 3 (palm in the base frame at q = 0)."""
    kin = RobotKinematics([int(side == "right")], np.zeros((1, 3)))
    out = kin.fk(np.zeros((1, 1, rs.N_ARM_HAND)))
    np.testing.assert_allclose(out.palm_pos[0, 0], [0.206, 0.0, 0.1135], atol=1e-4)
    sign = 1.0 if side == "right" else -1.0
    tips_palm = (out.tips[0, 0] - out.palm_pos[0, 0]) @ out.palm_rot[0, 0]
    thumb = [0.15684, 0.02211, -0.02872] if side == "right" else [0.15660, -0.02210, -0.02872]
    expected = [
        thumb,
        [0.0265, 0.0065 * sign, -0.20575],
        [0.004, 0.0065 * sign, -0.20625],
        [-0.016, 0.0065 * sign, -0.20325],
        [-0.036, 0.0065 * sign, -0.20025],
    ]
    np.testing.assert_allclose(tips_palm, expected, atol=2e-5)
    if side == "right":
        np.testing.assert_allclose(out.tips[0, 0, 2], [0.2122, -0.0040, -0.0928], atol=1e-4)


# ---- contacts -------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["left", "right", "bimanual"])
def test_collision_geoms_only_on_the_12_hand_links(name):
    model, _, layout, ids = compile_scene(name)
    geoms = robot_geom_ids(model)
    np.testing.assert_array_equal(np.sort(geoms), np.sort(ids.robot_geoms))
    for h, side in enumerate(layout.sides):
        bodies = [model.body(b).name for b in model.geom_bodyid[ids.collision_geom[h]]]
        assert bodies == [f"{side}_{s}" for s in rs.COLLISION_LINK_SUFFIXES]
    assert (model.geom_group[geoms] == COLLISION_GROUP).all()
    assert set(model.geom_type[geoms].tolist()) <= {int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_CAPSULE)}
    assert model.npair == 0 and model.nexclude == 0


def test_no_robot_robot_contact_possible():
    model, _, _, ids = compile_scene("bimanual")
    g = ids.robot_geoms
    contype, conaff = model.geom_contype[g], model.geom_conaffinity[g]
    assert (contype == ROBOT_CONTYPE).all() and (conaff == ROBOT_CONAFFINITY).all()
    assert not ((contype[:, None] & conaff[None, :]) | (contype[None, :] & conaff[:, None])).any()
    ground = model.geom("ground").id
    obj = object_contact_kwargs()
    for ct, ca in [
        (obj["contype"], obj["conaffinity"]),
        (model.geom_contype[ground], model.geom_conaffinity[ground]),
        (1, 1),
    ]:  # objects, the ground, and MuJoCo's default geom all touch the hands
        assert ((contype & ca) | (ct & conaff)).all()


def test_object_touches_hand_but_hand_never_touches_itself():
    is_rhand, base = BIMANUAL
    q = np.stack([reference_pose(rs.side_of(v)) for v in is_rhand])
    q[:, rs.N_ARM :] = np.stack([rs.joint_limits(rs.side_of(v)).upper[rs.HAND_SLICE] for v in is_rhand])  # fist
    fk = RobotKinematics(is_rhand, base).fk(q[None])
    # a ball 2 cm in front of the right palm (palm normal +y), overlapping the palm box
    centre = fk.palm_pos[0, 0] + fk.palm_rot[0, 0] @ np.array([0.0, 0.035, -0.06])
    spec, layout = build_robot_spec(is_rhand, base)
    ball = add_free_body(spec, "ball", pos=centre)
    ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0], mass=0.05, **object_contact_kwargs())
    model = spec.compile()
    data = mujoco.MjData(model)
    ids = layout.bind(model)
    assert model.nq == 2 * rs.N_ARM_HAND + 7
    data.qpos[ids.qpos_adr] = q
    mujoco.mj_forward(model, data)
    robot = set(ids.robot_geoms.tolist())
    pairs = {(int(c.geom1), int(c.geom2)) for c in data.contact[: data.ncon]}
    assert pairs, "the ball overlapping the palm must make contact"
    assert all(not (a in robot and b in robot) for a, b in pairs)
    palm_geom = int(ids.collision_geom[0, rs.COLLISION_LINK_SUFFIXES.index("hand_link")])
    assert any(palm_geom in p and model.geom(p[1 - p.index(palm_geom)]).bodyid == model.body("ball").id for p in pairs)


# ---- actuators ------------------------------------------------------------------------------------


@pytest.mark.parametrize("side", rs.SIDES)
def test_actuators_are_position_servos_per_spec(side):
    model = robot_spec(side).compile()
    lim = rs.joint_limits(side)
    kp = np.r_[[rs.ARM_KP] * rs.N_ARM, [rs.HAND_KP] * rs.N_HAND]
    kd = np.r_[[rs.ARM_KD] * rs.N_ARM, [rs.HAND_KD] * rs.N_HAND]
    effort = np.r_[[rs.ARM_EFFORT] * rs.N_ARM, [rs.HAND_EFFORT] * rs.N_HAND]
    assert model.nu == rs.N_ARM_HAND
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], kp)
    np.testing.assert_allclose(model.actuator_biasprm[:, :3], np.c_[np.zeros(rs.N_ARM_HAND), -kp, -kd])
    np.testing.assert_allclose(model.actuator_forcerange, np.c_[-effort, effort])
    np.testing.assert_allclose(model.actuator_ctrlrange, np.c_[lim.lower, lim.upper])
    assert model.actuator_forcelimited.all() and model.actuator_ctrllimited.all()
    np.testing.assert_array_equal(model.actuator_trnid[:, 0], np.arange(rs.N_ARM_HAND))
    cfg = RobotModelConfig()
    np.testing.assert_allclose(model.dof_armature, [cfg.arm_armature] * 7 + [cfg.hand_armature] * 12)


# ---- physics sanity -------------------------------------------------------------------------------


def _simulate(model, data, ids, q_ref, q_start, seconds):
    mujoco.mj_resetData(model, data)
    data.qpos[ids.qpos_adr] = q_start
    data.ctrl[ids.actuator_id] = q_ref
    worst = np.zeros_like(q_ref)
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        worst = np.maximum(worst, np.abs(data.qpos[ids.qpos_adr] - q_ref))
    assert data.ncon == 0  # hands above the ground, no self-contact
    return worst, data.qpos[ids.qpos_adr] - q_ref


def test_bimanual_holds_pose_under_gravity():
    model, data, layout, ids = compile_scene("bimanual")
    q_ref = np.stack([reference_pose(s) for s in layout.sides])
    worst, _ = _simulate(model, data, ids, q_ref, q_ref, 1.0)
    assert worst[:, rs.ARM_SLICE].max() < 0.01
    assert worst[:, rs.HAND_SLICE].max() < 0.05
    assert np.isfinite(data.qvel).all() and np.abs(data.qvel).max() < 0.05


def test_servos_recover_from_perturbation():
    model, data, layout, ids = compile_scene("bimanual")
    q_ref = np.stack([reference_pose(s) for s in layout.sides])
    offset = np.random.default_rng(0).uniform(-0.05, 0.05, q_ref.shape)
    _, final = _simulate(model, data, ids, q_ref, q_ref + offset, 2.0)
    assert np.abs(final[:, rs.ARM_SLICE]).max() < 0.01
    assert np.abs(final[:, rs.HAND_SLICE]).max() < 0.05


def test_without_gravity_compensation_the_arm_sags_by_tau_over_kp():
    """Static balance kp (ctrl - q) = gravity torque: checks masses, COMs and servo signs together."""
    model, data, layout, ids = compile_scene("bimanual", RobotModelConfig(gravcomp=0.0))
    q_ref = np.stack([reference_pose(s) for s in layout.sides])
    data.qpos[ids.qpos_adr] = q_ref
    mujoco.mj_forward(model, data)
    kp = np.r_[[rs.ARM_KP] * rs.N_ARM, [rs.HAND_KP] * rs.N_HAND]
    predicted = -data.qfrc_bias[ids.dof_adr] / kp
    _, final = _simulate(model, data, ids, q_ref, q_ref, 1.5)
    assert np.abs(predicted[:, rs.ARM_SLICE]).max() > 5e-3  # the arm really is loaded
    np.testing.assert_allclose(final, predicted, atol=2e-3)


# ---- CLI ------------------------------------------------------------------------------------------


def _write_clip(path: Path, qpos: np.ndarray, is_rhand, base) -> Path:
    with h5py.File(path, "w") as h5:
        h5["qpos"] = qpos.astype(np.float32)
        h5["is_rhand"] = np.asarray(is_rhand, dtype=np.uint8)
        h5["base_translation"] = np.asarray(base, dtype=np.float32)
    return path


def _run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="contrack")
    robot_cmd.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_fk_json_matches_kinematics(tmp_path, capsys):
    is_rhand, base = [0, 1], np.array([[0.0, 0.4, 0.0], [0.0, -0.4, 0.0]])
    rng = np.random.default_rng(1)
    qpos = np.stack([np.stack([reference_pose(rs.side_of(v)) for v in is_rhand])] * 4)
    qpos = qpos + rng.uniform(-0.05, 0.05, qpos.shape)
    clip = _write_clip(tmp_path / "clip.h5", qpos, is_rhand, base)
    assert _run_cli(["robot", "fk", str(clip), "--frame", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    fk = RobotKinematics(is_rhand, base.astype(np.float32)).fk(qpos.astype(np.float32))
    assert [h["side"] for h in report["hands"]] == ["left", "right"]
    for h, hand in enumerate(report["hands"]):
        np.testing.assert_allclose(hand["palm"], fk.palm_pos[2, h], atol=1e-12)
        assert list(hand["tips"]) == list(rs.FINGERS)
        np.testing.assert_allclose([hand["tips"][f] for f in rs.FINGERS], fk.tips[2, h], atol=1e-12)
    assert _run_cli(["robot", "fk", str(clip), "--frame", "3"]) == 0
    table = capsys.readouterr().out
    assert "hand 0 (left)" in table and "hand 1 (right)" in table and "pinky" in table


def test_cli_fk_errors_name_file_field_expectation(tmp_path):
    clip = _write_clip(tmp_path / "one.h5", np.zeros((3, 1, rs.N_ARM_HAND)), [1], np.zeros((1, 3)))
    with pytest.raises(UserError, match=r"one\.h5: qpos: frame 3 .*expected 0 <= frame < 3"):
        _run_cli(["robot", "fk", str(clip), "--frame", "3"])
    with pytest.raises(UserError, match="frame -1"):
        _run_cli(["robot", "fk", str(clip), "--frame", "-1"])
    bad = tmp_path / "bad.h5"
    with h5py.File(bad, "w") as h5:
        h5["qpos"] = np.zeros((3, 1, 18))
        h5["is_rhand"] = np.ones(1, np.uint8)
        h5["base_translation"] = np.zeros((1, 3))
    with pytest.raises(UserError, match=r"bad\.h5: qpos: shape \(3, 1, 18\)"):
        _run_cli(["robot", "fk", str(bad)])
    missing = tmp_path / "missing.h5"
    with h5py.File(missing, "w") as h5:
        h5["qpos"] = np.zeros((3, 1, rs.N_ARM_HAND))
    with pytest.raises(UserError, match=r"missing\.h5: is_rhand: missing"):
        _run_cli(["robot", "fk", str(missing)])
    with pytest.raises(UserError, match="no such file"):
        _run_cli(["robot", "fk", str(tmp_path / "nope.h5")])
