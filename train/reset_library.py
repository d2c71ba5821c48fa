"""The adaptive mid-trajectory reset library (paper Algorithm 2; docs/training.md#reset-library).

Per reference frame k (T frames at the action rate) the library keeps a physics state ``B[k]``, an EMA
of the continuation length ``l_bar[k]`` and a best length ``l_max[k]``.

* **Init**: ``B`` = the env's reference states (finite-difference velocities); ``l_bar = l_max = 0``.
* **Record** (:meth:`record`): after each env step, each env's post-step state is kept in its episode
  buffer at the frame the step was scored against (slot k = state after the step whose target was k).
* **Episode end** (:meth:`end_episodes`, one call per env step with ended episodes = one "reset call"):
  for each completed episode from ``s`` to ``e`` and each visited ``k`` in ``[s, e]``: ``l = e - k + 1``;
  1. EMA once per call and frame, with the mean over the call's episodes that visited k:
     ``l_bar[k] <- (1 - 0.05) l_bar[k] + 0.05 mean(l)``;
  2. ``l_max <- 0.99999 l_max`` for every frame;
  3. for ``k != 0`` where the call's largest ``l`` beats ``l_max[k]``: ``B[k] <-`` that episode's state,
     ``l_max[k] <- l``. Frame 0 is never overwritten; non-finite states are never stored.
* **Sampling** (:meth:`sample`): ``u_k = l_bar[k] / (T - k)`` for ``k = 0..T-2``; start ~ softmax(-u / tau);
  with probability 0.5 per env instead one of the ``min(64, T-1)`` largest forward differences
  ``g_k = u_{k+1} - u_k`` (``g_{T-2} = 0``; frame 0 replaces the last of them if absent; ties go to the
  lower frame), moved 100 frames earlier and clamped at 0.
* Ablations: ``start`` (always frame 0, reference state) and ``uniform`` (uniform over 0..T-2, reference
  state); the statistics are still maintained (for logs and plots).
"""

from __future__ import annotations

import numpy as np

from contrack.train.config import ResetConfig


class ResetLibrary:
    """See the module docstring.

    Args:
        reference_states: (T, D) the env's :meth:`reference_states`.
        num_envs: size of the per-env episode buffers.
        cfg: the reset settings.
        rng: the generator of all sampling (saved in checkpoints).
    """

    def __init__(self, reference_states: np.ndarray, num_envs: int, cfg: ResetConfig, rng: np.random.Generator):
        ref = np.asarray(reference_states)
        if ref.ndim != 2 or ref.shape[0] < 2:
            raise ValueError(f"reference_states: shape {ref.shape} (expected (T >= 2, state_dim))")
        self.cfg = cfg
        self.rng = rng
        self.num_frames, self.state_dim = ref.shape
        self.reference = ref.copy()
        self.states = ref.copy()
        self.ema_len = np.zeros(self.num_frames)
        self.best_len = np.zeros(self.num_frames)
        self.episode_states = np.zeros((num_envs, self.num_frames, self.state_dim), dtype=ref.dtype)
        self.episode_start = np.zeros(num_envs, dtype=np.int64)
        self.reset_calls = 0

    # ---- statistics ----
    def survival_ratio(self) -> np.ndarray:
        """``u_k = l_bar[k] / (T - k)`` for k = 0..T-2."""
        t = self.num_frames
        return self.ema_len[: t - 1] / (t - np.arange(t - 1))

    def sampling_probs(self) -> np.ndarray:
        """The soft branch's distribution over 0..T-2: softmax(-u / tau)."""
        z = -self.survival_ratio() / self.cfg.temperature
        z = np.exp(z - z.max())
        return z / z.sum()

    def boundary_candidates(self) -> np.ndarray:
        """The failure-boundary frames: the largest forward differences of u, frame 0 forced in."""
        u = self.survival_ratio()
        g = np.zeros_like(u)
        g[:-1] = u[1:] - u[:-1]
        k = min(self.cfg.boundary_topk, self.num_frames - 1)
        top = np.argsort(-g, kind="stable")[:k].copy()
        if 0 not in top:
            top[-1] = 0
        return top

    # ---- recording and updating ----
    def begin_episodes(self, env_ids: np.ndarray, start_frames: np.ndarray) -> None:
        """Note the start frames of episodes (re)started in ``env_ids``."""
        self.episode_start[np.asarray(env_ids)] = np.asarray(start_frames)

    def record(self, frames: np.ndarray, states: np.ndarray) -> None:
        """Keep each env's post-step ``states`` (N, D) at the ``frames`` (N,) the step was scored against."""
        self.episode_states[np.arange(len(frames)), np.asarray(frames)] = states

    def end_episodes(self, env_ids: np.ndarray, end_frames: np.ndarray) -> dict[str, float]:
        """One reset call: fold the completed episodes of ``env_ids`` (ended at ``end_frames``) into the library."""
        ids = np.asarray(env_ids, dtype=np.int64)
        ends = np.asarray(end_frames, dtype=np.int64)
        self.reset_calls += 1
        if ids.size == 0:
            self.best_len *= self.cfg.best_decay
            return {"overwritten": 0}
        starts = self.episode_start[ids]
        k = np.arange(self.num_frames)
        visited = (k[None, :] >= starts[:, None]) & (k[None, :] <= ends[:, None])  # (n, T)
        lengths = np.where(visited, ends[:, None] - k[None, :] + 1, 0).astype(np.float64)

        count = visited.sum(0)
        hit = count > 0
        mean_len = lengths.sum(0)[hit] / count[hit]
        self.ema_len[hit] = (1.0 - self.cfg.ema) * self.ema_len[hit] + self.cfg.ema * mean_len

        self.best_len *= self.cfg.best_decay

        states = self.episode_states[ids]  # (n, T, D)
        finite = np.isfinite(states).all(-1)
        cand = np.where(visited & finite, lengths, -np.inf)
        cand[:, 0] = -np.inf  # frame 0 stays the reference state
        best_env = cand.argmax(0)
        best_val = cand[best_env, k]
        sel = best_val > self.best_len
        frames = k[sel]
        self.states[frames] = states[best_env[sel], frames]
        self.best_len[frames] = best_val[sel]
        return {"overwritten": int(sel.sum())}

    # ---- sampling ----
    def sample(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(start_frames (n,), states (n, D))`` for n resets under the configured mode."""
        t = self.num_frames
        mode = self.cfg.reset_mode
        if mode == "start":
            frames = np.zeros(n, dtype=np.int64)
            return frames, self.reference[frames]
        if mode == "uniform":
            frames = self.rng.integers(0, t - 1, size=n)
            return frames, self.reference[frames]
        frames = self.rng.choice(t - 1, size=n, p=self.sampling_probs())
        boundary = self.rng.random(n) < self.cfg.boundary_prob
        cands = self.boundary_candidates()
        picks = cands[self.rng.integers(0, len(cands), size=n)]
        frames = np.where(boundary, np.maximum(picks - self.cfg.boundary_shift, 0), frames).astype(np.int64)
        return frames, self.states[frames]

    # ---- persistence ----
    def state_dict(self) -> dict:
        return {
            "states": self.states.copy(),
            "ema_len": self.ema_len.copy(),
            "best_len": self.best_len.copy(),
            "episode_states": self.episode_states.copy(),
            "episode_start": self.episode_start.copy(),
            "reset_calls": self.reset_calls,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        for key in ("states", "ema_len", "best_len", "episode_states", "episode_start"):
            value = np.asarray(state[key])
            if value.shape != getattr(self, key).shape:
                raise ValueError(f"reset library: {key} shape {value.shape} != {getattr(self, key).shape}")
            setattr(self, key, value.copy())
        self.reset_calls = int(state["reset_calls"])
        self.rng.bit_generator.state = state["rng"]
