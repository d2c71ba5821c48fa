"""The batched MuJoCo tracking environment (:class:`TrackingEnv`, implements :class:`contrack.sim.api.GuidedEnvAPI`).

One step, for every env (release order, docs/simulation.md#episode-flow):

1. ``f = min(frame, T - 1)``; ``q_tar = q_ref[f] + clip(a, -1, 1) * scale`` (arm 0.01 rad, fingers
   0.25 rad) is the position-servo target, held for ``decimation`` = 2 physics steps of 1/120 s, stepped
   for all envs at once by the physics backend ``env.sim.physics`` names (C MuJoCo,
   :class:`contrack.sim.physics.MujocoRolloutBackend`, or MuJoCo Warp, :mod:`contrack.sim.warp_physics`);
2. the post-step state is scored against the reference at the same ``f`` (:meth:`TrackingEnv._score`:
   object errors, joint errors, contacts, rewards, terminations; :mod:`contrack.sim.rewards`), with the
   sim contacts of the last physics sub-step (:mod:`contrack.sim.contacts`);
3. ``terminated``: some object is more than ``pos_threshold`` / ``rot_threshold`` from its reference
   (the thresholds and their curriculum: :mod:`contrack.sim.curriculum`);
   ``truncated``: ``f == T - 1`` (the time-out, bootstrap) and not terminated;
4. the previous velocities (for the acceleration penalties) become this step's velocities and ``frame``
   advances by one; the observation is built at the new frame.

An env whose episode ended stays ended (frozen: not stepped, zero rewards, the same ending flags, info
``frozen``) until :meth:`TrackingEnv.reset_envs` restarts it. The step ``info`` has the layout
:data:`contrack.sim.api.STEP_INFO`.

State capture / restore: a state is MuJoCo's full physics state (:mod:`contrack.sim.state`); the env's
own bookkeeping is the frame index (given to :meth:`~TrackingEnv.reset_envs`) and the previous velocities,
which are the velocities in the state itself. The solver warm start is not carried between steps, so
``reset_envs(ids, frames, capture_states(ids))`` followed by the same actions reproduces the same states
and rewards exactly.

Observations: :mod:`contrack.sim.observations` (release layout; actor = critic unless
:class:`~contrack.sim.config.ObsConfig` asks for the compact actor, delay or noise).

Guidance (:mod:`contrack.sim.guidance`): :meth:`TrackingEnv.set_virtual_gain` sets per-env gains of a PD
wrench pulling each object toward its reference pose (:mod:`contrack.sim.virtual_object`),
:meth:`TrackingEnv.set_contact_gain` those of the virtual contact guidance pulling the reference contact
points toward the robot links (:mod:`contrack.sim.contact_guidance`); both are applied as ``xfrc_applied``
computed from the pre-step state and held over the physics sub-steps; gains 0 (the default) step exactly
as without them.

Per-env physics: :meth:`TrackingEnv.set_physics_params` scales object mass, friction and actuator gains
per env (:class:`~contrack.sim.physics.ModelParams`, the backend's model copies); all 1 (the default) is
the nominal model itself. :meth:`TrackingEnv.step_targets` steps with absolute joint targets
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
from typing import Any, NamedTuple

import mujoco
import numpy as np

from contrack.core.rotations import quat_multiply, quat_rotate
from contrack.datasets.clip import Clip, read_clip
from contrack.robot.spec import N_ARM, N_ARM_HAND
from contrack.sim.api import STEP_INFO, StepResult
from contrack.sim.backends import make_backend
from contrack.sim.config import EnvConfig
from contrack.sim.contacts import ContactReader
from contrack.sim.curriculum import ThresholdCurriculum
from contrack.sim.guidance import EnvGuidance
from contrack.sim.hinge import hinge_angles
from contrack.sim.observations import ActorCorruption, ObservationBuilder
from contrack.sim.physics import FULLPHYSICS, ModelParams, PhysicsBackend, StepOutput
from contrack.sim.reference import Reference, finite_difference, reference_from_clip
from contrack.sim.rewards import GROUPS, TERM_NAMES, reward_terms
from contrack.sim.scene import TrackingScene, build_scene
from contrack.sim.state import StateLayout


class _ObjectErrors(NamedTuple):
    """The object pose errors of one step: per object (n, O) and reduced over objects (n,)."""

    pos: np.ndarray
    rot: np.ndarray
    pos_mean: np.ndarray
    rot_mean: np.ndarray
    pos_max: np.ndarray
    rot_max: np.ndarray


class TrackingEnv:
    """N environments tracking one clip. See the module docstring for the step semantics.

    Args:
        clip: a :class:`~contrack.datasets.clip.Clip` or the path of a clip file.
        config: environment configuration (``num_envs`` and everything else).
        scene: a prebuilt scene of this clip (built from ``config.scene`` otherwise).
        backend: a physics backend over ``scene.model`` (otherwise the one ``config.sim.physics`` names,
            :func:`contrack.sim.backends.make_backend`).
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
        self.hands = tuple("right" if bool(r) else "left" for r in self.clip.is_rhand)
        self.critic_obs_dim = self.obs_builder.dim
        self.action_dim = N_ARM_HAND * self.num_hands
        self.state_dim = self.layout.nstate
        self.backend: PhysicsBackend = backend or make_backend(
            self.model,
            self.num_envs,
            cfg.sim,
            object_bodies=np.array([o.body_id for o in self.scene.objects], dtype=np.int64),
        )
        self.rng = np.random.default_rng(cfg.seed)
        slices = self.obs_builder.slices
        self.actor_obs = ActorCorruption(self.num_envs, (slices["all_qpos"], slices["all_qvel"]), cfg.obs, self.rng)
        self.obs_dim = self.actor_obs.dim_zv if self.actor_obs.compact else self.critic_obs_dim

        scale = np.full(N_ARM_HAND, cfg.sim.finger_action_scale)
        scale[:N_ARM] = cfg.sim.arm_action_scale
        self.action_scale = np.tile(scale, self.num_hands)  # (19 H,)
        self.q_ref = self.reference.qpos.reshape(self.num_frames, -1)  # (T, 19 H)
        act = self.scene.ids.actuator_id.reshape(-1)
        self._ctrl_index = None if np.array_equal(act, np.arange(self.model.nu)) else act
        self._joint_mean = np.zeros((self.action_dim, 2))  # |q - q_ref| (n, 19 H) @ -> arm, finger means
        for h in range(self.num_hands):
            self._joint_mean[N_ARM_HAND * h : N_ARM_HAND * h + N_ARM, 0] = 1.0 / (N_ARM * self.num_hands)
            self._joint_mean[N_ARM_HAND * h + N_ARM : N_ARM_HAND * (h + 1), 1] = 1.0 / (
                (N_ARM_HAND - N_ARM) * self.num_hands
            )
        self._info_sizes = {"O": self.num_objects, "H": self.num_hands, "L": len(self.reference.link_names)}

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
        self.curriculum = ThresholdCurriculum(cfg.termination)
        self.guidance = EnvGuidance(
            self.scene, self.layout, self.reference, cfg.virtual_object, n, self.backend.supports_xfrc
        )
        self._link_index = self.scene.link_pos_adr[..., None] + np.arange(3)  # (H, L, 3) into sensordata
        self._link_pos = np.zeros((n, h, len(self.reference.link_names), 3))  # last sensed link positions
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
            template,
            t * dt,
            ref.qpos,
            ref.qvel,
            ref.obj_pos,
            ref.obj_quat,
            ref.obj_linvel,
            ref.obj_angvel,
            angles,
            rates,
        )

    def reference_states(self) -> np.ndarray:
        """(T, state_dim): the reference as physics states with finite-difference velocities."""
        return self._ref_states.copy()

    # ---- thresholds, curriculum, env-level state -------------------------------------------------
    @property
    def thresholds(self) -> tuple[float, float]:
        """The current pose-break thresholds (m, rad)."""
        return self.curriculum.thresholds

    @property
    def eval_mode(self) -> bool:
        return self.curriculum.eval_mode

    def set_eval_mode(self, on: bool = True) -> None:
        """Evaluation thresholds (0.10 m / 1.00 rad, never tightened) while on."""
        self.curriculum.eval_mode = bool(on)

    def update_curriculum(self, success: np.ndarray | float) -> None:
        """Feed the success (bool per ending episode, or a rate) of the episodes that just ended
        (:meth:`contrack.sim.curriculum.ThresholdCurriculum.update`)."""
        self.curriculum.update(success)

    def state_dict(self) -> dict[str, Any]:
        """Env-level state a checkpoint needs: the curriculum, the RNG, the unstable counter."""
        return {
            **self.curriculum.state_dict(),
            "unstable_count": self.unstable_count,
            "rng": self.rng.bit_generator.state,
        }

    def reseed(self, seed: int) -> None:
        """Restart the env's random stream (observation delay and noise draws, random reset frames) from
        ``seed``, as if built with it."""
        self.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.curriculum.load_state_dict(state)
        self.unstable_count = int(state.get("unstable_count", 0))
        if "rng" in state:
            self.rng.bit_generator.state = state["rng"]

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
        self._link_pos[ids] = sens[:, self._link_index]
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
        # = clip(nan_to_num(a, nan=0, posinf=1, neginf=-1), -1, 1): clip maps +-inf to +-1, then NaN -> 0
        a = np.clip(a, -1.0, 1.0)
        nan = np.isnan(a)
        if nan.any():
            a[nan] = 0.0
        q_tar = self.q_ref[f] + a * self.action_scale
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

    def controls(self, q_target: np.ndarray) -> np.ndarray:
        """(..., nu) the actuator controls of joint targets (..., 19 H) in clip joint order."""
        if self._ctrl_index is None:
            return q_target
        ctrl = np.empty((*q_target.shape[:-1], self.model.nu))
        ctrl[..., self._ctrl_index] = q_target
        return ctrl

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
        self.guidance.set_gain(gains, damping)

    def set_contact_gain(self, gains: np.ndarray | float, free: np.ndarray | float | None = None) -> None:
        """Per-env stiffnesses of the virtual contact guidance (:mod:`contrack.sim.contact_guidance`).

        Args:
            gains: (N,) or a scalar ``k`` (1/s^2 per unit mass) of the sites whose reference link is in contact
                (pulled toward the link); 0 = off (default).
            free: (N,) or a scalar, the sites not in contact (pulled toward their reference position);
                None = the same as ``gains``.

        Summed with the object-pose wrench of :meth:`set_virtual_gain`; all zero steps exactly as without it.
        """
        self.guidance.set_contact_gain(gains, free)

    @property
    def contact_gain(self) -> np.ndarray:
        """(N,) the current contact-guidance stiffness of attached sites (1/s^2)."""
        return self.guidance.contact_attach.copy()

    # ---- per-env physics parameters ---------------------------------------------------------------
    def set_physics_params(self, env_ids: np.ndarray, params: ModelParams) -> None:
        """Object mass, friction and actuator gain scales of ``env_ids`` (:class:`~contrack.sim.physics.
        ModelParams`, one row per env; all 1 = the nominal model, the default). They hold until changed,
        through resets and state restores."""
        self.backend.set_model_params(np.asarray(env_ids, dtype=np.int64).reshape(-1), params)

    @property
    def physics_params(self) -> ModelParams:
        """The physics parameter scales of every env."""
        return self.backend.model_params

    def displace_objects(self, states: np.ndarray, translation: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """Copies of ``states`` (n, state_dim) with every free object moved rigidly: turned by ``yaw`` (n,) rad
        about the vertical axis through its centre of mass, then shifted by ``translation`` (n, 3) m (world).

        Linear velocities turn with the object (angular velocities are body-frame and keep their values);
        hinged parts (ARCTIC) ride on their parent. The perturbed evaluation's initial object pose noise.
        """
        out = np.array(states, dtype=np.float64).reshape(-1, self.state_dim)
        lay = self.layout
        half = 0.5 * np.asarray(yaw, dtype=np.float64).reshape(-1, 1)
        q_yaw = np.concatenate([np.zeros((len(out), 2)), np.sin(half), np.cos(half)], axis=1)[:, None]  # xyzw
        pos, quat = out[:, lay.free_pos], out[:, lay.free_quat]  # (n, F, 3), (n, F, 4) xyzw
        ipos = self.model.body_ipos[[self.scene.objects[i].body_id for i in lay.free_objects]]
        com = pos + quat_rotate(quat, np.broadcast_to(ipos, pos.shape))
        q_yaw = np.broadcast_to(q_yaw, quat.shape)
        new_pos = com + quat_rotate(q_yaw, pos - com) + np.asarray(translation, dtype=np.float64).reshape(-1, 1, 3)
        out[:, lay.free_pos] = new_pos
        out[:, lay.free_quat] = quat_multiply(q_yaw, quat)
        out[:, lay.free_linvel] = quat_rotate(q_yaw, out[:, lay.free_linvel])
        return out

    @property
    def virtual_gain(self) -> np.ndarray:
        """(N,) the current virtual object gains ``k_p`` (1/s^2)."""
        return self.guidance.gains.copy()

    @property
    def virtual_wrench(self) -> np.ndarray:
        """(N, O, 6) the virtual object wrench ``[force (N), torque (N m)]`` (world frame, at the centre of mass)
        each env received in the last step (zeros for envs not stepped or without gain)."""
        return self.guidance.wrench

    def virtual_assistance(self) -> np.ndarray:
        """(N, O) the last step's virtual wrench in units of each object's weight
        (:meth:`contrack.sim.virtual_object.VirtualObjectController.assistance`)."""
        return self.guidance.assistance()

    # ---- one step: physics, then the score of the post-step state ---------------------------------
    def _advance(self, q_tar: np.ndarray, f: np.ndarray, ids: np.ndarray | None) -> StepResult:
        """Step the active envs (``ids``, None = all) with joint targets ``q_tar`` (n, 19 H) at frames ``f``."""
        ctrl = self.controls(q_tar)
        t0 = time.perf_counter()
        xfrc = self.guidance.xfrc(self.backend.states, f, ids, self._link_pos)
        out = self.backend.step(ctrl, ids) if xfrc is None else self.backend.step(ctrl, ids, xfrc=xfrc)
        t1 = time.perf_counter()
        res = self._score(out, f, ids)
        t2 = time.perf_counter()
        self.timing["physics"] += t1 - t0
        self.timing["rewards_obs"] += t2 - t1
        self.timing["steps"] += 1
        if ids is None:
            return res
        return self._expand(res, ids)

    def _score(self, out: StepOutput, f: np.ndarray, ids: np.ndarray | None) -> StepResult:
        """Score the stepped envs' post-step states against the reference at ``f``, end their episodes
        where they broke or timed out, and observe them at the next frame."""
        sel = slice(None) if ids is None else ids
        states, prev_states, sensordata, unstable = self._replace_unstable(out, f, ids)
        self._link_pos[sel] = sensordata[:, self._link_index]
        q, qd = self.layout.joints(states)
        pos, quat, lin, ang = self.layout.object_state(states)
        c_sim, y_sim = self.contacts.read(sensordata, *self.layout.object_poses(prev_states))
        c_ref, y_ref = self.reference.contact[f], self.reference.contact_points[f]
        aux: dict[str, np.ndarray] = {}
        terms, groups = self._rewards(f, sel, q, qd, pos, quat, lin, ang, (c_sim, y_sim, c_ref, y_ref), aux)
        err = _object_errors(aux, self.num_objects)
        terminated, truncated = self._terminations(err, unstable, f)
        if unstable.any():
            for v in (*terms.values(), *groups.values()):
                v[unstable] = 0.0
        new_frame = self._end_step(f, ids, (qd, lin, ang), terminated, truncated)
        obs, critic = self._observe(sel, new_frame, (q, qd, pos, quat, lin, ang), c_sim)
        joint = np.abs(aux["joint_err"]) @ self._joint_mean  # (n, 2): arm, finger mean |q - q_ref|
        info = {  # the layout of contrack.sim.api.STEP_INFO
            "obj_pos_err": err.pos_mean,
            "obj_rot_err": err.rot_mean,
            "obj_pos_err_o": err.pos,
            "obj_rot_err_o": err.rot,
            "obj_pos_err_max": err.pos_max,
            "obj_rot_err_max": err.rot_max,
            "arm_err": joint[:, 0],
            "finger_err": joint[:, 1],
            "contact_sim": c_sim,
            "contact_ref": c_ref,
            "contact_points_sim": y_sim,
            "contact_points_ref": y_ref,
            "contact_pt_err": np.sqrt(aux["contact_sq_dist"]),
            "unstable": unstable,
            "frozen": np.zeros(len(f), dtype=bool),
        }
        return StepResult(
            obs=obs,
            critic_obs=critic,
            rewards=groups,
            terms=terms,
            terminated=terminated,
            truncated=truncated,
            frame=f.copy(),
            info=info,
        )

    def _replace_unstable(
        self, out: StepOutput, f: np.ndarray, ids: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(states, prev_states, sensordata, unstable)``: the step's output with every unstable env's
        states replaced by the reference state of its frame (in the backend too) and its sensors zeroed."""
        states, prev_states, sensordata = out.states, out.prev_states, out.sensordata
        unstable = self._unstable(out.diverged, states)
        if unstable.any():
            states, prev_states, sensordata = states.copy(), prev_states.copy(), sensordata.copy()
            bad = np.flatnonzero(unstable)
            safe = self._ref_states[f[bad]]
            states[bad], prev_states[bad], sensordata[bad] = safe, safe, 0.0
            self.backend.set_states(bad if ids is None else ids[bad], safe)
            self.unstable_count += int(bad.size)
        return states, prev_states, sensordata, unstable

    def _unstable(self, diverged: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Diverged physics, or some velocity component beyond its bound (NaN counts as unstable)."""
        ok = np.abs(states[:, self._qvel_span]) <= self._qvel_bound  # False for NaN too
        if ok.all():  # the common case: no per-row reduction
            return diverged.copy()
        return diverged | ~ok.all(axis=1)

    def _rewards(
        self,
        f: np.ndarray,
        sel: slice | np.ndarray,
        q: np.ndarray,
        qd: np.ndarray,
        pos: np.ndarray,
        quat: np.ndarray,
        lin: np.ndarray,
        ang: np.ndarray,
        contacts: tuple[np.ndarray, ...],
        aux: dict[str, np.ndarray],
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """The named reward terms and their groups at reference frame ``f`` (``contacts``: ``c_sim, y_sim,
        c_ref, y_ref``; ``aux`` receives the object, joint and contact-point errors)."""
        ref = self.reference
        c_sim, y_sim, c_ref, y_ref = contacts
        return reward_terms(
            self.config.rewards,
            q=q,
            q_ref=ref.qpos[f],
            qd=qd,
            qd_prev=self._qd_prev[sel],
            obj_pos=pos,
            obj_pos_ref=ref.obj_pos[f],
            obj_quat=quat,
            obj_quat_ref=ref.obj_quat[f],
            obj_linvel=lin,
            obj_linvel_prev=self._lin_prev[sel],
            obj_angvel=ang,
            obj_angvel_prev=self._ang_prev[sel],
            c_sim=c_sim,
            y_sim=y_sim,
            c_ref=c_ref,
            y_ref=y_ref,
            aux=aux,
        )

    def _terminations(self, err: _ObjectErrors, unstable: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(terminated, truncated)``: some object broke a threshold or the physics was unstable; the time-out."""
        thr_pos, thr_rot = self.thresholds
        terminated = (err.pos_max > thr_pos) | (err.rot_max > thr_rot) | unstable
        truncated = (f >= self.num_frames - 1) & ~terminated
        return terminated, truncated

    def _end_step(
        self,
        f: np.ndarray,
        ids: np.ndarray | None,
        velocities: tuple[np.ndarray, np.ndarray, np.ndarray],
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> np.ndarray:
        """Bookkeeping after the score: the previous velocities ``(qd, lin, ang)``, ended flags, frames;
        returns the stepped envs' new frames (``f + 1``, or ``f`` where the episode ended)."""
        qd, lin, ang = velocities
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
        self.frame[slice(None) if ids is None else ids] = new_frame
        return new_frame

    def _observe(
        self, sel: slice | np.ndarray, frames: np.ndarray, state: tuple[np.ndarray, ...], c_sim: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(actor obs, critic obs)`` of the stepped envs at ``frames`` from ``state`` = ``(q, qd, pos, quat,
        lin, ang)`` and the sim contacts, stored as the envs' current ones."""
        q, qd, pos, quat, lin, ang = state
        critic = self.obs_builder.build(frames, q, qd, pos, quat, lin, ang, c_sim)
        self._obs[sel] = critic
        self.actor_obs.push(sel, critic)
        obs = self.actor_obs.actor(sel, critic)
        if obs is critic:
            critic = critic.copy()
        self._actor[sel] = obs
        return obs, critic

    # ---- envs that were not stepped ---------------------------------------------------------------
    def _info_fill(self, name: str) -> np.ndarray:
        """The :data:`~contrack.sim.api.STEP_INFO` entry ``name`` of N envs none of which was stepped."""
        spec = STEP_INFO[name]
        return np.full(spec.shape(self.num_envs, self._info_sizes), spec.fill, dtype=spec.dtype)

    def _expand(self, res: StepResult, ids: np.ndarray) -> StepResult:
        """Full-batch result from the stepped subset; frozen envs repeat their ending flags, zero rewards."""
        n = self.num_envs
        frozen = np.ones(n, dtype=bool)
        frozen[ids] = False

        def full(x: np.ndarray, fill: float | bool = 0) -> np.ndarray:
            outv = np.full((n, *x.shape[1:]), fill, dtype=x.dtype)
            outv[ids] = x
            return outv

        terminated = full(res.terminated)
        truncated = full(res.truncated)
        terminated[frozen] = self._ended_terminated[frozen]
        truncated[frozen] = self._ended_truncated[frozen]
        frame = full(res.frame)
        frame[frozen] = np.minimum(self.frame[frozen], self.num_frames - 1)
        return StepResult(
            obs=self._actor.copy(),
            critic_obs=self._obs.copy(),
            rewards={k: full(v) for k, v in res.rewards.items()},
            terms={k: full(v) for k, v in res.terms.items()},
            terminated=terminated,
            truncated=truncated,
            frame=frame,
            info={k: full(v, STEP_INFO[k].fill) for k, v in res.info.items()},
        )

    def _all_frozen(self) -> StepResult:
        zeros = np.zeros(self.num_envs, dtype=np.float32)
        return StepResult(
            obs=self._actor.copy(),
            critic_obs=self._obs.copy(),
            rewards={g: zeros.copy() for g in GROUPS},
            terms={k: zeros.copy() for k in TERM_NAMES},
            terminated=self._ended_terminated.copy(),
            truncated=self._ended_truncated.copy(),
            frame=np.minimum(self.frame, self.num_frames - 1),
            info={k: self._info_fill(k) for k in STEP_INFO},
        )

    def close(self) -> None:
        self.backend.close()


def _object_errors(aux: dict[str, np.ndarray], num_objects: int) -> _ObjectErrors:
    """The per-object errors the reward computation left in ``aux``, with their means and maxima over objects."""
    pos, rot = aux["obj_pos_err"], aux["obj_rot_err"]  # (n, O)
    if num_objects == 1:
        return _ObjectErrors(pos, rot, pos[:, 0], rot[:, 0], pos[:, 0], rot[:, 0])
    return _ObjectErrors(pos, rot, pos.mean(axis=1), rot.mean(axis=1), pos.max(axis=1), rot.max(axis=1))


def _quat_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q_xyzw).as_matrix()


__all__ = ["TrackingEnv", "TERM_NAMES", "GROUPS"]
