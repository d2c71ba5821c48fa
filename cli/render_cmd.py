"""``contrack render RUN|TRAJ|CLIP --out video.mp4``: offscreen video of a rollout beside its reference."""

from __future__ import annotations

import argparse
from pathlib import Path

from contrack.core.argtypes import POSITIVE_FLOAT
from contrack.core.outputs import check_output
from contrack.core.rotations import xyzw_to_wxyz
from contrack.export.render import RenderConfig, render_rollout
from contrack.train.run_folder import CLIP_HELP


def _render(args: argparse.Namespace) -> int:
    from contrack.export.sources import recorded_rollout

    check_output(args.out, [args.source])
    rollout = recorded_rollout(Path(args.source), args.checkpoint, args.clip)
    env, rec, label = rollout.env, rollout.recording, rollout.label
    check_output(args.out, [args.source, env.clip.source_path])  # a run's or a trajectory's clip, too
    ref = env.reference
    cfg = RenderConfig(width=args.width, height=args.height, fps=args.fps)
    info = render_rollout(
        env.model, rec.states, 1.0 / env.config.sim.control_dt, [o.body_id for o in env.scene.objects],
        ref.obj_pos[rec.frames], xyzw_to_wxyz(ref.obj_quat[rec.frames]), args.out, cfg,
        palm_bodies=tuple(env.scene.ids.palm_body),
    )  # fmt: skip
    broke = "stays within 0.10 m / 1.00 rad" if rec.broke_at is None else f"breaks 0.10 m / 1.00 rad at frame {rec.broke_at} of {env.num_frames - 1}"
    print(f"wrote {info['path']}: {info['frames']} frames at {info['fps']:g} fps, {label}; the object {broke} "
          "(green ghost = reference object pose)")  # fmt: skip
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="offscreen mp4 of a rollout with the reference object pose as a ghost")
    p.add_argument("source", help="run folder (its policy), trajectory file (replayed open loop) or clip file (reference replay)")
    p.add_argument("--out", required=True, help="output video (.mp4)")
    p.add_argument("--width", type=int, default=RenderConfig.width)
    p.add_argument("--height", type=int, default=RenderConfig.height)
    p.add_argument("--checkpoint", choices=("last", "best"), default="last", help="which checkpoint of a run folder (default last)")
    p.add_argument("--clip", default=None, metavar="CLIP", help=CLIP_HELP)
    p.add_argument("--fps", type=POSITIVE_FLOAT, default=RenderConfig.fps, help="video frame rate (simulation frames are subsampled)")
    p.set_defaults(func=_render)
