"""The faithful SPIDER mode: virtual contact guidance annealed to zero, SPIDER's commit rule (the mean), K
randomised physics groups, ``--arm-scale``; today's object guidance stays the default."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from contrack.baselines.config import RobustConfig, SpiderConfig, WindowGuidanceSchedule, with_arm_scale
from contrack.baselines.sampling import SamplingConfig
from contrack.baselines.spider import SpiderPlanner, robust_group_params, run_spider
from contrack.contacts.link_groups import link_names
from contrack.datasets.clip import ContactSet, ContactTrack, write_clip
from contrack.datasets.toy import make_toy_clip
from contrack.evaluation.perturbation import PerturbationConfig, draw_perturbations
from contrack.evaluation.trajectory_eval import evaluate_trajectory
from contrack.robot.spec import N_ARM
from contrack.sim.config import EnvConfig, SimConfig
from contrack.sim.env import TrackingEnv

CONTACT = with_arm_scale(
    SpiderConfig(
        sampling=SamplingConfig(num_samples=8, max_iterations=4),
        guidance=WindowGuidanceSchedule(mode="contact"),
        robust=RobustConfig(groups=2),
        threads=2,
        seed=0,
    ),
    0.01,
)


@pytest.fixture(scope="module")
def toy_path(tmp_path_factory):
    """The toy carry with reference link contacts: thumb, index and middle tips on the box's faces."""
    path = tmp_path_factory.mktemp("spider_faithful") / "toy_box.h5"
    clip = make_toy_clip(seconds=1.0, box_half=0.05)
    names = link_names()
    t = clip.num_frames
    flags = np.zeros((t, 1, len(names)), dtype=np.uint8)
    points = np.full((t, 1, len(names), 3), np.nan, dtype=np.float32)
    for name, point in (
        ("thumb_link2", (0.05, 0.0, 0.0)),
        ("index_link2", (-0.05, 0, 0)),
        ("middle_link2", (-0.05, 0.0, 0.02)),
    ):
        flags[:, 0, names.index(name)] = 1
        points[:, 0, names.index(name)] = point
    clip = dataclasses.replace(clip, link_contacts=ContactSet(list(names), [ContactTrack(flags, points)]))
    write_clip(clip, path)
    return path


@pytest.fixture(scope="module")
def contact_run(toy_path):
    out = toy_path.parent / "contact.h5"
    # with the progress bar: SPIDER's commit rule leaves the committed cost unevaluated (None), which the bar
    # must show without failing
    return run_spider(toy_path, CONTACT, out=out, progress=True), out


def test_config_names_and_defaults():
    default = SpiderConfig()
    assert default.guidance.mode == "object" and default.commit_rule == "best" and default.method == "spider"
    assert CONTACT.commit_rule == "mean" and CONTACT.method == "spider-contact-robust2-arm0.01"
    assert dataclasses.replace(CONTACT, commit="best").method == "spider-contact-best-robust2-arm0.01"
    assert with_arm_scale(default, 0.15).method == "spider"
    assert CONTACT.arm_max_offset == 0.01 and CONTACT.arm_noise == pytest.approx(0.002)
    with pytest.raises(ValueError):
        with_arm_scale(default, 0.0)
    with pytest.raises(ValueError):
        dataclasses.replace(default, robust=RobustConfig(groups=0)).validate()


def test_contact_guidance_pulls_the_object_and_zero_gain_is_exact(toy_path):
    cfg = EnvConfig(num_envs=2, sim=SimConfig(nthread=1))
    guided, plain = TrackingEnv(toy_path, cfg), TrackingEnv(toy_path, cfg)
    try:
        q = np.tile(guided.q_ref[1], (2, 1))
        guided.set_contact_gain(np.array([0.0, 200.0]))
        guided.step_targets(q)
        plain.step_targets(q)
        w = guided.guidance.wrench
        assert guided.guidance.contact_controller is not None
        assert guided.guidance.contact_controller.sites.any()  # the toy's fingers touch the box
        assert np.abs(w[0]).max() == 0.0 and np.abs(w[1]).max() > 0.0
        s_g, s_p = guided.capture_states(np.arange(2)), plain.capture_states(np.arange(2))
        np.testing.assert_array_equal(s_g[0], s_p[0])  # gain 0: bit-identical to the unguided env
        assert not np.array_equal(s_g[1], s_p[1])
        guided.set_contact_gain(0.0)
        guided.step_targets(np.tile(guided.q_ref[2], (2, 1)))
        assert np.abs(guided.guidance.wrench).max() == 0.0 and (guided.contact_gain == 0.0).all()
    finally:
        guided.close()
        plain.close()


def test_robust_groups_reach_the_sample_worlds(toy_path):
    params = robust_group_params(CONTACT)
    np.testing.assert_array_equal(params.table()[0], 1.0)  # group 0 is the nominal world
    assert not np.allclose(params.table()[1], 1.0)
    np.testing.assert_array_equal(params.table(), robust_group_params(CONTACT).table())  # seeded
    # never one of the perturbed evaluation's worlds (same seed): the sampler does not optimise in its test worlds
    evaluation = draw_perturbations(PerturbationConfig(episodes=64, seed=CONTACT.seed)).params.table()
    assert not np.isclose(evaluation[:, None, :], params.table()[None, 1:, :]).all(axis=-1).any()
    planner = SpiderPlanner(toy_path, CONTACT)
    try:
        assert planner.env.num_envs == 16
        table = planner.env.physics_params.table()
        np.testing.assert_array_equal(table[:8], 1.0)
        np.testing.assert_array_equal(table[8:], np.tile(params.table()[1], (8, 1)))
        assert (planner.exec_env.physics_params.table() == 1.0).all()  # commits run in the nominal world
        # the worst group scores a sample: its cost is at least the nominal world's
        q = planner.targets(0, np.zeros(planner.dim), np.zeros((8, 4, planner.dim)), 24)
        q[1:, :, :N_ARM] += 0.05 * np.arange(1, 8)[:, None, None]  # samples that differ
        state = planner.env.reference_states()[0]
        worst = planner.rollout_costs(state, 0, q, 0.0)
    finally:
        planner.close()
    single = SpiderPlanner(toy_path, dataclasses.replace(CONTACT, robust=RobustConfig(groups=1)))
    try:
        nominal = single.rollout_costs(state, 0, q, 0.0)
    finally:
        single.close()
    assert (worst >= nominal).all() and (worst > nominal).any()


def test_contact_guidance_is_annealed_to_exactly_zero_in_the_final_resimulation(contact_run, toy_path):
    result, out = contact_run
    k_g = CONTACT.guidance.num_guided(4)
    gains = CONTACT.guidance.gains(4)
    assert gains[0] > 0 and (gains[k_g:] == 0.0).all() and gains[-1] == 0.0
    for w in result.windows:
        assert w.gains[:k_g] == pytest.approx(gains[:k_g].tolist()) and w.gains[-1] == 0.0
        assert w.committed_cost is None  # SPIDER commits the mean, which it never evaluated
    # the committed rollouts (gain 0) are the re-simulation from frame 0 bit for bit, and a fresh env without
    # any guidance channel reproduces the file's metrics
    assert result.resim_exact
    traj = result.trajectory
    assert traj.method == "spider-contact-robust2-arm0.01" and traj.params["guidance_mode"] == "contact"
    assert traj.params["commit_rule"] == "mean" and traj.params["guidance_gains"][-1] == 0.0
    assert len(traj.params["robust_groups"]) == 2
    fresh = evaluate_trajectory(out)
    for key in ("progress", "obj_pos_err_m", "contact_f1"):
        assert fresh[key] == result.metrics[key]
    # --arm-scale 0.01: the arm never leaves 0.01 rad of the reference (the float32 rounding aside)
    ref = TrackingEnv(toy_path, EnvConfig(num_envs=1, sim=SimConfig(nthread=1)))
    try:
        offset = traj.q_target.reshape(traj.num_frames, -1) - ref.q_ref[: traj.num_frames]
    finally:
        ref.close()
    assert np.abs(offset[:, :N_ARM]).max() <= 0.01 + 1e-6
    assert np.abs(offset[:, :N_ARM]).max() > 0.0
