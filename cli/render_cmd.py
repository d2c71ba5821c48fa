"""``contrack render RUN|TRAJ|CLIP --out video.mp4``: offscreen video of a rollout beside its reference.

The video settings are :class:`~contrack.export.render.RenderConfig`: ``--width``, ``--height``, ``--fps``,
and every field with ``--set PATH=VALUE`` (e.g. ``--set azimuth=120``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from contrack.core import config_tree
from contrack.core.argtypes import POSITIVE_FLOAT
from contrack.core.config_tree import Flag
from contrack.core.outputs import check_output
from contrack.core.rotations import xyzw_to_wxyz
from contrack.export.render import RenderConfig, render_rollout
from contrack.train.run_folder import CLIP_HELP

RENDER_FLAGS: dict[config_tree.Path, Flag] = {
    ("width",): Flag("width", "video width in pixels"),
    ("height",): Flag("height", "video height in pixels"),
    ("fps",): Flag("fps", "video frame rate (simulation frames are subsampled)", type=POSITIVE_FLOAT),
}
"""Named flags of :class:`~contrack.export.render.RenderConfig` fields (the rest: ``--set``)."""


def _render(args: argparse.Namespace) -> int:
    from contrack.export.sources import recorded_rollout

    check_output(args.out, [args.source])
    rollout = recorded_rollout(Path(args.source), args.checkpoint, args.clip)
    env, rec, label = rollout.env, rollout.recording, rollout.label
    check_output(args.out, [args.source, env.clip.source_path])  # a run's or a trajectory's clip, too
    ref = env.reference
    cfg = config_tree.replace(RenderConfig(), config_tree.given(args, RenderConfig, RENDER_FLAGS))
    info = render_rollout(
        env.model,
        rec.states,
        1.0 / env.config.sim.control_dt,
        [o.body_id for o in env.scene.objects],
        ref.obj_pos[rec.frames],
        xyzw_to_wxyz(ref.obj_quat[rec.frames]),
        args.out,
        cfg,
        palm_bodies=tuple(env.scene.ids.palm_body),
    )
    broke = (
        "stays within 0.10 m / 1.00 rad"
        if rec.broke_at is None
        else f"breaks 0.10 m / 1.00 rad at frame {rec.broke_at} of {env.num_frames - 1}"
    )
    print(
        f"wrote {info['path']}: {info['frames']} frames at {info['fps']:g} fps, {label}; the object {broke} "
        "(green ghost = reference object pose)"
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="offscreen mp4 of a rollout with the reference object pose as a ghost")
    p.add_argument(
        "source", help="run folder (its policy), trajectory file (replayed open loop) or clip file (reference replay)"
    )
    p.add_argument("--out", required=True, help="output video (.mp4)")
    p.add_argument(
        "--checkpoint", choices=("last", "best"), default="last", help="which checkpoint of a run folder (default last)"
    )
    p.add_argument("--clip", default=None, metavar="CLIP", help=CLIP_HELP)
    config_tree.add_arguments(p, RenderConfig, RENDER_FLAGS, set_help="e.g. --set azimuth=120")
    p.set_defaults(func=_render)
