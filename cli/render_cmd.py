"""``contrack render SOURCE --out video.mp4``: offscreen video of a rollout beside its reference."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from contrack.evaluation.recording import record_rollout
from contrack.export.render import RenderConfig, render_rollout


def rollout_for(source: Path):
    """(env, states, frames, label): a run's policy rollout, or a clip's reference replay (zero residual)."""
    from contrack.core.errors import field_error
    from contrack.sim.config import EnvConfig
    from contrack.sim.env import TrackingEnv

    if source.is_dir():
        from contrack.train.rollout import policy_rollout

        r = policy_rollout(source)
        return r.env, r.states, r.frames, f"policy of {source} ({r.method}, update {r.update})"
    if not source.is_file():
        raise field_error(source, "<file>", "does not exist", "a run folder or a clip file (.h5)")
    env = TrackingEnv(source, EnvConfig(num_envs=1))
    states, frames, _ = record_rollout(env, lambda obs: np.zeros((env.num_envs, env.action_dim), dtype=np.float32))
    return env, states, frames, "reference replay"


def _render(args: argparse.Namespace) -> int:
    from contrack.core.rotations import xyzw_to_wxyz

    env, states, frames, label = rollout_for(Path(args.source))
    ref = env.reference
    cfg = RenderConfig(width=args.width, height=args.height, fps=args.fps)
    info = render_rollout(
        env.model, states, 1.0 / env.config.sim.control_dt, [o.body_id for o in env.scene.objects],
        ref.obj_pos[frames], xyzw_to_wxyz(ref.obj_quat[frames]), args.out, cfg, palm_bodies=tuple(env.scene.ids.palm_body),
    )  # fmt: skip
    end = "the whole clip" if frames[-1] >= env.num_frames - 1 else f"until the object broke the thresholds at frame {frames[-1]} of {env.num_frames - 1}"
    print(f"wrote {info['path']}: {info['frames']} frames at {info['fps']:g} fps, {label} {end} (green ghost = reference object pose)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="offscreen mp4 of a rollout with the reference object pose as a ghost")
    p.add_argument("source", help="run folder (the trained policy) or clip file (reference replay in simulation)")
    p.add_argument("--out", required=True, help="output video (.mp4)")
    p.add_argument("--width", type=int, default=RenderConfig.width)
    p.add_argument("--height", type=int, default=RenderConfig.height)
    p.add_argument("--fps", type=float, default=RenderConfig.fps, help="video frame rate (simulation frames are subsampled)")
    p.set_defaults(func=_render)
