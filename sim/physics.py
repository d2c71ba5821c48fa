"""The physics seam: a batched backend holding N full physics states and stepping them (here in C MuJoCo).

Everything above this module (rewards, observations, PPO) sees only numpy arrays: the states
``(N, nstate)`` in MuJoCo's ``mjSTATE_FULLPHYSICS`` layout (``[time, qpos, qvel, act, ...]``, see
:class:`contrack.sim.state.StateLayout`) and the sensor values ``(N, nsensordata)``. MuJoCo Warp implements
:class:`PhysicsBackend` with the same arrays (:mod:`contrack.sim.warp_physics`); :mod:`contrack.sim.backends`
builds the one ``env.sim.physics`` names.

:class:`MujocoRolloutBackend` is the CPU implementation: one persistent ``mujoco.rollout.Rollout``
thread pool and one ``MjData`` per thread. Each :meth:`~MujocoRolloutBackend.step` is one rollout call
of ``substeps`` physics steps from the stored states; the solver warm start is zero at the start of
each call (rollout's rule when no warm start is passed), so the stored state alone determines the next
step: a state captured and restored later reproduces the same trajectory bit for bit.

Body wrenches: ``step(ctrl, ids, xfrc=...)`` also holds ``xfrc_applied`` over the sub-steps (rollout control
spec ``CTRL | XFRC_APPLIED``); without ``xfrc`` the control spec is ``CTRL`` alone and the rollout zeroes
``xfrc_applied``, so a step without wrenches is bit-identical to one made before any wrench was applied.
Used by the virtual object controller (:mod:`contrack.sim.virtual_object`).

Per-env physics parameters: :meth:`PhysicsBackend.set_model_params` gives each env its own object mass,
friction and actuator gain scales (:class:`ModelParams`; the robust evaluation and the sampler's
robustification groups, docs/evaluation.md#perturbed-evaluation). ``mujoco.rollout`` takes one ``MjModel``
per rollout: the CPU backend keeps the shared nominal model for every env at scale 1 (so nominal envs step
exactly as before) and one modified copy per distinct parameter set (:func:`scaled_model`), shared by the
envs that use it.

Divergence: MuJoCo stops an env's rollout at the first warning (bad qpos / qvel / qacc, full
buffers) and repeats the last state, so its clock stops; :attr:`StepOutput.diverged` flags an env whose
time did not advance by ``substeps * dt`` or whose state is not finite.
"""

from __future__ import annotations

import contextlib
import copy
from dataclasses import dataclass
from typing import Protocol

import mujoco
import mujoco.rollout
import numpy as np

from contrack.core.cores import usable_cores

FULLPHYSICS = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
CTRL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL)
XFRC_CTRL_SPEC = CTRL_SPEC | int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)
"""Control spec of a step that also holds ``xfrc_applied`` (per step: ``[ctrl (nu), xfrc (nbody * 6)]``)."""


@dataclass(frozen=True)
class ModelParams:
    """Per-env physics parameter scales, each (n,) and 1.0 = the nominal model.

    Attributes:
        object_mass: object bodies' mass and inertia (uniform density change).
        friction: sliding friction of every geom (so of every contact: MuJoCo combines the two geoms'
            values by max or priority, both of which scale with a common factor).
        kp: position-actuator stiffness (``gainprm[0]`` and ``-biasprm[1]``).
        kd: position-actuator damping (``-biasprm[2]``).
    """

    object_mass: np.ndarray
    friction: np.ndarray
    kp: np.ndarray
    kd: np.ndarray

    FIELDS = ("object_mass", "friction", "kp", "kd")

    def __post_init__(self) -> None:
        arrays = [np.atleast_1d(np.asarray(getattr(self, f), dtype=np.float64)) for f in self.FIELDS]
        if len({a.shape for a in arrays}) != 1 or arrays[0].ndim != 1:
            raise ValueError("ModelParams: every field must be a (n,) array of the same n")
        if not all(np.isfinite(a).all() and (a > 0).all() for a in arrays):
            raise ValueError("ModelParams: scales must be finite and > 0")
        for name, a in zip(self.FIELDS, arrays):
            object.__setattr__(self, name, a)

    @classmethod
    def nominal(cls, n: int) -> ModelParams:
        """``n`` envs at the nominal model (every scale 1)."""
        return cls(*(np.ones(n) for _ in cls.FIELDS))

    @classmethod
    def uniform(
        cls,
        n: int,
        rng: np.random.Generator,
        mass: float = 0.0,
        friction: float = 0.0,
        kp: float = 0.0,
        kd: float = 0.0,
    ) -> ModelParams:
        """``n`` draws, each scale uniform in ``[1 - r, 1 + r]`` for its half-range ``r`` (0: nominal, no draw)."""
        out = []
        for r in (mass, friction, kp, kd):
            if not 0.0 <= r < 1.0:
                raise ValueError(f"ModelParams.uniform: half-ranges must be in [0, 1) (got {r})")
            out.append(rng.uniform(1.0 - r, 1.0 + r, size=n) if r > 0 else np.ones(n))
        return cls(*out)

    def __len__(self) -> int:
        return len(self.object_mass)

    def table(self) -> np.ndarray:
        """(n, 4) the scales, columns in :attr:`FIELDS` order."""
        return np.stack([getattr(self, f) for f in self.FIELDS], axis=1)

    def rows(self, index: np.ndarray | slice) -> ModelParams:
        """The parameters of some envs."""
        return ModelParams(*(getattr(self, f)[index] for f in self.FIELDS))


def scaled_model(model: mujoco.MjModel, object_bodies: np.ndarray, scales: np.ndarray) -> mujoco.MjModel:
    """A copy of ``model`` with one env's scales ``(object_mass, friction, kp, kd)`` (:class:`ModelParams`) applied.

    Mass-dependent constants (``body_invweight0`` and the like) are recomputed (``mj_setConst``).
    """
    mass, friction, kp, kd = (float(x) for x in scales)
    m = copy.copy(model)
    bodies = np.asarray(object_bodies, dtype=np.int64)
    m.body_mass[bodies] *= mass
    m.body_inertia[bodies] *= mass
    m.geom_friction[:, 0] *= friction
    m.actuator_gainprm[:, 0] *= kp
    m.actuator_biasprm[:, 1] *= kp
    m.actuator_biasprm[:, 2] *= kd
    if mass != 1.0:
        mujoco.mj_setConst(m, mujoco.MjData(m))
    return m


def checked_params(
    env_ids: np.ndarray, params: ModelParams, object_bodies: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(ids, table)`` of a :meth:`PhysicsBackend.set_model_params` call: the env ids as int64 and the
    (n, 4) scales; ValueError for a row count that is not the ids' or a mass scale without object bodies."""
    ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
    table = params.table()
    if len(table) != len(ids):
        raise ValueError(f"set_model_params: {len(table)} parameter rows for {len(ids)} envs")
    if object_bodies.size == 0 and (table[:, 0] != 1.0).any():
        raise ValueError("set_model_params: this backend was built without object bodies (mass scale)")
    return ids, table


@dataclass
class StepOutput:
    """What one batched physics step produced for the stepped envs (``n`` rows).

    Attributes:
        states: (n, nstate) the state after the last sub-step (also stored in the backend).
        prev_states: (n, nstate) the state before the last sub-step: the state MuJoCo's sensors (and
            contacts) in ``sensordata`` were computed at.
        sensordata: (n, nsensordata) sensor values of the last sub-step.
        diverged: (n,) bool, MuJoCo warned (the clock stopped) or the state is not finite.
    """

    states: np.ndarray
    prev_states: np.ndarray
    sensordata: np.ndarray
    diverged: np.ndarray


class PhysicsBackend(Protocol):
    """A batch of N physics states stepped together (what :class:`contrack.sim.env.TrackingEnv` calls)."""

    num_envs: int
    nstate: int
    nsensordata: int
    nu: int
    substeps: int
    nthread: int  # worker threads
    states: np.ndarray  # (N, nstate), the current states (read-only for callers)

    @property
    def supports_xfrc(self) -> bool:
        """Whether :meth:`step` accepts body wrenches (``xfrc=``)."""
        ...

    def set_states(self, env_ids: np.ndarray, states: np.ndarray) -> None: ...

    def set_model_params(self, env_ids: np.ndarray, params: ModelParams) -> None:
        """Give ``env_ids`` the physics parameter scales ``params`` (one row per env; all 1 = the nominal model).

        They hold until changed (state restores keep them); geometry is never changed, so
        :meth:`sensors_at` (contacts, positions) does not depend on them.
        """
        ...

    @property
    def model_params(self) -> ModelParams:
        """The current scales of every env."""
        ...

    def step(self, ctrl: np.ndarray, env_ids: np.ndarray | None = None, xfrc: np.ndarray | None = None) -> StepOutput:
        """Hold ``ctrl`` (n, nu) for ``substeps`` physics steps on ``env_ids`` (default all).

        ``xfrc`` (n, nbody * 6), on a backend with ``supports_xfrc``: body wrenches (MuJoCo ``xfrc_applied``,
        world frame, at the centre of mass) held over the same sub-steps.
        """
        ...

    def sensors_at(self, states: np.ndarray) -> np.ndarray:
        """(n, nsensordata): sensor values (contacts included) evaluated at ``states`` without stepping."""
        ...

    def close(self) -> None:
        """Release the backend's threads; it is not stepped afterwards."""
        ...


class MujocoRolloutBackend:
    """CPU MuJoCo: ``mujoco.rollout`` with a persistent thread pool (see the module docstring)."""

    supports_xfrc = True

    def __init__(
        self,
        model: mujoco.MjModel,
        num_envs: int,
        substeps: int = 2,
        nthread: int = 0,
        chunk_size: int = 0,
        object_bodies: np.ndarray | None = None,
    ):
        self.model = model
        self.object_bodies = np.zeros(0, dtype=np.int64) if object_bodies is None else np.asarray(object_bodies)
        self.num_envs = int(num_envs)
        self.substeps = int(substeps)
        self.nthread = int(nthread) if nthread > 0 else usable_cores()
        self.nstate = mujoco.mj_stateSize(model, FULLPHYSICS)
        self.nsensordata = int(model.nsensordata)
        self.nu = int(model.nu)
        self.nv = int(model.nv)
        self.dt = float(model.opt.timestep)
        self.chunk_size = int(chunk_size)
        self._pool = mujoco.rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        self._datas = [mujoco.MjData(model) for _ in range(max(1, self.nthread))]
        self._scratch = self._datas[0]
        self._models = [model] * self.num_envs
        self._params = np.ones((self.num_envs, len(ModelParams.FIELDS)))
        self._copies: dict[tuple[float, ...], mujoco.MjModel] = {}  # modified copies by their scales
        data = mujoco.MjData(model)
        state0 = np.empty(self.nstate)
        mujoco.mj_getState(model, data, state0, FULLPHYSICS)
        self.states = np.tile(state0, (self.num_envs, 1))
        self._alloc(self.num_envs)

    def _chunk(self, n: int) -> int:
        if self.chunk_size > 0:
            return self.chunk_size
        return max(1, n // (16 * self.nthread))

    def _alloc(self, n: int) -> None:
        self._n = n
        self._ctrl = np.empty((n, self.substeps, self.nu))
        self._traj = np.empty((n, self.substeps, self.nstate))
        self._sens = np.empty((n, self.substeps, self.nsensordata))
        self._init = np.empty((n, self.nstate))
        self._ctrl_x: np.ndarray | None = None  # (n, substeps, nu + 6 nbody), allocated on first use

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __del__(self) -> None:  # pragma: no cover - best effort
        with contextlib.suppress(Exception):  # a destructor must not raise (e.g. at interpreter exit)
            self.close()

    def set_states(self, env_ids: np.ndarray, states: np.ndarray) -> None:
        self.states[env_ids] = states

    def set_model_params(self, env_ids: np.ndarray, params: ModelParams) -> None:
        ids, table = checked_params(env_ids, params, self.object_bodies)
        self._params[ids] = table
        for i, row in zip(ids, table):
            key = tuple(float(x) for x in row)
            if all(x == 1.0 for x in key):
                self._models[i] = self.model
                continue
            if key not in self._copies:
                self._copies[key] = scaled_model(self.model, self.object_bodies, row)
            self._models[i] = self._copies[key]
        used = {id(m) for m in self._models}
        self._copies = {k: m for k, m in self._copies.items() if id(m) in used}  # drop unused copies

    @property
    def model_params(self) -> ModelParams:
        return ModelParams(*self._params.T.copy())

    @property
    def num_model_copies(self) -> int:
        """Modified model copies held (one per distinct non-nominal parameter set in use)."""
        return len(self._copies)

    def step(self, ctrl: np.ndarray, env_ids: np.ndarray | None = None, xfrc: np.ndarray | None = None) -> StepOutput:
        n = self.num_envs if env_ids is None else len(env_ids)
        if n == 0:
            empty = np.empty((0, self.nstate))
            return StepOutput(empty, empty, np.empty((0, self.nsensordata)), np.zeros(0, bool))
        if n != self._n:
            self._alloc(n)
        if xfrc is None:
            control, spec = self._ctrl, CTRL_SPEC
            control[:] = ctrl[:, None, :]
        else:
            if self._ctrl_x is None:
                self._ctrl_x = np.empty((n, self.substeps, self.nu + 6 * int(self.model.nbody)))
            control, spec = self._ctrl_x, XFRC_CTRL_SPEC
            control[:, :, : self.nu] = ctrl[:, None, :]
            control[:, :, self.nu :] = np.asarray(xfrc, dtype=np.float64).reshape(n, 1, -1)
        if env_ids is None:
            init = self.states  # C-contiguous (N, nstate): rollout reads it directly
            models = self._models
        else:
            init = self._init
            init[:] = self.states[env_ids]
            models = [self._models[i] for i in env_ids] if self._copies else self._models[:n]
        start_time = init[:, 0].copy()
        self._pool.rollout(
            models,
            self._datas,
            init,
            control,
            control_spec=spec,
            skip_checks=True,
            nstep=self.substeps,
            state=self._traj,
            sensordata=self._sens,
            chunk_size=self._chunk(n),
        )
        final = self._traj[:, -1]
        prev = self._traj[:, -2] if self.substeps > 1 else init.copy()
        # MuJoCo stops an env's rollout at its first warning: its clock then lags (or was reset to 0)
        diverged = np.abs(final[:, 0] - start_time - self.substeps * self.dt) > 0.5 * self.dt
        if not np.isfinite(final).all():  # rare: find the rows
            diverged |= ~np.isfinite(final).all(axis=1)
        if env_ids is None:
            self.states[:] = final
        else:
            self.states[env_ids] = final
        return StepOutput(final, prev, self._sens[:, -1], diverged)

    def sensors_at(self, states: np.ndarray) -> np.ndarray:
        out = np.zeros((len(states), self.nsensordata))
        d = self._scratch
        for i, s in enumerate(states):
            if not np.all(np.isfinite(s)):
                continue
            mujoco.mj_setState(self.model, d, s, FULLPHYSICS)
            d.ctrl[:] = 0.0
            mujoco.mj_forward(self.model, d)
            out[i] = d.sensordata
        return out

    def raw_rollout(self, states: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        """Benchmark baseline: one rollout call of ``ctrl.shape[1]`` physics steps from ``states``.

        ``ctrl`` is (n, nstep, nu). Returns the final states (n, nstate).
        """
        n, nstep = ctrl.shape[:2]
        traj = np.empty((n, nstep, self.nstate))
        sens = np.empty((n, nstep, self.nsensordata))
        self._pool.rollout(
            [self.model] * n,
            self._datas,
            np.ascontiguousarray(states),
            np.ascontiguousarray(ctrl),
            control_spec=CTRL_SPEC,
            skip_checks=True,
            nstep=nstep,
            state=traj,
            sensordata=sens,
        )
        return traj[:, -1].copy()
