"""The point-mass tracking env (``contrack train --env toy``): an analytic :class:`contrack.sim.api.TrackingEnvAPI`.

A cheap stand-in for the MuJoCo env (smoke runs, the trainer's tests, ``contrack ablate --env toy``;
built by :func:`contrack.sim.factory.make_env` with ``kind="toy"``, the clip argument is only a label).
"Point-mass object tracking": a 2-D "hand" (2 arm joints = its position) and 2 "finger" joints (grip)
carry a point-mass object along a reference path. The object is pulled to the hand by a spring-damper
while the grip is closed and falls otherwise. The reference hand path carries a kinematic mismatch: it is
offset from the object path by a bias growing linearly over the clip (``bias_max`` at the end), so
replaying the reference (zero residual) drifts off and breaks the 0.10 m threshold around mid-clip;
a policy must learn the phase-dependent correction (task) against the joint and contact-point tracking
terms (style), which pull back to the biased reference - the task/style conflict in miniature.

Everything the trainer relies on is here: rg / rs / rp groups and named terms (seven terms of the reward
table :data:`contrack.sim.rewards.TERMS`, under its names and groups, with its default kernel widths;
weights overridable with ``reward_weights``, from a run's reward settings with :func:`point_mass_weights`),
every term x 1/60,
termination and time-out, the threshold curriculum (:meth:`update_curriculum`), full state capture and
restore, a seeded process-noise RNG and :meth:`state_dict` / :meth:`load_state_dict` for the rest.
``info`` carries the per-step quantities :mod:`contrack.evaluation.metrics` reads (the keys of
:class:`contrack.sim.env.TrackingEnv`, one object, one hand, two contact links). Cheap: thousands of env steps
per millisecond.
"""

from __future__ import annotations

import numpy as np

from contrack.core import config_tree
from contrack.core.errors import UserError
from contrack.sim.api import StepResult
from contrack.sim.config import EnvSettings
from contrack.sim.rewards import TERM_BY_NAME

DT = 1.0 / 60.0
SUBSTEPS = 2
DEFAULT_WEIGHTS = {
    "tracking_obj_pos": 1000.0,
    "tracking_arm": 10.0,
    "tracking_finger": 10.0,
    "contact_reward": 100.0,
    "contact_distance_reward": 100.0,
    "qvel_penalty_arm": -1.0,
    "qacc_penalty_arm": -10.0,
}
GROUPS = {name: TERM_BY_NAME[name].group for name in DEFAULT_WEIGHTS}
NUM_FUTURE = 3


def point_mass_weights(settings: EnvSettings) -> dict[str, float]:
    """The toy's reward weights from a run's env settings; :class:`UserError` for a setting the toy lacks.

    Each toy term takes its table weight (``env.rewards.<term>``), except that the point-mass object has no
    orientation: ``tracking_obj_pos`` carries the weight of both task terms (``tracking_obj_pos +
    tracking_obj_rot``, 1000 by default), so the task reward spans the same range as in the MuJoCo env.
    Besides these weights the toy honours only ``termination.curriculum``; any other setting changed from
    its default (widths, physics, observations, a weight of a term the toy has not) is refused.
    """
    rewards = settings.rewards
    honoured = {("rewards", n) for n in (*DEFAULT_WEIGHTS, "tracking_obj_rot")} | {("termination", "curriculum")}
    default = EnvSettings()
    other = [
        config_tree.dotted(("env", *p))
        for p, _, _ in config_tree.leaves(EnvSettings)
        if p not in honoured and config_tree.get(settings, p) != config_tree.get(default, p)
    ]
    if other:
        raise UserError(
            f"--env toy: the toy env does not model {', '.join(other)} (it takes only the weights of "
            f"its terms {', '.join(DEFAULT_WEIGHTS)} and env.termination.curriculum)"
        )
    weights = {name: float(getattr(rewards, name)) for name in DEFAULT_WEIGHTS}
    weights["tracking_obj_pos"] = float(rewards.tracking_obj_pos + rewards.tracking_obj_rot)
    return weights


class PointMassTrackingEnv:
    """See the module docstring. State per env: ``[q (4), qd (4), p (2), v (2)]``."""

    action_dim = 4
    state_dim = 12

    def __init__(
        self,
        num_envs: int,
        num_frames: int = 90,
        seed: int = 0,
        reward_weights: dict[str, float] | None = None,
        curriculum: bool = True,
        noise_std: float = 0.05,
        bias_max: float = 0.2,
        action_scale: tuple[float, float] = (0.25, 0.25),
    ):
        self.num_envs = int(num_envs)
        self.num_frames = int(num_frames)
        self.weights = dict(DEFAULT_WEIGHTS)
        for name, value in (reward_weights or {}).items():
            if name not in self.weights:
                raise KeyError(f"unknown reward term {name!r}")
            self.weights[name] = float(value)
        self.curriculum = curriculum
        self.noise_std = float(noise_std)
        self.scale = np.array([action_scale[0]] * 2 + [action_scale[1]] * 2)
        self.rng = np.random.default_rng(seed)
        self.success_ema = 0.0
        self.thr_pos = 0.10
        self.eval_mode = False

        t = np.arange(self.num_frames) / max(self.num_frames - 1, 1)
        self.p_ref = np.stack([0.3 * np.cos(np.pi * t), 0.3 * np.sin(np.pi * t) + 0.2], -1)
        bias = np.stack([np.zeros_like(t), -bias_max * t], -1)
        grip = np.full_like(t, 0.8)
        self.q_ref = np.concatenate([self.p_ref + bias, grip[:, None], grip[:, None]], -1)
        self.c_ref = np.ones((self.num_frames, 2), dtype=bool)
        self.y_ref = self.q_ref[:, :2] - self.p_ref  # reference contact point (object frame = translation)

        n = self.num_envs
        self.q = np.zeros((n, 4))
        self.qd = np.zeros((n, 4))
        self.p = np.zeros((n, 2))
        self.v = np.zeros((n, 2))
        self.frame = np.zeros(n, dtype=np.int64)
        self.reset_envs(np.arange(n), np.zeros(n, dtype=np.int64))

    # ---- sizes ----
    @property
    def obs_dim(self) -> int:
        return 12 + (NUM_FUTURE + 1) * 6 + 2 + 1

    @property
    def critic_obs_dim(self) -> int:
        return self.obs_dim + 1

    # ---- API ----
    def reference_states(self) -> np.ndarray:
        qd = np.gradient(self.q_ref, DT, axis=0)
        v = np.gradient(self.p_ref, DT, axis=0)
        return np.concatenate([self.q_ref, qd, self.p_ref, v], -1)

    def capture_states(self, env_ids: np.ndarray | None = None) -> np.ndarray:
        ids = slice(None) if env_ids is None else np.asarray(env_ids)
        return np.concatenate([self.q[ids], self.qd[ids], self.p[ids], self.v[ids]], -1)

    def reset_envs(self, env_ids: np.ndarray, start_frames: np.ndarray, states: np.ndarray | None = None) -> np.ndarray:
        ids = np.asarray(env_ids, dtype=np.int64)
        frames = np.asarray(start_frames, dtype=np.int64)
        if states is None:
            states = self.reference_states()[frames]
        states = np.asarray(states, dtype=np.float64)
        self.q[ids], self.qd[ids], self.p[ids], self.v[ids] = (
            states[:, :4],
            states[:, 4:8],
            states[:, 8:10],
            states[:, 10:12],
        )
        self.frame[ids] = frames
        return self.observations()[0][ids]

    def observations(self) -> tuple[np.ndarray, np.ndarray]:
        t = self.num_frames
        fut = np.minimum(self.frame[:, None] + np.arange(NUM_FUTURE + 1)[None], t - 1)  # (N, K+1)
        ref = np.concatenate([self.q_ref[fut], self.p_ref[fut]], -1).reshape(self.num_envs, -1)
        phase = (self.frame / (t - 1))[:, None]
        obs = np.concatenate([self.q, self.qd, self.p, self.v, ref, self.c_ref[self.frame].astype(float), phase], -1)
        err = np.linalg.norm(self.p - self.p_ref[self.frame], axis=-1, keepdims=True)
        return obs.astype(np.float32), np.concatenate([obs, err], -1).astype(np.float32)

    def step(self, actions: np.ndarray) -> StepResult:
        a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        f = self.frame.copy()
        q_tar = self.q_ref[f] + a * self.scale
        qd_prev = self.qd.copy()
        q_old = self.q.copy()
        noise = self.rng.normal(0.0, self.noise_std, size=(self.num_envs, 2))
        h = 1.0 / (60.0 * SUBSTEPS)
        for _ in range(SUBSTEPS):
            self.q = self.q + 0.4 * (q_tar - self.q)
            grip = np.clip((self.q[:, 2:].mean(-1) - 0.3) / 0.4, 0.0, 1.0)[:, None]
            acc = grip * (2500.0 * (self.q[:, :2] - self.p) - 100.0 * self.v) + (1.0 - grip) * np.array([0.0, -9.81])
            self.v = self.v + h * (acc + noise)
            self.p = self.p + h * self.v
        self.qd = (self.q - q_old) / DT

        err = np.linalg.norm(self.p - self.p_ref[f], axis=-1)
        c_sim = (self.q[:, 2:] > 0.5) & (np.linalg.norm(self.q[:, :2] - self.p, axis=-1) < 0.25)[:, None]
        matched = c_sim & self.c_ref[f]
        y_sim = self.q[:, :2] - self.p
        d2 = np.sum((y_sim - self.y_ref[f]) ** 2, -1)
        any_match = matched.any(-1)
        acc_arm = (self.qd[:, :2] - qd_prev[:, :2]) / DT
        raw = {
            "tracking_obj_pos": np.exp(-np.mean((self.p - self.p_ref[f]) ** 2, -1) / 0.05**2),
            "tracking_arm": np.exp(-4.0 * np.mean((self.q[:, :2] - self.q_ref[f, :2]) ** 2, -1)),
            "tracking_finger": np.exp(-4.0 * np.mean((self.q[:, 2:] - self.q_ref[f, 2:]) ** 2, -1)),
            "contact_reward": matched.mean(-1),
            "contact_distance_reward": np.where(any_match, np.exp(-d2 / 0.03**2), 0.0),
            "qvel_penalty_arm": 1.0 - np.exp(-np.mean(self.qd[:, :2] ** 2, -1)),
            "qacc_penalty_arm": 1.0 - np.exp(-np.mean(acc_arm**2, -1) / 50.0**2),
        }
        terms = {k: (v * self.weights[k] * DT).astype(np.float32) for k, v in raw.items()}
        rewards = {g: np.zeros(self.num_envs, dtype=np.float32) for g in ("rg", "rs", "rp")}
        for k, v in terms.items():
            rewards[GROUPS[k]] += v
        terminated = err > (0.10 if self.eval_mode else self.thr_pos)
        truncated = (f >= self.num_frames - 1) & ~terminated
        done = terminated | truncated
        self.frame = np.where(done, f, np.minimum(f + 1, self.num_frames - 1))
        obs, critic_obs = self.observations()
        info = {
            "obj_pos_err": err.astype(np.float32),
            "obj_rot_err": np.zeros(self.num_envs, dtype=np.float32),
            "arm_err": np.abs(self.q[:, :2] - self.q_ref[f, :2]).mean(-1).astype(np.float32),
            "finger_err": np.abs(self.q[:, 2:] - self.q_ref[f, 2:]).mean(-1).astype(np.float32),
            "contact_sim": c_sim[:, None, None, :],  # (N, O = 1, H = 1, L = 2)
            "contact_ref": np.broadcast_to(self.c_ref[f], c_sim.shape).copy()[:, None, None, :],
            "contact_points_sim": np.repeat(y_sim[:, None, None, None, :], 2, axis=3),
            "contact_points_ref": np.repeat(self.y_ref[f][:, None, None, None, :], 2, axis=3),
            "contact_pt_err": np.repeat(np.sqrt(d2)[:, None, None, None], 2, axis=3),
        }
        return StepResult(obs, critic_obs, rewards, terms, terminated, truncated, f, info)

    # ---- curriculum and persistence ----
    def update_curriculum(self, success: np.ndarray | float) -> None:
        """Fold the success (per ending episode, or their rate) of one reset call into the threshold curriculum."""
        s = np.asarray(success, dtype=np.float64).reshape(-1)
        if not self.curriculum or self.eval_mode or s.size == 0:
            return
        self.success_ema = 0.95 * self.success_ema + 0.05 * float(s.mean())
        w = float(np.clip((self.success_ema - 0.9) / (0.999 - 0.9), 0.0, 1.0))
        self.thr_pos = 0.10 * (1.0 - w) + 0.05 * w

    def set_eval_mode(self, on: bool = True) -> None:
        """Evaluation threshold (0.10 m, never tightened) while on."""
        self.eval_mode = bool(on)

    @property
    def thresholds(self) -> tuple[float, float]:
        return (0.10 if self.eval_mode else self.thr_pos), 1.0

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "success_ema": self.success_ema, "thr_pos": self.thr_pos}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.success_ema = float(state["success_ema"])
        self.thr_pos = float(state["thr_pos"])
