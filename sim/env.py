"""The batched MuJoCo tracking environment (:class:`TrackingEnv`, implements :class:`contrack.sim.api.TrackingEnvAPI`).

One step, for every env (release order, docs/simulation.md#episode-flow):

1. ``f = min(frame, T - 1)``; ``q_tar = q_ref[f] + clip(a, -1, 1) * scale`` (arm 0.01 rad, fingers
   0.25 rad) is the position-servo target, held for ``decimation`` = 2 physics steps of 1/120 s, stepped
   in C for all envs at once (:class:`contrack.sim.physics.MujocoRolloutBackend`);
2. the post-step state is scored against the reference at the same ``f`` (:mod:`contrack.sim.rewards`),
   with the sim contacts of the last physics sub-step (:mod:`contrack.sim.contacts`);
3. ``terminated``: some object is more than ``pos_threshold`` / ``rot_threshold`` from its reference;
   ``truncated``: ``f == T - 1`` (the time-out, bootstrap) and not terminated;
4. the previous velocities (for the acceleration penalties) become this step's velocities and ``frame``
   advances by one; the observation is built at the new frame.

An env whose episode ended stays ended (frozen: not stepped, zero rewards, the same ending flags, info
``frozen``) until :meth:`TrackingEnv.reset_envs` restarts it.

State capture / restore: a state is MuJoCo's full physics state (:mod:`contrack.sim.state`); the env's
own bookkeeping is the frame index (given to :meth:`~TrackingEnv.reset_envs`) and the previous velocities,
which are the velocities in the state itself (release 6.4). The solver warm start is not carried between
steps, so ``reset_envs(ids, frames, capture_states(ids))`` followed by the same actions reproduces the
same states and rewards exactly.

Observations: :mod:`contrack.sim.observations` (release layout; actor = critic unless
:class:`~contrack.sim.config.ObsConfig` asks for the compact actor, delay or noise). Step ``info`` keys are
listed in :mod:`contrack.sim.api`. Threshold curriculum: :meth:`TrackingEnv.update_curriculum` (the
trainer calls it with the ending episodes' success); :meth:`TrackingEnv.set_eval_mode` pins 0.10 / 1.00.

Virtual object controller (guidance): :meth:`TrackingEnv.set_virtual_gain` sets per-env gains of a PD
wrench pulling each object toward its reference pose (:mod:`contrack.sim.virtual_object`), applied as
``xfrc_applied`` computed from the pre-step state and held over the physics sub-steps; gain 0 (the
default) steps exactly as without it. :meth:`TrackingEnv.step_targets` steps with absolute joint targets
instead of residual actions (open-loop trajectories replay through it exactly).

Instability: an env whose physics warned (MuJoCo stops its clock), went non-finite or exceeded the
speed bounds of :class:`~contrack.sim.config.SimConfig` is ``terminated`` with ``info["unstable"]``, zero
rewards, and its state replaced at once by the reference state of its frame (so captured states are
always finite); :attr:`TrackingEnv.unstable_count` counts them. ``reset_envs`` also replaces any
non-finite state it is given by the reference state of that frame.
"""

from __future__ import annotations

import time
from pathlib import Path

import mujoco
import numpy as np

from contrack.datasets.clip import Clip, read_clip
from contrack.robot.spec import N_ARM, N_ARM_HAND
from contrack.sim.api import StepResult
from contrack.sim.config import EnvConfig
from contrack.sim.contacts import ContactReader
from contrack.sim.hinge import hinge_angles
from contrack.sim.observations import ActorCorruption, ObservationBuilder
from contrack.sim.physics import FULLPHYSICS, MujocoRolloutBackend, PhysicsBackend
from contrack.sim.reference import Reference, finite_difference, reference_from_clip
from contrack.sim.rewards import GROUPS, TERM_NAMES, reward_terms
from contrack.sim.scene import TrackingScene, build_scene
from contrack.sim.state import StateLayout
from contrack.sim.virtual_object import VirtualObjectController


class TrackingEnv:
    """N environments tracking one clip. See the module docstring for the step semantics.

    Args:
        clip: a :class:`~contrack.datasets.clip.Clip` or the path of a clip file.
        config: environment configuration (``num_envs`` and everything else).
        scene: a prebuilt scene of this clip (built from ``config.scene`` otherwise).
        backend: a physics backend over ``scene.model`` (the MuJoCo rollout backend otherwise).
    """

    def __init__(
        self,
        clip: Clip | str | Path,
        config: EnvConfig | None = None,
        scene: TrackingScene | None = None,
        backend: PhysicsBackend | None = None,
    ):
        self.config = cfg = config or EnvConfig()
        self.clip = clip if isinstance(clip, Clip) else read_clip(clip)
        self.scene = scene or build_scene(self.clip, cfg.scene, cfg.sim)
        self.model = self.scene.model
        self.reference: Reference = reference_from_clip(self.clip, fps=1.0 / cfg.sim.control_dt)
        self.layout = StateLayout(self.scene)
        self.contacts = ContactReader(self.scene)
        self.obs_builder = ObservationBuilder(self.reference, cfg.obs.num_future)

        self.num_envs = int(cfg.num_envs)
        self.num_frames = self.reference.num_frames
        self.num_hands = self.scene.num_hands
        self.num_objects = self.scene.num_objects
        self.critic_obs_dim = self.obs_builder.dim
        self.action_dim = N_ARM_HAND * self.num_hands
        self.state_dim = self.layout.nstate
        self.backend: PhysicsBackend = backend or MujocoRolloutBackend(
            self.model, self.num_envs, cfg.sim.decimation, cfg.sim.nthread, cfg.sim.chunk_size
        )
        self.rng = np.random.default_rng(cfg.seed)
        slices = self.obs_builder.slices
        self.actor_obs = ActorCorruption(
            self.num_envs, (slices["all_qpos"], slices["all_qvel"]), cfg.obs, self.rng
        )
        self.obs_dim = self.actor_obs.dim_zv if self.actor_obs.compact else self.critic_obs_dim

        scale = np.full(N_ARM_HAND, cfg.sim.finger_action_scale)
        scale[:N_ARM] = cfg.sim.arm_action_scale
        self.action_scale = np.tile(scale, self.num_hands)  # (19 H,)
        act = self.scene.ids.actuator_id.reshape(-1)
        self._ctrl_index = None if np.array_equal(act, np.arange(self.model.nu)) else act
        self._q_ref_flat = self.reference.qpos.reshape(self.num_frames, -1)
        self._joint_mean = np.zeros((self.action_dim, 2))  # |q - q_ref| (n, 19 H) @ -> arm, finger means
        for h in range(self.num_hands):
            self._joint_mean[N_ARM_HAND * h : N_ARM_HAND * h + N_ARM, 0] = 1.0 / (N_ARM * self.num_hands)
            self._joint_mean[N_ARM_HAND * h + N_ARM : N_ARM_HAND * (h + 1), 1] = 1.0 / ((N_ARM_HAND - N_ARM) * self.num_hands)

        self._ref_states = self._build_reference_states()
        # per-dof speed bounds for the instability check: joints, object linear / angular (hinges: joints)
        lay = self.layout
        self._qvel_span = slice(lay.qvel0, lay.qvel0 + lay.nv)
        bound = np.full(lay.nv, cfg.sim.max_joint_speed)
        bound[lay.free_linvel.reshape(-1) - lay.qvel0] = cfg.sim.max_object_speed
        bound[lay.free_angvel.reshape(-1) - lay.qvel0] = cfg.sim.max_object_angular_speed
        self._qvel_bound = bound
        n, h, o = self.num_envs, self.num_hands, self.num_objects
        self.frame = np.zeros(n, dtype=np.int64)
        self.done = np.zeros(n, dtype=bool)
        self._ended_terminated = np.zeros(n, dtype=bool)
        self._ended_truncated = np.zeros(n, dtype=bool)
        self._qd_prev = np.zeros((n, h, N_ARM_HAND))
        self._lin_prev = np.zeros((n, o, 3))
        self._ang_prev = np.zeros((n, o, 3))
        self._obs = np.zeros((n, self.critic_obs_dim), dtype=np.float32)  # critic (= clean full) observation
        self._actor = np.zeros((n, self.obs_dim), dtype=np.float32)
        self.unstable_count = 0
        self.timing = {"physics": 0.0, "rewards_obs": 0.0, "steps": 0}  # seconds spent, accumulated
        self.eval_mode = False
        self.success_ema = 0.0
        self.pos_threshold = cfg.termination.pos_threshold
        self.rot_threshold = cfg.termination.rot_threshold
        self.virtual_object = None  # VirtualObjectController, built on the first non-zero gain
        self._vgain = np.zeros(n)
        self._vdamp: np.ndarray | None = None
        self._vgain_on = False
        self._vwrench = np.zeros((n, self.num_objects, 6))
        self._vwrench_set = False
        self.reset_envs(np.arange(n), np.zeros(n, dtype=np.int64))

    # ---- reference -------------------------------------------------------------------------------
    def _build_reference_states(self) -> np.ndarray:
        ref, lay = self.reference, self.layout
        data = mujoco.MjData(self.model)
        template = np.empty(lay.nstate)
        mujoco.mj_getState(self.model, data, template, FULLPHYSICS)
        dt = self.config.sim.control_dt
        angles, rates = {}, {}
        for obj in self.scene.objects:
            if obj.hinge is None:
                continue
            p, c = obj.hinge.parent, obj.index
            r_i = _quat_matrix(ref.obj_quat[:, p])
            r_j = _quat_matrix(ref.obj_quat[:, c])
            theta = hinge_angles(np.einsum("tji,tjk->tik", r_i, r_j), obj.hinge.axis)
            angles[c], rates[c] = theta, finite_difference(theta, dt)
        t = np.arange(self.num_frames)
        return lay.compose(
            template, t * dt, ref.qpos, ref.qvel, ref.obj_pos, ref.obj_quat, ref.obj_linvel, ref.obj_angvel,
            angles, rates,
        )

    def reference_states(self) -> np.ndarray:
        """(T, state_dim): the reference as physics states with finite-difference velocities."""
        return self._ref_states.copy()

    # ---- curriculum -------------------------------------------------------------------------------
    def update_curriculum(self, success: np.ndarray | float) -> None:
        """Feed the success (bool per ending episode, or a rate) of the episodes that just ended.

        With ``TerminationConfig.curriculum`` on (and not in eval mode) the success EMA and the thresholds
        are updated as the release does; otherwise this is a no-op.
        """
        tc = self.config.termination
        s = np.asarray(success, dtype=np.float64).reshape(-1)
        if not tc.curriculum or self.eval_mode or s.size == 0:
            return
        self.success_ema = (1.0 - tc.ema_alpha) * self.success_ema + tc.ema_alpha * float(s.mean())
        w = float(np.clip((self.success_ema - tc.sr_low) / (tc.sr_high - tc.sr_low), 0.0, 1.0))
        self.pos_threshold = (1.0 - w) * tc.pos_threshold + w * tc.final_pos_threshold
        self.rot_threshold = (1.0 - w) * tc.rot_threshold + w * tc.final_rot_threshold

    def state_dict(self) -> dict:
        """Env-level state a checkpoint needs: the curriculum, the RNG, the unstable counter."""
        return {
            "success_ema": self.success_ema, "pos_threshold": self.pos_threshold,
            "rot_threshold": self.rot_threshold, "unstable_count": self.unstable_count,
            "rng": self.rng.bit_generator.state,
        }  # fmt: skip

    def load_state_dict(self, state: dict) -> None:
        self.success_ema = float(state["success_ema"])
        self.pos_threshold = float(state["pos_threshold"])
        self.rot_threshold = float(state["rot_threshold"])
        self.unstable_count = int(state.get("unstable_count", 0))
        if "rng" in state:
            self.rng.bit_generator.state = state["rng"]

    def set_eval_mode(self, on: bool = True) -> None:
        """Evaluation thresholds (0.10 m / 1.00 rad, never tightened) while on."""
        self.eval_mode = bool(on)

    @property
    def thresholds(self) -> tuple[float, float]:
        """The current pose-break thresholds (m, rad)."""
        tc = self.config.termination
        if self.eval_mode:
            return tc.pos_threshold, tc.rot_threshold
        return self.pos_threshold, self.rot_threshold

    # ---- resets, capture --------------------------------------------------------------------------
    def reset_envs(self, env_ids: np.ndarray, start_frames: np.ndarray, states: np.ndarray | None = None) -> np.ndarray:
        ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        frames = np.clip(np.broadcast_to(np.asarray(start_frames, dtype=np.int64), ids.shape), 0, self.num_frames - 1)
        if states is None:
            new = self._ref_states[frames].copy()
        else:
            new = np.array(states, dtype=np.float64).reshape(len(ids), self.state_dim)
            bad = ~np.isfinite(new).all(axis=1)
            if bad.any():
                new[bad] = self._ref_states[frames[bad]]
        self.backend.set_states(ids, new)
        self.frame[ids] = frames
        self.done[ids] = False
        self._ended_terminated[ids] = False
        self._ended_truncated[ids] = False
        q, qd = self.layout.joints(new)
        pos, quat, lin, ang = self.layout.object_state(new)
        self._qd_prev[ids], self._lin_prev[ids], self._ang_prev[ids] = qd, lin, ang
        sens = self.backend.sensors_at(new)
        c, _ = self.contacts.read(sens, pos, quat)
        critic = self.obs_builder.build(frames, q, qd, pos, quat, lin, ang, c)
        self._obs[ids] = critic
        self.actor_obs.reset(ids, critic)
        actor = self.actor_obs.actor(ids, critic)
        self._actor[ids] = actor
        return actor.copy()

    def capture_states(self, env_ids: np.ndarray | None = None) -> np.ndarray:
        if env_ids is None:
            return self.backend.states.copy()
        return self.backend.states[np.asarray(env_ids, dtype=np.int64)].copy()

    def observations(self) -> tuple[np.ndarray, np.ndarray]:
        return self._actor.copy(), self._obs.copy()

    # ---- step -------------------------------------------------------------------------------------
    def _running(self) -> tuple[np.ndarray | None, np.ndarray] | None:
        """``(ids, frames)`` of the envs still running (``ids`` None when all are), or None when none is."""
        active = ~self.done
        if active.all():
            return None, np.minimum(self.frame, self.num_frames - 1)
        ids = np.flatnonzero(active)
        return (ids, np.minimum(self.frame[ids], self.num_frames - 1)) if ids.size else None

    def step(self, actions: np.ndarray) -> StepResult:
        running = self._running()
        if running is None:
            return self._all_frozen()
        ids, f = running
        a = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, self.action_dim)
        if ids is not None:
            a = a[ids]
        a = np.clip(np.nan_to_num(a, nan=0.0, posinf=1.0, neginf=-1.0), -1.0, 1.0)
        q_tar = self._q_ref_flat[f] + a * self.action_scale
        return self._advance(q_tar, f, ids)

    def step_targets(self, q_target: np.ndarray) -> StepResult:
        """Like :meth:`step`, with **absolute** joint position targets instead of residual actions.

        ``q_target`` (N, 19 H) (clip joint order, rad) is held as the position-servo target for this step
        (rows of ended envs are ignored; MuJoCo clamps to the actuators' ctrlrange). The residual action
        ``a`` of :meth:`step` is the special case ``q_target = q_ref[frame] + clip(a, -1, 1) * scale``;
        open-loop trajectories (the sampling baseline's, :mod:`contrack.evaluation.trajectory_eval`)
        replay exactly through this method whatever their distance from the reference.
        """
        running = self._running()
        if running is None:
            return self._all_frozen()
        ids, f = running
        q_tar = np.asarray(q_target, dtype=np.float64).reshape(self.num_envs, self.action_dim)
        q_tar = q_tar if ids is None else q_tar[ids]
        if not np.isfinite(q_tar).all():
            raise ValueError("step_targets: non-finite joint targets")
        return self._advance(np.array(q_tar, dtype=np.float64), f, ids)

    # ---- virtual object controller ----------------------------------------------------------------
    def set_virtual_gain(self, gains: np.ndarray | float, damping: np.ndarray | float | None = None) -> None:
        """Per-env gains of the virtual object controller (:mod:`contrack.sim.virtual_object`).

        Args:
            gains: (N,) or a scalar: stiffness ``k_p`` per unit mass / inertia (1/s^2); 0 = off (default).
            damping: (N,) or a scalar ``k_d`` (1/s); None = critical, ``2 zeta sqrt(k_p)``
                (``zeta`` = ``EnvConfig.virtual_object.damping_ratio``).

        The gains hold until changed (resets do not clear them). While every stepped env has gain and
        damping 0 the step is exactly the step without the controller (no wrench, no cost).
        """
        g = np.broadcast_to(np.asarray(gains, dtype=np.float64), (self.num_envs,)).copy()
        if not np.isfinite(g).all() or (g < 0).any():
            raise ValueError("virtual object gains must be finite and >= 0")
        if damping is None:
            d = None
        else:
            d = np.broadcast_to(np.asarray(damping, dtype=np.float64), (self.num_envs,)).copy()
            if not np.isfinite(d).all() or (d < 0).any():
                raise ValueError("virtual object damping must be finite and >= 0")
        self._vgain, self._vdamp = g, d
        self._vgain_on = bool((g > 0).any() or (d is not None and (d > 0).any()))
        if self._vgain_on and self.virtual_object is None:
            if not getattr(self.backend, "supports_xfrc", False):
                raise ValueError("this physics backend does not support body wrenches (virtual object controller)")
            self.virtual_object = VirtualObjectController(
                self.scene, self.layout, self.reference, self.config.virtual_object
            )

    @property
    def virtual_gain(self) -> np.ndarray:
        """(N,) the current virtual object gains ``k_p`` (1/s^2)."""
        return self._vgain.copy()

    @property
    def virtual_wrench(self) -> np.ndarray:
        """(N, O, 6) the virtual object wrench ``[force (N), torque (N m)]`` (world frame, at the centre of mass)
        each env received in the last step (zeros for envs not stepped or without gain)."""
        return self._vwrench.copy()

    def _virtual_xfrc(self, f: np.ndarray, ids: np.ndarray | None) -> np.ndarray | None:
        """``xfrc_applied`` rows for the stepped envs, or None when none of them has a gain."""
        if self._vwrench_set:
            self._vwrench.fill(0.0)
            self._vwrench_set = False
        if not self._vgain_on:
            return None
        sel = slice(None) if ids is None else ids
        g = self._vgain[sel]
        d = None if self._vdamp is None else self._vdamp[sel]
        on = (g > 0) if d is None else ((g > 0) | (d > 0))
        if not on.any():
            return None
        states = self.backend.states[sel]
        wrench = self.virtual_object.wrench(states, f, g, d)
        wrench[~on] = 0.0
        self._vwrench[sel] = wrench
        self._vwrench_set = True
        return self.virtual_object.xfrc(wrench)

    def _advance(self, q_tar: np.ndarray, f: np.ndarray, ids: np.ndarray | None) -> StepResult:
        """Step the active envs (``ids``, None = all) with joint targets ``q_tar`` (n, 19 H) at frames ``f``."""
        if self._ctrl_index is not None:
            ctrl = np.empty((len(f), self.model.nu))
            ctrl[:, self._ctrl_index] = q_tar
            q_tar = ctrl
        t0 = time.perf_counter()
        xfrc = self._virtual_xfrc(f, ids)
        out = self.backend.step(q_tar, ids) if xfrc is None else self.backend.step(q_tar, ids, xfrc=xfrc)
        t1 = time.perf_counter()
        res = self._score(out.states, out.prev_states, out.sensordata, out.diverged, f, ids)
        t2 = time.perf_counter()
        self.timing["physics"] += t1 - t0
        self.timing["rewards_obs"] += t2 - t1
        self.timing["steps"] += 1
        if ids is None:
            return res
        return self._expand(res, ids)

    def _score(self, states, prev_states, sensordata, diverged, f, ids):
        lay, ref, sim = self.layout, self.reference, self.config.sim
        sel = slice(None) if ids is None else ids
        q, qd = lay.joints(states)
        pos, quat, lin, ang = lay.object_state(states)
        unstable = self._unstable(diverged, states)
        any_unstable = bool(unstable.any())
        if any_unstable:
            states, prev_states, sensordata = states.copy(), prev_states.copy(), sensordata.copy()
            bad = np.flatnonzero(unstable)
            safe = self._ref_states[f[bad]]
            states[bad], prev_states[bad], sensordata[bad] = safe, safe, 0.0
            self.backend.set_states(bad if ids is None else ids[bad], safe)
            q, qd = lay.joints(states)
            pos, quat, lin, ang = lay.object_state(states)
            self.unstable_count += int(bad.size)

        mid_pos, mid_quat = lay.object_poses(prev_states)
        c_sim, y_sim = self.contacts.read(sensordata, mid_pos, mid_quat)
        c_ref, y_ref = ref.contact[f], ref.contact_points[f]
        q_ref = ref.qpos[f]
        aux: dict = {}
        terms, groups = reward_terms(
            self.config.rewards, q=q, q_ref=q_ref, qd=qd, qd_prev=self._qd_prev[sel],
            obj_pos=pos, obj_pos_ref=ref.obj_pos[f], obj_quat=quat, obj_quat_ref=ref.obj_quat[f],
            obj_linvel=lin, obj_linvel_prev=self._lin_prev[sel], obj_angvel=ang, obj_angvel_prev=self._ang_prev[sel],
            c_sim=c_sim, y_sim=y_sim, c_ref=c_ref, y_ref=y_ref, aux=aux,
        )
        pos_err, rot_err = aux["obj_pos_err"], aux["obj_rot_err"]  # (n, O)
        if self.num_objects == 1:
            pos_max = pos_mean = pos_err[:, 0]
            rot_max = rot_mean = rot_err[:, 0]
        else:
            pos_max, rot_max = pos_err.max(axis=1), rot_err.max(axis=1)
            pos_mean, rot_mean = pos_err.mean(axis=1), rot_err.mean(axis=1)
        thr_pos, thr_rot = self.thresholds
        terminated = (pos_max > thr_pos) | (rot_max > thr_rot) | unstable
        truncated = (f >= self.num_frames - 1) & ~terminated
        if any_unstable:
            for v in (*terms.values(), *groups.values()):
                v[unstable] = 0.0

        # bookkeeping: previous velocities (updated every step), frame, ended flags
        if ids is None:  # copies: qd may be a view into the backend's rollout buffer
            np.copyto(self._qd_prev, qd)
            np.copyto(self._lin_prev, lin)
            np.copyto(self._ang_prev, ang)
        else:
            self._qd_prev[ids], self._lin_prev[ids], self._ang_prev[ids] = qd, lin, ang
        ended = terminated | truncated
        new_frame = f + 1
        np.minimum(new_frame, self.num_frames - 1, out=new_frame)
        if ended.any():
            new_frame[ended] = f[ended]
            rows = np.flatnonzero(ended) if ids is None else ids[ended]
            self.done[rows] = True
            self._ended_terminated[rows] = terminated[ended]
            self._ended_truncated[rows] = truncated[ended]
        self.frame[sel] = new_frame
        critic = self.obs_builder.build(new_frame, q, qd, pos, quat, lin, ang, c_sim)
        self._obs[sel] = critic
        self.actor_obs.push(sel, critic)
        obs = self.actor_obs.actor(sel, critic)
        if obs is critic:
            critic = critic.copy()
        self._actor[sel] = obs
        joint_abs = np.abs(aux["joint_err"]) @ self._joint_mean  # (n, 2): arm, finger
        info = {
            "obj_pos_err": pos_mean,
            "obj_rot_err": rot_mean,
            "obj_pos_err_o": pos_err,
            "obj_rot_err_o": rot_err,
            "obj_pos_err_max": pos_max,
            "obj_rot_err_max": rot_max,
            "arm_err": joint_abs[:, 0],
            "finger_err": joint_abs[:, 1],
            "contact_sim": c_sim,
            "contact_ref": c_ref,
            "contact_points_sim": y_sim,
            "contact_points_ref": y_ref,
            "contact_pt_err": np.sqrt(aux["contact_sq_dist"]),
            "unstable": unstable,
            "frozen": np.zeros(len(f), dtype=bool),
        }
        return StepResult(
            obs=obs, critic_obs=critic, rewards=groups, terms=terms, terminated=terminated, truncated=truncated,
            frame=f.copy(), info=info,
        )

    def _unstable(self, diverged: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Diverged physics, or some velocity component beyond its bound (NaN counts as unstable)."""
        ok = np.abs(states[:, self._qvel_span]) <= self._qvel_bound  # False for NaN too
        if ok.all():  # the common case: no per-row reduction
            return diverged.copy()
        return diverged | ~ok.all(axis=1)

    def _expand(self, res: StepResult, ids: np.ndarray) -> StepResult:
        """Full-batch result from the stepped subset; frozen envs repeat their ending flags, zero rewards."""
        n = self.num_envs
        frozen = np.ones(n, dtype=bool)
        frozen[ids] = False

        def full(x: np.ndarray, fill=0) -> np.ndarray:
            outv = np.full((n, *x.shape[1:]), fill, dtype=x.dtype)
            outv[ids] = x
            return outv

        terminated = full(res.terminated)
        truncated = full(res.truncated)
        terminated[frozen] = self._ended_terminated[frozen]
        truncated[frozen] = self._ended_truncated[frozen]
        frame = full(res.frame)
        frame[frozen] = np.minimum(self.frame[frozen], self.num_frames - 1)
        info = {k: full(v) for k, v in res.info.items()}
        info["frozen"] = frozen
        return StepResult(
            obs=self._actor.copy(), critic_obs=self._obs.copy(), rewards={k: full(v) for k, v in res.rewards.items()},
            terms={k: full(v) for k, v in res.terms.items()}, terminated=terminated, truncated=truncated,
            frame=frame, info=info,
        )

    def _all_frozen(self) -> StepResult:
        n, o, h = self.num_envs, self.num_objects, self.num_hands
        links = len(self.reference.link_names)
        zeros = np.zeros(n, dtype=np.float32)
        f = np.minimum(self.frame, self.num_frames - 1)
        info = {
            **{k: np.zeros(n) for k in ("obj_pos_err", "obj_rot_err", "obj_pos_err_max", "obj_rot_err_max",
                                        "arm_err", "finger_err")},  # fmt: skip
            "obj_pos_err_o": np.zeros((n, o)), "obj_rot_err_o": np.zeros((n, o)),
            "contact_sim": np.zeros((n, o, h, links), bool), "contact_ref": np.zeros((n, o, h, links), bool),
            "contact_points_sim": np.zeros((n, o, h, links, 3)), "contact_points_ref": np.zeros((n, o, h, links, 3)),
            "contact_pt_err": np.zeros((n, o, h, links)),
            "unstable": np.zeros(n, bool), "frozen": np.ones(n, bool),
        }  # fmt: skip
        return StepResult(
            obs=self._actor.copy(), critic_obs=self._obs.copy(), rewards={g: zeros.copy() for g in GROUPS},
            terms={k: zeros.copy() for k in TERM_NAMES}, terminated=self._ended_terminated.copy(),
            truncated=self._ended_truncated.copy(), frame=f, info=info,
        )

    def close(self) -> None:
        close = getattr(self.backend, "close", None)
        if close is not None:
            close()


def _quat_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q_xyzw).as_matrix()


__all__ = ["TrackingEnv", "TERM_NAMES", "GROUPS"]
