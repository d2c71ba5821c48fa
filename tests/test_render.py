"""`contrack render`: a headless mp4 with the expected frame count and non-blank frames."""

from __future__ import annotations

import cv2
import numpy as np

from contrack.cli.main import main
from contrack.datasets.clip import write_clip
from contrack.datasets.toy import make_toy_clip
from contrack.evaluation.episodes import run_episodes
from contrack.export.render import RenderConfig, render_rollout
from contrack.sim.config import EnvConfig
from contrack.sim.env import TrackingEnv


def _frames(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    return frames


def test_render_frame_count_and_content(tmp_path):
    from contrack.core.rotations import xyzw_to_wxyz

    clip = make_toy_clip(seconds=1.0, fps=30.0)
    env = TrackingEnv(clip, EnvConfig(num_envs=1))
    rec = run_episodes(env, lambda obs: np.zeros((1, env.action_dim), np.float32), trace=True).recording()
    states, frames, targets = rec.states, rec.frames, rec.q_target
    assert len(states) == len(frames) == len(targets) and frames[0] == 0
    ref = env.reference
    info = render_rollout(
        env.model,
        states,
        60.0,
        [o.body_id for o in env.scene.objects],
        ref.obj_pos[frames],
        xyzw_to_wxyz(ref.obj_quat[frames]),
        tmp_path / "v.mp4",
        RenderConfig(width=160, height=120, fps=30.0),
    )
    video = _frames(tmp_path / "v.mp4")
    assert info["frames"] == len(video) == len(range(0, len(states), 2))
    assert video[0].shape == (120, 160, 3)
    assert all(f.std() > 5.0 for f in video)  # not blank
    assert np.abs(video[0].astype(float) - video[-1].astype(float)).mean() > 0.5  # the arm moved


def test_render_cli(tmp_path, capsys):
    clip = write_clip(make_toy_clip(seconds=1.0), tmp_path / "toy.h5")
    assert main(["render", str(clip), "--out", str(tmp_path / "toy.mp4"), "--width", "128", "--height", "96"]) == 0
    assert "wrote" in capsys.readouterr().out and len(_frames(tmp_path / "toy.mp4")) > 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["toy.h5", "toy.mp4"]  # atomic: no temporary left
