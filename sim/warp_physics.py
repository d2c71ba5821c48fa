"""MuJoCo Warp physics behind the seam: one Warp ``Data`` with ``nworld = envs``, on a GPU or Warp's CPU device.

:class:`WarpBackend` implements :class:`contrack.sim.physics.PhysicsBackend` (docs/warp_physics.md) with the
semantics of the C backend, so the env above it is the same:

* **States** are MuJoCo's ``mjSTATE_FULLPHYSICS`` vectors (``mjw.get_state`` / ``mjw.set_state``, the layout
  of ``mj_getState``), stored in float32 (Warp's precision): a state set and captured comes back as the
  float32 value of what was set. :meth:`~WarpBackend.set_states` writes only the given worlds (an
  ``active`` mask).
* **Warm start**: like ``mujoco.rollout`` without a warm start, every env step starts from a zero solver
  warm start (``qacc_warmstart``), so the stored state alone determines the next step and a captured state
  restored later reproduces the same trajectory exactly.
* **A step** holds ``ctrl`` (and ``xfrc_applied``, zero when no wrench is given) for ``substeps`` physics
  steps of every world. Worlds not in ``env_ids`` are stepped too (one launch for all) and then restored,
  so they end where they were.
* **Outputs** (:class:`~contrack.sim.physics.StepOutput`) are host numpy arrays: the step's states,
  pre-step states, sensor values and divergence flags are packed on the device and copied to the host in
  one transfer per env step, where the env scores them with the C path's code
  (docs/warp_physics.md#what-differs).
* **Per-env physics parameters** (:meth:`~WarpBackend.set_model_params`: object mass, friction, actuator
  kp / kd scales) go into Warp's per-world model fields: each affected field becomes an ``(nworld, ...)``
  array holding, per world, the values of the C backend's scaled model copy
  (:func:`~contrack.sim.physics.scaled_model`, mass-dependent constants recomputed by ``mj_setConst``),
  so both backends simulate the same models. All-nominal scales put back the shared one-world arrays.
* **Divergence**: Warp keeps stepping a world that blew up; a world is ``diverged`` when a step set one of
  its overflow bits other than the solver's iteration limits (:data:`DIVERGENCE_BITS`: full contact or
  constraint buffers, bad ``qacc``) or its state is not finite. The overflow bits are cleared every step.
* **Graphs**: with ``WarpConfig.graph`` the env step (its sub-steps, the state reads, the warm-start and
  overflow resets) is captured once and replayed (a CUDA graph on a GPU; Warp also captures on its CPU
  device). Inputs are copied into the captured arrays, never replaced.

Warp is imported when a backend is built (the ``gpu`` extra, ``pip install -e '.[gpu]'``); without it the
backend refuses in one line. Kernels compile on first use into Warp's kernel cache
(:func:`configure_warp`).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

import mujoco
import numpy as np

from contrack.core.errors import UserError
from contrack.sim.config import WarpConfig
from contrack.sim.physics import FULLPHYSICS, ModelParams, StepOutput, checked_params, scaled_model

DIVERGENCE_BITS = (
    "NEFC",
    "NJMAX_NNZ",
    "BROADPHASE",
    "NARROWPHASE",
    "CCD",
    "NVMAX",
    "EPA_HORIZON",
    "BADQACC",
)
"""The ``mjw.OverflowType`` bits that make a world diverged (not ``ITERATIONS`` / ``LS_ITERATIONS``, which C
MuJoCo does not warn about either, nor ``CONTACT_MATCH``: a contact sensor ignoring matches beyond its 64)."""

SENSOR_WORLDS = 16
"""Worlds of the second Data that evaluates :meth:`WarpBackend.sensors_at` (resets: a few states at a time)."""

PARAM_FIELDS = (
    "body_mass",
    "body_inertia",
    "geom_friction",
    "actuator_gainprm",
    "actuator_biasprm",
    "body_subtreemass",
    "body_invweight0",
    "dof_invweight0",
    "tendon_invweight0",
    "actuator_acc0",
)
"""Model fields that per-env parameters change: the ones :func:`~contrack.sim.physics.scaled_model` scales and
the mass-dependent constants its ``mj_setConst`` recomputes (all per-world fields of mujoco_warp's model)."""


def import_warp() -> tuple[Any, Any]:
    """``(warp, mujoco_warp)``, configured (:func:`configure_warp`); a :class:`UserError` when not installed."""
    try:
        import mujoco_warp as mjw
        import warp as wp
    except ImportError as exc:
        raise UserError(
            f"env.sim.physics=warp: MuJoCo Warp is not installed ({exc}); install the gpu extra: "
            "pip install -e '.[gpu]'"
        ) from None
    configure_warp(wp)
    return wp, mjw


def warp_cache_dir() -> str | None:
    """Warp's kernel cache folder: ``$WARP_CACHE_PATH`` (Warp's own variable), else ``$CONTRACK_CACHE/warp``,
    else None (Warp's default, ``~/.cache/warp/<version>``)."""
    if "WARP_CACHE_PATH" in os.environ:
        return os.environ["WARP_CACHE_PATH"]
    root = os.environ.get("CONTRACK_CACHE")
    return os.path.join(root, "warp") if root else None


def configure_warp(wp: Any) -> None:
    """Quiet logging and the kernel cache folder, before Warp initialises (later calls change nothing)."""
    if getattr(wp, "_contrack_configured", False):
        return
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING  # no "Module ... load" line per kernel
    cache = warp_cache_dir()
    if cache is not None and wp.config.kernel_cache_dir is None:
        wp.config.kernel_cache_dir = cache
    wp.init()
    wp._contrack_configured = True


def resolve_device(wp: Any, name: str) -> str:
    """The Warp device of ``WarpConfig.device``: ``auto`` is ``cuda:0`` when Warp sees a GPU, else ``cpu``;
    a CUDA device that is not there is a :class:`UserError`."""
    if name == "auto":
        return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
    if name.startswith("cuda"):
        index = int(name.split(":")[1]) if ":" in name else 0
        if index >= wp.get_cuda_device_count():
            raise UserError(
                f"env.sim.warp.device={name}: Warp sees {wp.get_cuda_device_count()} CUDA device(s) "
                "(expected cpu, auto or an existing cuda:N)"
            )
        return f"cuda:{index}"
    return name


class WarpBackend:
    """MuJoCo Warp with ``nworld = num_envs`` (see the module docstring)."""

    supports_xfrc = True
    nthread = 1  # one launch per step; the device parallelises over worlds

    def __init__(
        self,
        model: mujoco.MjModel,
        num_envs: int,
        substeps: int = 2,
        config: WarpConfig | None = None,
        object_bodies: np.ndarray | None = None,
    ):
        wp, mjw = import_warp()
        import torch

        self._wp, self._mjw, self._torch = wp, mjw, torch
        cfg = config or WarpConfig()
        self.config = cfg
        self.model = model
        self.object_bodies = np.zeros(0, dtype=np.int64) if object_bodies is None else np.asarray(object_bodies)
        self.num_envs = n = int(num_envs)
        self.substeps = int(substeps)
        if self.substeps < 1 or n < 1:
            raise ValueError("substeps and num_envs must be >= 1")
        self.nstate = mujoco.mj_stateSize(model, FULLPHYSICS)
        self.nsensordata = int(model.nsensordata)
        self.nu = int(model.nu)
        self.nbody = int(model.nbody)
        self.device = resolve_device(wp, cfg.device)
        self.torch_device = torch.device(wp.device_to_torch(self.device))
        self._divergence_mask = 0
        for bit in DIVERGENCE_BITS:
            self._divergence_mask |= int(getattr(mjw.OverflowType, bit))
        with wp.ScopedDevice(self.device):
            self._m = mjw.put_model(model)
            self._m.opt.warn_overflow = 0  # overflow is read from d.overflow, not printed
            self._d = self._make_data(n)
            self._cur = wp.zeros((n, self.nstate), dtype=float)  # the state after the last step / set
            self._prev = wp.zeros((n, self.nstate), dtype=float)  # the state before the last sub-step
            self._stage = wp.zeros((n, self.nstate), dtype=float)  # states to set
            self._mask = wp.zeros(n, dtype=bool)
        self._scratch: Any = None  # a smaller Data for sensors_at, made on first use
        self._params = np.ones((n, len(ModelParams.FIELDS)))
        self._shared = {f: getattr(self._m, f) for f in PARAM_FIELDS}  # the one-world arrays of put_model
        self._copies: dict[tuple[float, ...], mujoco.MjModel] = {}
        t = wp.to_torch
        self.t_cur, self.t_prev, self.t_stage, self.t_mask = t(self._cur), t(self._prev), t(self._stage), t(self._mask)
        self.t_ctrl = t(self._d.ctrl)
        self.t_xfrc = t(self._d.xfrc_applied).view(n, self.nbody * 6)
        self.t_sens = t(self._d.sensordata)
        self.t_overflow = t(self._d.overflow)
        self._keep = torch.empty_like(self.t_cur)
        self._xfrc_set = False
        self._stream: Any = None
        self._torch_stream: Any = None
        if self.torch_device.type == "cuda":
            self._torch_stream = torch.cuda.Stream(device=self.torch_device)
            self._stream = wp.stream_from_torch(self._torch_stream)
        self._graph: Any = None
        data = mujoco.MjData(model)
        state0 = np.empty(self.nstate)
        mujoco.mj_getState(model, data, state0, FULLPHYSICS)
        self.states = np.empty((n, self.nstate))
        """(N, nstate) float64 host copy of the device states (the float32 values, exactly)."""
        self.set_states(np.arange(n), np.tile(state0, (n, 1)))

    def _make_data(self, nworld: int) -> Any:
        cfg = self.config
        return self._mjw.make_data(
            self.model, nworld=nworld, nconmax=cfg.nconmax, njmax=cfg.njmax, naconmax=cfg.nconmax * nworld
        )

    # ---- device plumbing ----------------------------------------------------------------------------
    @contextlib.contextmanager
    def _on_device(self) -> Iterator[None]:
        """Warp calls on the backend's device; on a GPU on its own stream, ordered after torch's current
        stream and before whatever torch does next."""
        wp = self._wp
        if self._stream is None:
            with wp.ScopedDevice(self.device):
                yield
            return
        torch = self._torch
        current = torch.cuda.current_stream(self.torch_device)
        self._torch_stream.wait_stream(current)
        with wp.ScopedDevice(self.device), wp.ScopedStream(self._stream):
            yield
        current.wait_stream(self._torch_stream)

    def _tensor(self, x: Any, dtype: Any = None) -> Any:
        """``x`` (numpy) as a tensor on the backend's device (float32 unless ``dtype``)."""
        torch = self._torch
        return torch.as_tensor(np.asarray(x), dtype=dtype or torch.float32, device=self.torch_device)

    def _physics(self) -> None:
        """One env step of every world: zero warm start and overflow, the sub-steps, the state reads."""
        wp, mjw, m, d = self._wp, self._mjw, self._m, self._d
        d.qacc_warmstart.zero_()
        d.overflow.zero_()
        for _ in range(self.substeps - 1):
            mjw.step(m, d)
        if self.substeps > 1:
            mjw.get_state(m, d, self._prev, FULLPHYSICS)
        else:
            wp.copy(self._prev, self._cur)
        mjw.step(m, d)
        mjw.get_state(m, d, self._cur, FULLPHYSICS)

    def _launch(self) -> None:
        if not self.config.graph:
            self._physics()
            return
        if self._graph is not None:
            self._wp.capture_launch(self._graph, stream=self._stream)
            return
        # first step: run directly (compiles and loads every kernel: no module load inside a capture), then
        # capture; whether or not the capture also executed the step, the worlds are put back to this
        # step's result, so the first step counts once
        self._physics()
        self._sync()  # torch below reads what Warp wrote on its own stream (a GPU; nothing on the CPU)
        saved = [x.clone() for x in (self.t_cur, self.t_prev, self.t_sens)]
        self._sync()
        with self._wp.ScopedCapture(device=self.device, stream=self._stream) as capture:
            self._physics()
        self._graph = capture.graph
        self._sync()
        for dst, src in zip((self.t_cur, self.t_prev, self.t_sens), saved):
            dst.copy_(src)
        self.t_mask.fill_(True)
        self._sync()
        self._mjw.set_state(self._m, self._d, self._cur, FULLPHYSICS, self._mask)

    def _sync(self) -> None:
        """On a GPU: wait for Warp's stream and torch's (used once, around the graph capture)."""
        if self._stream is not None:
            self._wp.synchronize_stream(self._stream)
            self._torch.cuda.synchronize(self.torch_device)

    # ---- the PhysicsBackend interface --------------------------------------------------------------
    def set_states(self, env_ids: np.ndarray, states: np.ndarray) -> None:
        ids_np = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        if ids_np.size == 0:
            return
        torch = self._torch
        ids = self._tensor(ids_np, torch.int64)
        self.t_stage[ids] = self._tensor(np.asarray(states, dtype=np.float64).reshape(ids_np.size, self.nstate))
        self.t_mask.zero_()
        self.t_mask[ids] = True
        with self._on_device():
            self._mjw.set_state(self._m, self._d, self._stage, FULLPHYSICS, self._mask)
        self.t_cur[ids] = self.t_stage[ids]
        self.states[ids_np] = self.t_stage[ids].cpu().numpy()

    @property
    def model_params(self) -> ModelParams:
        return ModelParams(*self._params.T.copy())

    def set_model_params(self, env_ids: np.ndarray, params: ModelParams) -> None:
        ids, table = checked_params(env_ids, params, self.object_bodies)
        self._params[ids] = table
        keys = [tuple(float(x) for x in row) for row in self._params]
        used = set(keys)
        nominal = tuple(1.0 for _ in ModelParams.FIELDS)
        self._copies = {k: m for k, m in self._copies.items() if k in used}  # drop unused copies
        for key in used - {nominal} - set(self._copies):
            self._copies[key] = scaled_model(self.model, self.object_bodies, np.array(key))
        models = None if used == {nominal} else [self._copies.get(k, self.model) for k in keys]
        with self._on_device():
            for name in PARAM_FIELDS:
                shared = self._shared[name]
                if models is None:  # every world nominal: the shared one-world arrays again
                    value = shared
                else:
                    rows = np.stack([np.asarray(getattr(m, name), dtype=np.float32) for m in models])
                    value = self._wp.array(rows, dtype=shared.dtype, device=self.device)
                    value._is_batched = True  # mujoco_warp's mark for a per-world field
                setattr(self._m, name, value)
        self._graph = None  # a captured graph holds the replaced arrays: capture again on the next step

    @property
    def num_model_copies(self) -> int:
        """Modified model copies held (one per distinct non-nominal parameter set in use)."""
        return len(self._copies)

    def step(self, ctrl: np.ndarray, env_ids: np.ndarray | None = None, xfrc: np.ndarray | None = None) -> StepOutput:
        torch = self._torch
        ids_np = None if env_ids is None else np.asarray(env_ids, dtype=np.int64).reshape(-1)
        n = self.num_envs if ids_np is None else ids_np.size
        if n == 0:
            empty = np.empty((0, self.nstate))
            return StepOutput(empty, empty, np.empty((0, self.nsensordata)), np.zeros(0, bool))
        ids = None if ids_np is None else self._tensor(ids_np, torch.int64)
        rows = slice(None) if ids is None else ids
        self.t_ctrl[rows] = self._tensor(np.asarray(ctrl, dtype=np.float64).reshape(n, self.nu))
        if xfrc is not None:
            self.t_xfrc[rows] = self._tensor(np.asarray(xfrc, dtype=np.float64).reshape(n, -1))
            self._xfrc_set = True
        elif self._xfrc_set:
            self.t_xfrc.zero_()
            self._xfrc_set = False
        if ids is not None:
            self._keep.copy_(self.t_cur)
        with self._on_device():
            self._launch()
        if ids is not None:  # restore the worlds that were not to step
            self.t_mask.fill_(True)
            self.t_mask[ids] = False
            frozen = self.t_mask
            self.t_cur[frozen] = self._keep[frozen]
            if xfrc is not None:
                self.t_xfrc[frozen] = 0.0  # their wrench rows were never set; keep the zero invariant
            with self._on_device():
                self._mjw.set_state(self._m, self._d, self._cur, FULLPHYSICS, self._mask)
        bad = ((self.t_overflow & self._divergence_mask) != 0).to(torch.float32)
        packed = torch.cat((self.t_cur, self.t_prev, self.t_sens, bad[:, None]), dim=1)
        if ids is not None:
            packed = packed[ids]
        host = packed.cpu().numpy().astype(np.float64)  # the one device -> host transfer of the step
        s = self.nstate
        states, prev, sens = host[:, :s], host[:, s : 2 * s], host[:, 2 * s : -1]
        if ids_np is None:
            self.states[:] = states
        else:
            self.states[ids_np] = states
        diverged = host[:, -1] != 0.0
        if not np.isfinite(states).all():  # rare: find the rows
            diverged |= ~np.isfinite(states).all(axis=1)
        return StepOutput(states, prev, sens, diverged)

    def sensors_at(self, states: np.ndarray) -> np.ndarray:
        """Sensor values at ``states`` (``mjw.forward`` with zero controls on a second Data of at most
        :data:`SENSOR_WORLDS` worlds, in chunks; zeros for non-finite states, as the C backend)."""
        states = np.asarray(states, dtype=np.float64).reshape(-1, self.nstate)
        out = np.zeros((len(states), self.nsensordata))
        ok = np.flatnonzero(np.isfinite(states).all(axis=1))
        if ok.size == 0:
            return out
        wp, mjw = self._wp, self._mjw
        if self._scratch is None:
            k = min(self.num_envs, SENSOR_WORLDS)
            with wp.ScopedDevice(self.device):
                self._scratch = (self._make_data(k), wp.zeros((k, self.nstate), dtype=float), wp.ones(k, dtype=bool))
        data, stage, active = self._scratch
        k = stage.shape[0]
        t_stage, t_sens = wp.to_torch(stage), wp.to_torch(data.sensordata)
        for start in range(0, ok.size, k):
            chunk = ok[start : start + k]
            t_stage[: chunk.size] = self._tensor(states[chunk])
            t_stage[chunk.size :] = t_stage[0]  # valid states in the unused worlds
            with self._on_device():
                mjw.set_state(self._m, data, stage, FULLPHYSICS, active)
                data.ctrl.zero_()
                mjw.forward(self._m, data)
            out[chunk] = t_sens[: chunk.size].cpu().numpy()
        return out

    def raw_steps(self, states: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        """Benchmark baseline: from ``states`` (N, nstate), ``ctrl.shape[1]`` env steps of every world, each
        holding ``ctrl[:, k]`` (N, nu) for ``substeps`` physics steps, with no host transfer but the final
        states (N, nstate) returned. The backend's own states become the final ones."""
        self.set_states(np.arange(self.num_envs), states)
        if self._xfrc_set:
            self.t_xfrc.zero_()
            self._xfrc_set = False
        controls = self._tensor(np.asarray(ctrl, dtype=np.float64))
        for k in range(controls.shape[1]):
            self.t_ctrl.copy_(controls[:, k])
            with self._on_device():
                self._launch()
        self.states[:] = self.t_cur.cpu().numpy()
        return self.states.copy()

    def close(self) -> None:
        self._graph = None
        self._scratch = None
