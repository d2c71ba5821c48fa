"""Every reward term against a hand computation on crafted states (paper table, release weights, x 1/60)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from contrack.sim.config import RewardConfig
from contrack.sim.rewards import (
    GROUPS,
    TERM_NAMES,
    acceleration_penalty,
    contact_distance_reward,
    contact_reward,
    reward_terms,
)

DT = 1.0 / 60.0
N, H, O, L = 2, 2, 2, 10


def _zero_case() -> dict:
    ident = np.tile([0.0, 0.0, 0.0, 1.0], (N, O, 1))
    z = lambda *s: np.zeros(s)  # noqa: E731
    return dict(
        q=z(N, H, 19),
        q_ref=z(N, H, 19),
        qd=z(N, H, 19),
        qd_prev=z(N, H, 19),
        obj_pos=z(N, O, 3),
        obj_pos_ref=z(N, O, 3),
        obj_quat=ident.copy(),
        obj_quat_ref=ident.copy(),
        obj_linvel=z(N, O, 3),
        obj_linvel_prev=z(N, O, 3),
        obj_angvel=z(N, O, 3),
        obj_angvel_prev=z(N, O, 3),
        c_sim=np.zeros((N, O, H, L), bool),
        y_sim=z(N, O, H, L, 3),
        c_ref=np.zeros((N, O, H, L), bool),
        y_ref=z(N, O, H, L, 3),
    )


def test_perfect_tracking_gives_the_maximum_task_and_no_penalty():
    terms, groups = reward_terms(RewardConfig(), **_zero_case())
    assert set(terms) == set(TERM_NAMES) and set(groups) == {"rg", "rs", "rp"}
    np.testing.assert_allclose(groups["rg"], 1000 / 60, rtol=1e-6)
    np.testing.assert_allclose(groups["rs"], 20 / 60, rtol=1e-6)  # no contacts: only the joint terms
    np.testing.assert_allclose(groups["rp"], 0.0, atol=1e-7)


def test_each_tracking_and_velocity_term_by_hand():
    s = _zero_case()
    s["obj_pos"][0, 0] = [0.01, 0.02, 0.03]  # env 0, object 0
    s["obj_quat"][0, 1] = [0.0, 0.0, np.sin(0.15), np.cos(0.15)]  # env 0, object 1: 0.3 rad about z
    s["q"][0, :, :7] = 0.1  # every arm joint of both hands off by 0.1
    s["q"][0, 0, 7:10] = 0.2  # 3 finger joints of hand 0 off by 0.2
    s["qd"][0, :, :7] = 0.5
    s["qd"][0, 1, 7:] = 2.0  # hand 1's 12 finger joints
    s["obj_linvel"][0, 0] = [1.0, 0.0, 0.0]
    s["obj_angvel"][0, 1] = [0.0, 3.0, 0.0]
    terms, groups = reward_terms(RewardConfig(), **s)

    mse_p = (0.01**2 + 0.02**2 + 0.03**2) / 6  # over 2 objects x 3
    expect = {
        "tracking_obj_pos": 500 * np.exp(-mse_p / 0.05**2),
        "tracking_obj_rot": 500 * np.exp(-((0.3 / 2) ** 2) / 0.5**2),  # mean angle over 2 objects: 0.15
        "tracking_arm": 10 * np.exp(-0.01 / 0.25),
        "tracking_finger": 10 * np.exp(-(3 * 0.04 / 24) / 0.25),
        "qvel_penalty_arm": -1 * (1 - np.exp(-0.25)),
        "qvel_penalty_finger": -1 * (1 - np.exp(-(12 * 4.0 / 24))),
        "qvel_penalty_obj_pos": -1 * (1 - np.exp(-1.0 / 6)),
        "qvel_penalty_obj_rot": -0.1 * (1 - np.exp(-9.0 / 6)),
        # the previous velocities are zero: a = v / (1/60)
        "qacc_penalty_arm": -10 * (1 - np.exp(-(30.0**2) / 50**2)),
        "qacc_penalty_finger": -10 * (1 - np.exp(-(12 * 120.0**2 / 24) / 50**2)),
        "qacc_penalty_obj_pos": -100 * (1 - np.exp(-(60.0**2 / 6) / 50**2)),
        "qacc_penalty_obj_rot": -10 * (1 - np.exp(-(180.0**2 / 6) / 50**2)),
    }
    for name, value in expect.items():
        np.testing.assert_allclose(terms[name][0], value * DT, rtol=1e-5, err_msg=name)
    # env 1 is the perfect case
    np.testing.assert_allclose(terms["tracking_obj_pos"][1], 500 * DT, rtol=1e-6)
    for g, names in GROUPS.items():
        np.testing.assert_allclose(groups[g], np.sum([terms[n] for n in names], axis=0), rtol=1e-6)


def test_acceleration_uses_the_previous_step_velocity():
    s = _zero_case()
    s["qd"][:, :, :7] = 1.0
    s["qd_prev"][:, :, :7] = 0.9  # the velocity one action step earlier
    s["obj_linvel"][:, 0] = [0.2, 0.0, 0.0]
    s["obj_linvel_prev"][:, 0] = [0.2, 0.0, 0.0]  # unchanged: zero acceleration
    terms, _ = reward_terms(RewardConfig(), **s)
    a = 0.1 / DT  # 6 rad/s^2
    np.testing.assert_allclose(terms["qacc_penalty_arm"], -10 * (1 - np.exp(-(a**2) / 2500)) * DT, rtol=1e-5)
    np.testing.assert_allclose(terms["qacc_penalty_obj_pos"], 0.0, atol=1e-9)
    np.testing.assert_allclose(
        acceleration_penalty(np.array([[1.0]]), np.array([[0.9]]), DT, 50.0), 1 - np.exp(-(a**2) / 2500)
    )


def test_contact_terms_by_hand():
    c_sim = np.zeros((1, O, H, L), bool)
    c_ref = np.zeros((1, O, H, L), bool)
    y_sim = np.zeros((1, O, H, L, 3))
    y_ref = np.zeros((1, O, H, L, 3))
    # hand 0, link 0: both on object 0, points 3 cm apart -> matched, d^2 = 0.03^2
    c_sim[0, 0, 0, 0] = c_ref[0, 0, 0, 0] = True
    y_sim[0, 0, 0, 0] = [0.03, 0.0, 0.0]
    # hand 0, link 1: sim on object 1, ref on object 0 -> no match
    c_sim[0, 1, 0, 1] = c_ref[0, 0, 0, 1] = True
    # hand 0, link 2: sim on both objects, ref on object 1 -> matched on object 1 only, d^2 = 0.015^2
    c_sim[0, 0, 0, 2] = c_sim[0, 1, 0, 2] = c_ref[0, 1, 0, 2] = True
    y_sim[0, 1, 0, 2] = [0.0, 0.015, 0.0]
    y_sim[0, 0, 0, 2] = [1.0, 1.0, 1.0]  # unmatched object: ignored
    # hand 0, link 3: matched on both objects: d^2 = mean of 0.01^2 and 0.03^2
    c_sim[0, :, 0, 3] = c_ref[0, :, 0, 3] = True
    y_ref[0, 0, 0, 3] = [0.0, 0.0, 0.01]
    y_ref[0, 1, 0, 3] = [0.0, 0.0, 0.03]
    # hand 1: reference contacts only (false negatives are not penalised)
    c_ref[0, 0, 1, 5] = True

    np.testing.assert_allclose(contact_reward(c_sim, c_ref), [(3 / 10 + 0 / 10) / 2])
    r0 = np.exp(-(0.03**2) / 0.03**2)
    r2 = np.exp(-(0.015**2) / 0.03**2)
    r3 = np.exp(-((0.01**2 + 0.03**2) / 2) / 0.03**2)
    expected = ((r0 + r2 + r3) / 3 + 0.0) / 2  # hand 1 has no match and adds 0
    np.testing.assert_allclose(contact_distance_reward(c_sim, y_sim, c_ref, y_ref, 0.03), [expected], rtol=1e-12)

    s = {k: v[:1] for k, v in _zero_case().items()}
    s.update(c_sim=c_sim, c_ref=c_ref, y_sim=y_sim, y_ref=y_ref)
    terms, groups = reward_terms(RewardConfig(), **s)
    np.testing.assert_allclose(terms["contact_reward"], 100 * 0.15 * DT, rtol=1e-6)
    np.testing.assert_allclose(terms["contact_distance_reward"], 100 * expected * DT, rtol=1e-6)
    np.testing.assert_allclose(groups["rs"], (20 + 100 * 0.15 + 100 * expected) * DT, rtol=1e-6)


def test_single_hand_contact_terms_are_not_halved():
    c = np.zeros((1, 1, 1, L), bool)
    c[0, 0, 0, :5] = True
    y = np.zeros((1, 1, 1, L, 3))
    assert contact_reward(c, c)[0] == pytest.approx(0.5)
    assert contact_distance_reward(c, y, c, y, 0.03)[0] == pytest.approx(1.0)


def _random_case(rng, n: int, h: int, o: int) -> dict:
    q = rng.normal(size=(n, h, 19)) * 0.3
    quat = rng.normal(size=(n, o, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    quat_ref = quat + rng.normal(size=quat.shape) * 0.2
    quat_ref /= np.linalg.norm(quat_ref, axis=-1, keepdims=True)
    v = lambda scale: rng.normal(size=(n, o, 3)) * scale  # noqa: E731
    return dict(
        q=q,
        q_ref=q + rng.normal(size=q.shape) * 0.2,
        qd=rng.normal(size=q.shape),
        qd_prev=rng.normal(size=q.shape),
        obj_pos=v(0.05),
        obj_pos_ref=v(0.05),
        obj_quat=quat,
        obj_quat_ref=quat_ref,
        obj_linvel=v(1.0),
        obj_linvel_prev=v(1.0),
        obj_angvel=v(1.0),
        obj_angvel_prev=v(1.0),
        c_sim=rng.random((n, o, h, L)) < 0.4,
        y_sim=rng.normal(size=(n, o, h, L, 3)) * 0.03,
        c_ref=rng.random((n, o, h, L)) < 0.4,
        y_ref=rng.normal(size=(n, o, h, L, 3)) * 0.03,
    )


@pytest.mark.parametrize("n, h, o", [(16, 1, 1), (16, 2, 1), (9, 2, 2), (5, 1, 3)])
def test_batched_terms_equal_the_per_term_reference(n, h, o):
    """Every row of the table: the batched computation equals the term's own reference kernel, with a distinct
    weight and width per term (so a term reading another term's weight, width or error would show)."""
    from contrack.sim.rewards import TERMS, RewardWidths, reference_terms

    rng = np.random.default_rng(n + 10 * h + 100 * o)
    widths = {t.name: t.width * (1.0 + 0.1 * i) for i, t in enumerate(TERMS) if t.width is not None}
    weights = {t.name: t.weight * (1.0 + 0.05 * i) for i, t in enumerate(TERMS)}
    for cfg in (RewardConfig(), RewardConfig(sigma=RewardWidths(**widths), acc_dt=1 / 30, **weights)):
        x = _random_case(rng, n, h, o)
        terms, groups = reward_terms(cfg, **x)
        ref = reference_terms(cfg, **x)
        assert list(terms) == list(ref) == list(TERM_NAMES) == [t.name for t in TERMS]
        for name in TERM_NAMES:
            assert np.abs(ref[name]).max() > 0, name  # the case exercises every term
            np.testing.assert_allclose(terms[name], ref[name], rtol=2e-6, atol=1e-9, err_msg=name)
        for g, names in GROUPS.items():
            np.testing.assert_allclose(groups[g], np.sum([ref[k] for k in names], axis=0), rtol=2e-6, atol=1e-8)


def test_reward_config_is_keyed_by_the_table():
    from contrack.sim.rewards import TERMS

    cfg = RewardConfig()
    for t in TERMS:
        assert getattr(cfg, t.name) == t.weight
        assert (getattr(cfg.sigma, t.name) == t.width) if t.width is not None else not hasattr(cfg.sigma, t.name)
    assert {t.group for t in TERMS} == set(GROUPS) and sum(len(v) for v in GROUPS.values()) == len(TERMS)
    with pytest.raises(ValueError, match="sigma.tracking_arm must be > 0"):
        RewardConfig(sigma=dataclasses.replace(cfg.sigma, tracking_arm=0.0))
