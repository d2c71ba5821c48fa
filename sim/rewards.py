"""The paper's reward terms (appendix "Reward Specification"), vectorised over environments.

Every function takes arrays with a leading env axis N and returns (N,) kernels in [0, 1];
:func:`reward_terms` weights them, scales by ``dt_scale = 1/60`` (as the release) and groups them:

* ``rg`` (task): ``tracking_obj_pos``, ``tracking_obj_rot``;
* ``rs`` (style): ``tracking_arm``, ``tracking_finger``, ``contact_reward``, ``contact_distance_reward``;
* ``rp`` (penalty): ``qvel_penalty_{arm,finger,obj_pos,obj_rot}``, ``qacc_penalty_{arm,finger,obj_pos,obj_rot}``.

Shapes: joints (N, H, 19) clip order (7 arm, then 12 finger joints); objects (N, O, 3) positions and
(N, O, 4) xyzw quaternions; velocities world frame; contacts (N, O, H, L) bool and (N, O, H, L, 3)
object-frame points (any value where the flag is 0).

Acceleration terms: ``a = (v_t - v_{t-1}) / acc_dt`` where ``v_{t-1}`` is the velocity after the previous
action step (or the reset state's velocity on an episode's first step) and ``acc_dt`` one action step
(1/60 s). The release divides by the same step but never updates its previous-velocity buffer, so its
"acceleration" is ``(v_t - v_reset) * 60``; we implement the intended step-to-step difference.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from contrack.robot.spec import ARM_SLICE, HAND_SLICE
from contrack.sim.config import RewardConfig
from contrack.core.rotations import quat_angle as quat_angle_err

TASK_TERMS = ("tracking_obj_pos", "tracking_obj_rot")
STYLE_TERMS = ("tracking_arm", "tracking_finger", "contact_reward", "contact_distance_reward")
PENALTY_TERMS = (
    "qvel_penalty_arm", "qvel_penalty_finger", "qvel_penalty_obj_pos", "qvel_penalty_obj_rot",
    "qacc_penalty_arm", "qacc_penalty_finger", "qacc_penalty_obj_pos", "qacc_penalty_obj_rot",
)  # fmt: skip
TERM_NAMES = TASK_TERMS + STYLE_TERMS + PENALTY_TERMS
GROUPS = {"rg": TASK_TERMS, "rs": STYLE_TERMS, "rp": PENALTY_TERMS}


def _mean_sq(x: np.ndarray) -> np.ndarray:
    """mse over every axis but the first: ``||x||^2 / m``."""
    return np.mean(np.square(x.reshape(len(x), -1)), axis=1)


def tracking_obj_pos(obj_pos: np.ndarray, obj_pos_ref: np.ndarray, sigma: float) -> np.ndarray:
    """``exp(-mse(p - p_ref) / sigma^2)``, mse over objects and xyz."""
    return np.exp(-_mean_sq(obj_pos - obj_pos_ref) / sigma**2)


def tracking_obj_rot(obj_quat: np.ndarray, obj_quat_ref: np.ndarray, sigma: float) -> np.ndarray:
    """``exp(-theta_bar^2 / sigma^2)`` with ``theta_bar`` the mean over objects of ``2 acos |<q, q_ref>|``."""
    theta = quat_angle_err(obj_quat, obj_quat_ref).mean(axis=1)
    return np.exp(-np.square(theta) / sigma**2)


def tracking_joints(q: np.ndarray, q_ref: np.ndarray, sigma: float) -> np.ndarray:
    """``exp(-mse(q - q_ref) / sigma^2)`` over the given joints of every hand."""
    return np.exp(-_mean_sq(q - q_ref) / sigma**2)


def velocity_penalty(v: np.ndarray, sigma: float) -> np.ndarray:
    """``1 - exp(-mse(v) / sigma^2)``."""
    return 1.0 - np.exp(-_mean_sq(v) / sigma**2)


def acceleration_penalty(v: np.ndarray, v_prev: np.ndarray, dt: float, sigma: float) -> np.ndarray:
    """``1 - exp(-mse(a) / sigma^2)`` with the finite-difference acceleration ``a = (v - v_prev) / dt``.

    ``v_prev`` must be the velocity one action step earlier: the environment updates it after **every**
    step (and sets it from the reset state's velocity at a reset), and ``dt`` is one action step (1/60 s).
    The release divides by the same step but never updates its buffer (it penalises ``v - v_reset``);
    we deliberately do not reproduce that.
    """
    return velocity_penalty((v - v_prev) / dt, sigma)


def contact_reward(c_sim: np.ndarray, c_ref: np.ndarray) -> np.ndarray:
    """Per hand the fraction of links with a matched contact (some object where sim and ref are both 1),
    averaged over hands. (N, O, H, L) -> (N,)."""
    matched = np.any(c_sim & c_ref, axis=1)  # (N, H, L)
    return matched.mean(axis=(1, 2))


def contact_distance_reward(
    c_sim: np.ndarray, y_sim: np.ndarray, c_ref: np.ndarray, y_ref: np.ndarray, sigma: float
) -> np.ndarray:
    """Per (hand, link) with matches m_o = c_sim & c_ref: ``d^2 = sum_o m_o |y - y_ref|^2 / sum_o m_o`` and
    ``exp(-d^2 / sigma^2)``; per hand the mean over links with a match (0 when none); mean over hands."""
    m = (c_sim & c_ref).astype(np.float64)  # (N, O, H, L)
    sq = np.sum(np.square(y_sim - y_ref), axis=-1)  # (N, O, H, L)
    count = m.sum(axis=1)  # (N, H, L)
    d2 = (m * sq).sum(axis=1) / np.maximum(count, 1.0)
    has = count > 0
    r_link = np.where(has, np.exp(-d2 / sigma**2), 0.0)
    n_links = has.sum(axis=2)  # (N, H)
    per_hand = r_link.sum(axis=2) / np.maximum(n_links, 1)
    return per_hand.mean(axis=1)


@lru_cache(maxsize=32)
def _weights(cfg: RewardConfig) -> np.ndarray:
    """(14, 1) weight x dt_scale per term, TERM_NAMES order."""
    w = np.array([
        cfg.w_obj_pos, cfg.w_obj_rot, cfg.w_arm, cfg.w_finger, cfg.w_contact, cfg.w_contact_distance,
        cfg.w_qvel_arm, cfg.w_qvel_finger, cfg.w_qvel_obj_pos, cfg.w_qvel_obj_rot,
        cfg.w_qacc_arm, cfg.w_qacc_finger, cfg.w_qacc_obj_pos, cfg.w_qacc_obj_rot,
    ]) * cfg.dt_scale  # fmt: skip
    return w[:, None]


@lru_cache(maxsize=32)
def _inv_sigma2(cfg: RewardConfig) -> np.ndarray:
    """(12, 1) 1 / sigma^2 of the exponential kernels, in the order of ``reward_terms``' exponent stack."""
    sq, sv, sa = cfg.sigma_joint**2, cfg.sigma_vel**2, cfg.sigma_acc**2
    s = np.array([cfg.sigma_obj_pos**2, cfg.sigma_obj_rot**2, sq, sq, sv, sv, sv, sv, sa, sa, sa, sa])
    return (1.0 / s)[:, None]


@lru_cache(maxsize=64)
def _selectors(h: int, o: int, links: int) -> dict[str, np.ndarray]:
    """Constant matrices turning small-axis reductions into matmuls (much cheaper in numpy than ``sum``).

    ``joints`` (19 H, 2): column means over the arm / finger joints of all hands; ``objects`` (3 O, O):
    per-object sums of xyz; ``hands`` (H L, H): per-hand sums over links.
    """
    joints = np.zeros((19 * h, 2))
    n_arm, n_fin = ARM_SLICE.stop - ARM_SLICE.start, HAND_SLICE.stop - HAND_SLICE.start
    for k in range(h):
        joints[19 * k + ARM_SLICE.start : 19 * k + ARM_SLICE.stop, 0] = 1.0 / (h * n_arm)
        joints[19 * k + HAND_SLICE.start : 19 * k + HAND_SLICE.stop, 1] = 1.0 / (h * n_fin)
    objects = np.kron(np.eye(o), np.ones((3, 1)))
    hands = np.kron(np.eye(h), np.ones((links, 1)))
    return {"joints": joints, "objects": objects, "hands": hands}


def reward_terms(
    cfg: RewardConfig,
    *,
    q: np.ndarray,
    q_ref: np.ndarray,
    qd: np.ndarray,
    qd_prev: np.ndarray,
    obj_pos: np.ndarray,
    obj_pos_ref: np.ndarray,
    obj_quat: np.ndarray,
    obj_quat_ref: np.ndarray,
    obj_linvel: np.ndarray,
    obj_linvel_prev: np.ndarray,
    obj_angvel: np.ndarray,
    obj_angvel_prev: np.ndarray,
    c_sim: np.ndarray,
    y_sim: np.ndarray,
    c_ref: np.ndarray,
    y_ref: np.ndarray,
    aux: dict | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Weighted, dt-scaled terms ``{name: (N,)}`` and their groups ``{"rg", "rs", "rp": (N,)}``.

    Computes the same kernels as the single-term functions above (a test checks it), batched: squared
    errors reduced by matmuls with constant selector matrices, one exponential for the twelve kernels.
    When ``aux`` is a dict it receives intermediate errors: ``obj_pos_err`` / ``obj_rot_err`` (N, O) per
    object (m, rad), ``joint_err`` (N, 19 H) ``q - q_ref`` and ``contact_sq_dist`` (N, O, H, L).
    """
    n, h = q.shape[0], q.shape[1]
    n_obj, links = obj_pos.shape[1], c_sim.shape[-1]
    sel = _selectors(h, n_obj, links)
    inv_dt = 1.0 / cfg.acc_dt

    # joints: (N, 19 H) -> arm / finger mse, for position error, velocity, acceleration
    joint_err = (q - q_ref).reshape(n, -1)
    vel = qd.reshape(n, -1)
    acc = (vel - qd_prev.reshape(n, -1)) * inv_dt
    fam = np.concatenate([joint_err, vel, acc])  # (3N, 19 H)
    fam *= fam
    jm = (fam @ sel["joints"]).reshape(3, n, 2)  # [family, env, arm/finger]

    # objects: (N, 3 O) per family -> per-object squared norms (N, O)
    lin = obj_linvel.reshape(n, -1)
    ang = obj_angvel.reshape(n, -1)
    ofam = np.concatenate([
        (obj_pos - obj_pos_ref).reshape(n, -1), lin, ang,
        (lin - obj_linvel_prev.reshape(n, -1)) * inv_dt, (ang - obj_angvel_prev.reshape(n, -1)) * inv_dt,
    ])  # (5N, 3 O)  # fmt: skip
    ofam *= ofam
    per_obj = (ofam @ sel["objects"]).reshape(5, n, n_obj)
    om = per_obj.sum(axis=2) * (1.0 / (3 * n_obj)) if n_obj > 1 else per_obj[..., 0] * (1.0 / 3)
    dot = np.abs(np.einsum("nok,nok->no", obj_quat, obj_quat_ref))
    np.minimum(dot, 1.0, out=dot)
    theta_o = 2.0 * np.arccos(dot)  # (N, O)
    theta = theta_o.sum(axis=1) * (1.0 / n_obj) if n_obj > 1 else theta_o[:, 0]

    exponent = np.stack([
        om[0], theta * theta, jm[0, :, 0], jm[0, :, 1], jm[1, :, 0], jm[1, :, 1], om[1], om[2],
        jm[2, :, 0], jm[2, :, 1], om[3], om[4],
    ])  # fmt: skip
    exponent *= -_inv_sigma2(cfg)
    k = np.exp(exponent)
    kernels = np.empty((len(TERM_NAMES), n))
    kernels[:4] = k[:4]
    np.subtract(1.0, k[4:], out=kernels[6:])

    # contact terms (see contact_reward / contact_distance_reward)
    m = c_sim & c_ref  # (N, O, H, L)
    diff = y_sim - y_ref
    sq = np.einsum("nohlk,nohlk->nohl", diff, diff)
    if n_obj == 1:
        matched = m[:, 0]  # (N, H, L)
        mf = matched.astype(np.float64)
        count = mf
        d2 = sq[:, 0] * mf
    else:
        matched = m.any(axis=1)
        mf_o = m.astype(np.float64)
        count = mf_o.sum(axis=1)
        d2 = np.einsum("nohl,nohl->nhl", mf_o, sq) / np.maximum(count, 1.0)
        mf = matched.astype(np.float64)
    kernels[4] = mf.reshape(n, -1).sum(axis=1) * (1.0 / (h * links))
    r_link = np.exp(d2 * (-1.0 / cfg.sigma_contact**2))
    r_link *= mf
    per_hand = r_link.reshape(n, -1) @ sel["hands"]  # (N, H)
    n_links = mf.reshape(n, -1) @ sel["hands"]
    np.maximum(n_links, 1.0, out=n_links)
    per_hand /= n_links
    kernels[5] = per_hand.sum(axis=1) * (1.0 / h) if h > 1 else per_hand[:, 0]

    weighted = kernels * _weights(cfg)
    terms = dict(zip(TERM_NAMES, weighted.astype(np.float32)))
    groups = {
        "rg": (weighted[0] + weighted[1]).astype(np.float32),
        "rs": weighted[2:6].sum(axis=0).astype(np.float32),
        "rp": weighted[6:].sum(axis=0).astype(np.float32),
    }
    if aux is not None:
        aux["obj_pos_err"] = np.sqrt(per_obj[0])
        aux["obj_rot_err"] = theta_o
        aux["joint_err"] = joint_err
        aux["contact_sq_dist"] = sq
    return terms, groups
