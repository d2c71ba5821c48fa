"""``contrack render SOURCE --out video.mp4``: offscreen video of a rollout beside its reference."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from contrack.export.render import RenderConfig, record_rollout, render_rollout


def rollout_for(source: Path):
    """(env, policy_fn, label) for a clip (reference replay, zero residual)."""
    from contrack.core.errors import field_error
    from contrack.sim.config import EnvConfig
    from contrack.sim.env import TrackingEnv

    if source.is_dir() or not source.exists():
        raise field_error(source, "<file>", "not a clip file", "a clip file (.h5)")
    env = TrackingEnv(source, EnvConfig(num_envs=1))
    return env, (lambda obs: np.zeros((env.num_envs, env.action_dim), dtype=np.float32)), "reference replay"


def _render(args: argparse.Namespace) -> int:
    from contrack.core.rotations import xyzw_to_wxyz

    env, policy, label = rollout_for(Path(args.source))
    states, frames, _ = record_rollout(env, policy)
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
    p.add_argument("source", help="clip file (reference replay in simulation)")
    p.add_argument("--out", required=True, help="output video (.mp4)")
    p.add_argument("--width", type=int, default=RenderConfig.width)
    p.add_argument("--height", type=int, default=RenderConfig.height)
    p.add_argument("--fps", type=float, default=RenderConfig.fps, help="video frame rate (simulation frames are subsampled)")
    p.set_defaults(func=_render)
