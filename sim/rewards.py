"""The paper's reward terms (appendix "Reward Specification") as one table, computed batched over environments.

:data:`TERMS` is the table: one :class:`RewardTerm` per term with its group, release weight, kernel width
and kernel. Everything else is built from it by name: :class:`RewardConfig` (one weight field per term,
``sigma.<term>`` the widths, e.g. ``env.rewards.contact_reward`` / ``env.rewards.sigma.tracking_arm`` in a
command's configuration), :data:`TERM_NAMES`, :data:`GROUPS` and the index arrays of :func:`reward_terms`.
Adding a term is one table row plus its kernel: for an ``exp`` / ``penalty`` kernel the squared error it
reads (:func:`squared_errors`), and its per-term reference function (the readable form, used by the tests
to check the batched code term by term).

Groups (the trainer's channels): ``rg`` task, ``rs`` style, ``rp`` penalty. Every term enters as
``weight * kernel * dt_scale`` with ``dt_scale = 1/60`` (Isaac Lab's step_dt scaling, kept so returns are
comparable with the release). Kernels: ``exp`` = ``exp(-e / sigma^2)`` and ``penalty`` =
``1 - exp(-e / sigma^2)`` of a mean squared error ``e``; ``contact`` = per hand the fraction of links with
a matched contact; ``contact_distance`` = the contact-point kernel of :func:`contact_distance_reward`.

Shapes: joints (N, H, 19) clip order (7 arm, then 12 finger joints); objects (N, O, 3) positions and
(N, O, 4) xyzw quaternions; velocities world frame; contacts (N, O, H, L) bool and (N, O, H, L, 3)
object-frame points (any value where the flag is 0).

Acceleration terms: ``a = (v_t - v_{t-1}) / acc_dt`` where ``v_{t-1}`` is the velocity after the previous
action step (or the reset state's velocity on an episode's first step) and ``acc_dt`` one action step
(1/60 s). The release divides by the same step but never updates its previous-velocity buffer, so its
"acceleration" is ``(v_t - v_reset) * 60``; we implement the intended step-to-step difference.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from dataclasses import dataclass, field, make_dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from contrack.core.rotations import quat_angle as quat_angle_err
from contrack.robot.spec import ARM_SLICE, HAND_SLICE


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


# ---------------------------------------------------------------------------------------------- the table

Reference = Callable[[dict[str, np.ndarray], Any, float], np.ndarray]
"""A term's single-term kernel: ``(inputs of reward_terms, sigma, acc_dt) -> (N,)``."""


@dataclass(frozen=True)
class RewardTerm:
    """One reward term (a row of :data:`TERMS`).

    Attributes:
        name: the term's name (its key in step results, its weight's name in :class:`RewardConfig`).
        group: ``"rg"`` task, ``"rs"`` style or ``"rp"`` penalty.
        weight: the release weight (the default of ``RewardConfig.<name>``; negative for penalties).
        width: kernel width sigma (default of ``RewardConfig.sigma.<name>``); None when the kernel has none.
        kernel: ``"exp"`` (``exp(-e / sigma^2)``), ``"penalty"`` (``1 - exp(-e / sigma^2)``), ``"contact"``
            or ``"contact_distance"`` (module docstring).
        error: the squared error ``e`` an ``exp`` / ``penalty`` kernel reads (a key of the batched
            computation's error table in :func:`reward_terms`); None for the contact kernels.
        reference: the single-term computation of the kernel (before weight and ``dt_scale``).
    """

    name: str
    group: str
    weight: float
    width: float | None
    kernel: str
    error: str | None
    reference: Reference = field(repr=False, compare=False)


def _arm(a: np.ndarray) -> np.ndarray:
    return a[..., ARM_SLICE]


def _fin(a: np.ndarray) -> np.ndarray:
    return a[..., HAND_SLICE]


# One reward term per row (hand-aligned); the formatter would put each field on a line of its own.
# fmt: off
TERMS: tuple[RewardTerm, ...] = (
    RewardTerm("tracking_obj_pos", "rg", 500.0, 0.05, "exp", "obj_pos",  # m
               lambda x, s, dt: tracking_obj_pos(x["obj_pos"], x["obj_pos_ref"], s)),
    RewardTerm("tracking_obj_rot", "rg", 500.0, 0.5, "exp", "obj_rot",  # rad
               lambda x, s, dt: tracking_obj_rot(x["obj_quat"], x["obj_quat_ref"], s)),
    RewardTerm("tracking_arm", "rs", 10.0, 0.5, "exp", "arm_pos",  # rad
               lambda x, s, dt: tracking_joints(_arm(x["q"]), _arm(x["q_ref"]), s)),
    RewardTerm("tracking_finger", "rs", 10.0, 0.5, "exp", "finger_pos",
               lambda x, s, dt: tracking_joints(_fin(x["q"]), _fin(x["q_ref"]), s)),
    RewardTerm("contact_reward", "rs", 100.0, None, "contact", None,
               lambda x, s, dt: contact_reward(x["c_sim"], x["c_ref"])),
    RewardTerm("contact_distance_reward", "rs", 100.0, 0.03, "contact_distance", None,  # m
               lambda x, s, dt: contact_distance_reward(x["c_sim"], x["y_sim"], x["c_ref"], x["y_ref"], s)),
    RewardTerm("qvel_penalty_arm", "rp", -1.0, 1.0, "penalty", "arm_vel",
               lambda x, s, dt: velocity_penalty(_arm(x["qd"]), s)),
    RewardTerm("qvel_penalty_finger", "rp", -1.0, 1.0, "penalty", "finger_vel",
               lambda x, s, dt: velocity_penalty(_fin(x["qd"]), s)),
    RewardTerm("qvel_penalty_obj_pos", "rp", -1.0, 1.0, "penalty", "obj_linvel",
               lambda x, s, dt: velocity_penalty(x["obj_linvel"], s)),
    RewardTerm("qvel_penalty_obj_rot", "rp", -0.1, 1.0, "penalty", "obj_angvel",
               lambda x, s, dt: velocity_penalty(x["obj_angvel"], s)),
    RewardTerm("qacc_penalty_arm", "rp", -10.0, 50.0, "penalty", "arm_acc",
               lambda x, s, dt: acceleration_penalty(_arm(x["qd"]), _arm(x["qd_prev"]), dt, s)),
    RewardTerm("qacc_penalty_finger", "rp", -10.0, 50.0, "penalty", "finger_acc",
               lambda x, s, dt: acceleration_penalty(_fin(x["qd"]), _fin(x["qd_prev"]), dt, s)),
    RewardTerm("qacc_penalty_obj_pos", "rp", -100.0, 50.0, "penalty", "obj_linacc",
               lambda x, s, dt: acceleration_penalty(x["obj_linvel"], x["obj_linvel_prev"], dt, s)),
    RewardTerm("qacc_penalty_obj_rot", "rp", -10.0, 50.0, "penalty", "obj_angacc",
               lambda x, s, dt: acceleration_penalty(x["obj_angvel"], x["obj_angvel_prev"], dt, s)),
)
"""The paper's reward table, weights and widths as the release (appendix "Reward Specification")."""
# fmt: on

TERM_NAMES: tuple[str, ...] = tuple(t.name for t in TERMS)
TERM_BY_NAME: dict[str, RewardTerm] = {t.name: t for t in TERMS}
GROUPS: dict[str, tuple[str, ...]] = {g: tuple(t.name for t in TERMS if t.group == g) for g in ("rg", "rs", "rp")}
"""Group -> the names of its terms, in table order."""
_SETTINGS = ("sigma", "dt_scale", "acc_dt")
if (
    len(TERM_BY_NAME) != len(TERMS)
    or set(TERM_BY_NAME) & set(_SETTINGS)
    or sum(map(len, GROUPS.values())) != len(TERMS)
):
    raise ValueError("reward table: term names must be unique, not sigma / dt_scale / acc_dt, groups rg / rs / rp")


def _check_config(cfg: Any) -> None:
    """``RewardConfig.__post_init__``: finite weights, positive finite widths and time steps."""
    for t in TERMS:
        if not np.isfinite(getattr(cfg, t.name)):
            raise ValueError(f"the weight of {t.name} must be finite (got {getattr(cfg, t.name)})")
        if t.width is not None and not 0.0 < getattr(cfg.sigma, t.name) < np.inf:
            raise ValueError(f"sigma.{t.name} must be > 0 (got {getattr(cfg.sigma, t.name)})")
    if not (0.0 < cfg.dt_scale < np.inf and 0.0 < cfg.acc_dt < np.inf):
        raise ValueError(f"dt_scale and acc_dt must be > 0 (got {cfg.dt_scale}, {cfg.acc_dt})")


def _config_classes() -> tuple[type, type]:
    """:class:`RewardWidths` and :class:`RewardConfig`, one field per row of :data:`TERMS`."""
    widths = make_dataclass(
        "RewardWidths",
        [(t.name, float, field(default=t.width)) for t in TERMS if t.width is not None],
        frozen=True,
        namespace={"__doc__": "Kernel width sigma per reward term (m, rad, rad/s, rad/s^2 as the term's error)."},
    )
    config = make_dataclass(
        "RewardConfig",
        [(t.name, float, field(default=t.weight)) for t in TERMS]
        + [
            ("sigma", widths, field(default_factory=widths)),
            ("dt_scale", float, field(default=1.0 / 60.0)),
            ("acc_dt", float, field(default=1.0 / 60.0)),
        ],
        frozen=True,
        namespace={
            "__post_init__": _check_config,
            "__doc__": (
                "The reward settings, keyed by term name: ``<term>`` its weight (0 switches it off), "
                "``sigma.<term>`` its kernel width, ``dt_scale`` the factor of every term (1/60, as the release) and "
                "``acc_dt`` the time base of the acceleration finite difference (one action step, 1/60 s). "
                "Defaults: :data:`TERMS`."
            ),
        },
    )
    for cls in (widths, config):
        cls.__module__ = __name__
    return widths, config


if TYPE_CHECKING:

    class RewardWidths:
        """Kernel width sigma per reward term (generated from :data:`TERMS`)."""

        def __init__(self, **widths: float) -> None: ...
        def __getattr__(self, name: str) -> float: ...

    class RewardConfig:
        """The reward settings keyed by term name (generated from :data:`TERMS`)."""

        sigma: RewardWidths
        dt_scale: float
        acc_dt: float

        def __init__(
            self, *, sigma: RewardWidths = ..., dt_scale: float = ..., acc_dt: float = ..., **weights: float
        ) -> None: ...
        def __getattr__(self, name: str) -> float: ...

else:
    RewardWidths, RewardConfig = _config_classes()


def _index(rows: list[int]) -> slice | np.ndarray:
    """Rows as a slice when contiguous (views, no copies), else an index array."""
    if rows and rows == list(range(rows[0], rows[-1] + 1)):
        return slice(rows[0], rows[-1] + 1)
    return np.array(rows, dtype=np.int64)


_ROW = {t.name: i for i, t in enumerate(TERMS)}
_EXP = tuple(t for t in TERMS if t.kernel in ("exp", "penalty"))
"""The terms with an exponential kernel, in the order of the batched exponent stack."""
_EXP_ERRORS = operator.itemgetter(*(t.error for t in _EXP))
_EXP_GAUSS = _index([i for i, t in enumerate(_EXP) if t.kernel == "exp"])
_EXP_PENALTY = _index([i for i, t in enumerate(_EXP) if t.kernel == "penalty"])
_ROWS_GAUSS = _index([_ROW[t.name] for t in _EXP if t.kernel == "exp"])
_ROWS_PENALTY = _index([_ROW[t.name] for t in _EXP if t.kernel == "penalty"])
_ROWS_GROUP = {g: _index([_ROW[n] for n in names]) for g, names in GROUPS.items()}
_ROW_CONTACT = next(_ROW[t.name] for t in TERMS if t.kernel == "contact")
_ROW_CONTACT_DISTANCE = next(_ROW[t.name] for t in TERMS if t.kernel == "contact_distance")
_SIGMA_CONTACT_DISTANCE = TERMS[_ROW_CONTACT_DISTANCE].name


@lru_cache(maxsize=32)
def _constants(cfg: RewardConfig) -> tuple[np.ndarray, np.ndarray, float]:
    """Per config: (terms, 1) weight x dt_scale in table order, (exponential terms, 1) ``-1 / sigma^2`` in the
    order of the exponent stack, and ``-1 / sigma^2`` of the contact-distance kernel."""
    w = np.array([getattr(cfg, t.name) for t in TERMS]) * cfg.dt_scale
    s = np.array([getattr(cfg.sigma, t.name) ** 2 for t in _EXP])
    return w[:, None], -(1.0 / s)[:, None], -1.0 / getattr(cfg.sigma, _SIGMA_CONTACT_DISTANCE) ** 2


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

    Computes the kernels of :data:`TERMS` batched (each equals its term's ``reference``, which
    :func:`reference_terms` evaluates; a test checks every term): squared errors reduced by matmuls with
    constant selector matrices, one exponential for all ``exp`` / ``penalty`` kernels.
    When ``aux`` is a dict it receives intermediate errors: ``obj_pos_err`` / ``obj_rot_err`` (N, O) per
    object (m, rad), ``joint_err`` (N, 19 H) ``q - q_ref`` and ``contact_sq_dist`` (N, O, H, L).
    """
    n, h = q.shape[0], q.shape[1]
    n_obj, links = obj_pos.shape[1], c_sim.shape[-1]
    sel = _selectors(h, n_obj, links)
    weights, neg_inv_sigma2, neg_inv_sigma2_contact = _constants(cfg)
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
    ofam = np.concatenate(
        [
            (obj_pos - obj_pos_ref).reshape(n, -1),
            lin,
            ang,
            (lin - obj_linvel_prev.reshape(n, -1)) * inv_dt,
            (ang - obj_angvel_prev.reshape(n, -1)) * inv_dt,
        ]
    )  # (5N, 3 O)
    ofam *= ofam
    per_obj = (ofam @ sel["objects"]).reshape(5, n, n_obj)
    om = per_obj.sum(axis=2) * (1.0 / (3 * n_obj)) if n_obj > 1 else per_obj[..., 0] * (1.0 / 3)
    dot = np.abs(np.einsum("nok,nok->no", obj_quat, obj_quat_ref))
    np.minimum(dot, 1.0, out=dot)
    theta_o = 2.0 * np.arccos(dot)  # (N, O)
    theta = theta_o.sum(axis=1) * (1.0 / n_obj) if n_obj > 1 else theta_o[:, 0]

    # the squared error each exp / penalty kernel reads (RewardTerm.error)
    errors = {
        "obj_pos": om[0],
        "obj_rot": theta * theta,
        "arm_pos": jm[0, :, 0],
        "finger_pos": jm[0, :, 1],
        "arm_vel": jm[1, :, 0],
        "finger_vel": jm[1, :, 1],
        "obj_linvel": om[1],
        "obj_angvel": om[2],
        "arm_acc": jm[2, :, 0],
        "finger_acc": jm[2, :, 1],
        "obj_linacc": om[3],
        "obj_angacc": om[4],
    }
    exponent = np.stack(_EXP_ERRORS(errors))
    exponent *= neg_inv_sigma2
    k = np.exp(exponent)
    kernels = np.empty((len(TERMS), n))
    kernels[_ROWS_GAUSS] = k[_EXP_GAUSS]
    kernels[_ROWS_PENALTY] = 1.0 - k[_EXP_PENALTY]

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
    kernels[_ROW_CONTACT] = mf.reshape(n, -1).sum(axis=1) * (1.0 / (h * links))
    r_link = np.exp(d2 * neg_inv_sigma2_contact)
    r_link *= mf
    per_hand = r_link.reshape(n, -1) @ sel["hands"]  # (N, H)
    n_links = mf.reshape(n, -1) @ sel["hands"]
    np.maximum(n_links, 1.0, out=n_links)
    per_hand /= n_links
    kernels[_ROW_CONTACT_DISTANCE] = per_hand.sum(axis=1) * (1.0 / h) if h > 1 else per_hand[:, 0]

    weighted = kernels * weights
    terms = dict(zip(TERM_NAMES, weighted.astype(np.float32)))
    groups = {g: weighted[rows].sum(axis=0).astype(np.float32) for g, rows in _ROWS_GROUP.items()}
    if aux is not None:
        aux["obj_pos_err"] = np.sqrt(per_obj[0])
        aux["obj_rot_err"] = theta_o
        aux["joint_err"] = joint_err
        aux["contact_sq_dist"] = sq
    return terms, groups


def reference_terms(cfg: RewardConfig, **inputs: np.ndarray) -> dict[str, np.ndarray]:
    """Every term computed on its own from its ``reference`` kernel: ``{name: weight * kernel * dt_scale}``.

    Takes the inputs of :func:`reward_terms` (float64 results, no grouping); the readable per-term form the
    batched computation is checked against.
    """
    out = {}
    for t in TERMS:
        sigma = None if t.width is None else getattr(cfg.sigma, t.name)
        out[t.name] = getattr(cfg, t.name) * t.reference(inputs, sigma, cfg.acc_dt) * cfg.dt_scale
    return out
