"""Actor and critic observations, exactly the release's terms (docs/simulation.md#observations).

Both groups hold the same vector (the release's actor sees everything the critic sees), in this order,
for H hands, O objects, L = 10 link groups and K = 5 future frames:

1. ``all_qpos``: joint positions (19 H, file hand order), then per object position (3, world) and
   quaternion **w x y z** (4): 19 H + 7 O;
2. ``all_qvel``: joint velocities (19 H), then per object linear and angular velocity (3 + 3, world):
   19 H + 6 O;
3. ``xhand_contact``: simulated contact flags ordered hand -> object -> link: L H O;
4. ``ref_all_qpos``: the reference [joints, per object position + wxyz quaternion] at frames
   ``idx .. idx + K`` (clamped to T - 1), time-major: (K + 1)(19 H + 7 O);
5. ``ref_xhand_contact``: reference flags at ``idx``, hand -> object -> link: L H O;
6. ``phase``: ``idx / (T - 1)``.

Parts 4-6 depend only on the frame index, so they are precomputed per frame (:attr:`ObservationBuilder.
ref_block`) and gathered with one indexing operation. Bimanual, one object: 45 + 44 + 20 + 270 + 20 + 1 =
400 values.
"""

from __future__ import annotations

import numpy as np

from contrack.sim.reference import Reference

_WXYZ = np.array([3, 0, 1, 2])


def observation_slices(num_hands: int, num_objects: int, num_links: int, num_future: int) -> dict[str, slice]:
    """Name -> slice of each part of the observation vector."""
    d_j, o = 19 * num_hands, num_objects
    sizes = {
        "all_qpos": d_j + 7 * o,
        "all_qvel": d_j + 6 * o,
        "xhand_contact": num_links * num_hands * o,
        "ref_all_qpos": (num_future + 1) * (d_j + 7 * o),
        "ref_xhand_contact": num_links * num_hands * o,
        "phase": 1,
    }
    out, start = {}, 0
    for name, size in sizes.items():
        out[name] = slice(start, start + size)
        start += size
    return out


class ObservationBuilder:
    """Builds (N, dim) float32 observations; see the module docstring for the layout."""

    def __init__(self, ref: Reference, num_future: int = 5):
        t, h, o = ref.num_frames, ref.num_hands, ref.num_objects
        self.num_hands, self.num_objects, self.num_links = h, o, len(ref.link_names)
        self.slices = observation_slices(h, o, self.num_links, num_future)
        self.dim = self.slices["phase"].stop
        pose = np.concatenate(
            [ref.qpos.reshape(t, -1), np.concatenate([ref.obj_pos, ref.obj_quat[..., _WXYZ]], axis=2).reshape(t, -1)],
            axis=1,
        )
        frames = np.minimum(np.arange(t)[:, None] + np.arange(num_future + 1)[None, :], t - 1)
        ref_contact = ref.contact.transpose(0, 2, 1, 3).reshape(t, -1).astype(np.float64)
        phase = np.arange(t, dtype=np.float64) / max(t - 1, 1)
        self.ref_block = np.concatenate([pose[frames].reshape(t, -1), ref_contact, phase[:, None]], axis=1).astype(
            np.float32
        )
        self._ref_start = self.slices["ref_all_qpos"].start
        s = self.slices
        d_j = 19 * h
        self._q = slice(s["all_qpos"].start, s["all_qpos"].start + d_j)
        self._pose = slice(self._q.stop, s["all_qpos"].stop)
        self._qd = slice(s["all_qvel"].start, s["all_qvel"].start + d_j)
        self._vel = slice(self._qd.stop, s["all_qvel"].stop)
        self._contact = s["xhand_contact"]

    def build(
        self,
        frame: np.ndarray,
        q: np.ndarray,
        qd: np.ndarray,
        obj_pos: np.ndarray,
        obj_quat: np.ndarray,
        obj_linvel: np.ndarray,
        obj_angvel: np.ndarray,
        c_sim: np.ndarray,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Observations for envs at reference ``frame`` (N,) (already clamped to T - 1).

        Joints (N, H, 19), objects (N, O, ...) with xyzw quaternions, contacts (N, O, H, L) bool.
        """
        n = len(frame)
        if out is None:
            out = np.empty((n, self.dim), dtype=np.float32)
        out[:, self._q] = q.reshape(n, -1)
        pose = out[:, self._pose].reshape(n, self.num_objects, 7)
        pose[..., :3] = obj_pos
        pose[..., 3:] = obj_quat[..., _WXYZ]
        out[:, self._pose] = pose.reshape(n, -1)
        out[:, self._qd] = qd.reshape(n, -1)
        vel = np.concatenate([obj_linvel, obj_angvel], axis=2)
        out[:, self._vel] = vel.reshape(n, -1)
        out[:, self._contact] = c_sim.transpose(0, 2, 1, 3).reshape(n, -1)
        out[:, self._ref_start :] = self.ref_block[frame]
        return out


class ActorCorruption:
    """Observation delay and noise on the actor's pose / velocity parts, and the compact actor layout.

    Keeps a ring buffer of the last ``max_delay + 1`` clean ``[z; v]`` vectors per env (refilled with the
    current one at a reset); the actor sees ``[z; v]`` from ``d`` steps ago (``d`` drawn per env at each
    reset) plus Gaussian noise. With ``compact`` the actor observation is only that vector.
    """

    def __init__(self, num_envs: int, zv_slices: tuple[slice, slice], config, rng: np.random.Generator):
        self.z, self.v = zv_slices
        self.dim_zv = self.v.stop
        self.compact = config.actor == "compact"
        if config.actor not in ("full", "compact"):
            raise ValueError(f"ObsConfig.actor {config.actor!r} (expected 'full' or 'compact')")
        lo, hi = (int(x) for x in config.delay_steps)
        if lo < 0 or hi < lo:
            raise ValueError(f"ObsConfig.delay_steps {config.delay_steps} (expected 0 <= lo <= hi)")
        self.lo, self.hi = lo, hi
        self.noise_q, self.noise_v = float(config.qpos_noise_std), float(config.qvel_noise_std)
        self.active = self.compact or hi > 0 or self.noise_q > 0 or self.noise_v > 0
        self.rng = rng
        self.length = hi + 1
        self.hist = np.zeros((num_envs, self.length, self.dim_zv), dtype=np.float32)
        self.ptr = 0
        self.delay = np.zeros(num_envs, dtype=np.int64)

    def reset(self, env_ids: np.ndarray, critic_obs: np.ndarray) -> None:
        if not self.active:
            return
        self.hist[env_ids] = critic_obs[:, None, : self.dim_zv]
        self.delay[env_ids] = self.rng.integers(self.lo, self.hi + 1, size=len(env_ids))

    def push(self, env_ids: np.ndarray | slice, critic_obs: np.ndarray) -> None:
        """Record this step's clean vectors (call once per step for the stepped envs, before ``actor``)."""
        if not self.active:
            return
        # one clock for all envs; rows that did not step (ended, awaiting a reset) are refilled at their reset
        self.ptr = (self.ptr + 1) % self.length
        self.hist[env_ids, self.ptr] = critic_obs[:, : self.dim_zv]

    def actor(self, env_ids: np.ndarray | slice, critic_obs: np.ndarray) -> np.ndarray:
        """The actor observation for ``env_ids`` given their clean critic observations."""
        if not self.active:
            return critic_obs
        rows = np.arange(len(self.hist))[env_ids]
        zv = self.hist[rows, (self.ptr - self.delay[rows]) % self.length].copy()
        if self.noise_q > 0:
            zv[:, self.z] += self.rng.normal(0.0, self.noise_q, size=(len(rows), self.z.stop - self.z.start))
        if self.noise_v > 0:
            zv[:, self.v] += self.rng.normal(0.0, self.noise_v, size=(len(rows), self.v.stop - self.v.start))
        if self.compact:
            return zv
        out = critic_obs.copy()
        out[:, : self.dim_zv] = zv
        return out
