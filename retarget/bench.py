"""``contrack bench retarget``: our per-frame IK against dex-retargeting on the same fingertip targets.

Workload (docs/retargeting.md#benchmark): one hand of a release clip (default the
right hand of GRAB ``s1_cubemedium_offhand_1``, 360 frames at 120 Hz), its five fingertips in the palm
frame from forward kinematics of the clip's own joint angles (exact, reachable targets), hand only with
the palm fixed. Both solvers start from their own neutral hand pose, not from the truth.

* **ours**: :class:`contrack.retarget.ik.MinkRetargeter` with ``hand_only=True`` (the arm frozen at
  :data:`contrack.retarget.ik.ARM_NEUTRAL`, the palm-frame targets carried by that palm pose), default
  :class:`contrack.retarget.config.RetargetConfig`.
* **peer**: dex-retargeting (PyPI ``dex_retargeting``), position retargeting on the release
  ``xhand_{side}.urdf`` with the anchor's config (``low_pass_alpha = 1``, the 12 hand joints, the five
  tip links), targets rotated into the URDF root ``base_link`` with the peer's own model; once at its
  defaults and once tightened (``normal_delta = 0``, ``ftol_abs`` lowered a decade at a time from 1e-9)
  until its median tip error is no larger than ours. Errors are measured with each solver's own forward
  kinematics in the palm frame (our model and the URDF agree to ~1e-16 m on these frames).

Timing as in the anchor: a fresh solver per repeat (untimed), frame 0 untimed (warm-up), frames 1..T-1
timed as one block, fps = (T - 1) / seconds, median of ``repeats``; accuracy over all T frames. The
process is pinned to one core and torch to one thread for the whole bench.

The bimanual timing retargets a 360-frame bimanual clip (GRAB cubemedium, arm + hand, palm pose and
tips from its FK, from the neutral pose) end to end, frame 0 included.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contrack.core.errors import UserError
from contrack.core.shared_data import shared_dir
from contrack.core.versions import physics_versions
from contrack.datasets.clip import read_clip
from contrack.retarget.config import RetargetConfig
from contrack.retarget.ik import ARM_NEUTRAL, HAND_NEUTRAL, MinkRetargeter
from contrack.retarget.targets import HandTargets, targets_from_fk
from contrack.robot.kinematics import RobotKinematics
from contrack.robot.spec import FINGERS, N_ARM, PALM_LINK, TIP_LINKS, hand_joint_names, side_of

DEFAULT_CLIP = "grab-s1_cubemedium_offhand_1"
PEER_FTOLS = (1e-9, 1e-10, 1e-11, 1e-12, 1e-13, 1e-14, 1e-15)
TARGET_TIP_ERR_MM = 0.5
TARGET_BIMANUAL_SECONDS = 10.0


def release_clip(name: str = DEFAULT_CLIP) -> Path:
    folder = shared_dir() / "reference" / "clips" / "xhand"
    hits = sorted(folder.glob(f"*{name}*.h5")) if folder.is_dir() else []
    if not hits:
        raise UserError(
            f"{folder}: release clip '{name}' not found (the retarget bench reads "
            "../shared/reference/clips/xhand; set CONTRACK_SHARED to the shared folder)"
        )
    return hits[0]


def release_hand_urdf(side: str) -> Path:
    path = shared_dir() / "reference" / "robots" / "contrack_release" / "urdf" / f"xhand_{side}.urdf"
    if not path.is_file():
        raise UserError(
            f"{path}: release XHAND1 URDF not found (needed by the dex-retargeting peer; "
            "set CONTRACK_SHARED to the shared folder)"
        )
    return path


@contextlib.contextmanager
def one_core() -> Iterator[None]:
    """Pin this process to one CPU (and torch to one thread) for the duration."""
    previous = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    threads = None
    try:
        if previous:
            os.sched_setaffinity(0, {min(previous)})
        try:
            import torch

            threads = torch.get_num_threads()
            torch.set_num_threads(1)
        except ImportError:
            pass
        yield
    finally:
        if previous:
            os.sched_setaffinity(0, previous)
        if threads is not None:
            import torch

            torch.set_num_threads(threads)


@dataclass(frozen=True)
class HandWorkload:
    """Palm-frame fingertip targets of one release hand."""

    clip: Path
    side: str
    fps: float
    local_tips: np.ndarray  # (T, 5, 3)
    true_hand_q: np.ndarray  # (T, 12)


def hand_workload(clip_name: str = DEFAULT_CLIP, side: str = "right") -> HandWorkload:
    path = release_clip(clip_name)
    clip = read_clip(path)
    if side not in clip.sides:
        raise UserError(f"{path}: no {side} hand (hands: {clip.sides})")
    h = clip.sides.index(side)
    q = clip.qpos.astype(np.float64)
    fk = RobotKinematics(clip.is_rhand, clip.base_translation).fk(q)
    local = targets_from_fk(fk).palm_local_tips()[:, h]
    return HandWorkload(path, side, clip.frame_rate, local, q[:, h, N_ARM:])


def _timed_fps(frame_seconds: np.ndarray) -> float:
    return float((len(frame_seconds) - 1) / max(frame_seconds[1:].sum(), 1e-12))


def run_ours(work: HandWorkload, config: RetargetConfig | None = None, repeats: int = 3) -> dict[str, Any]:
    """Our hand-only IK on the workload: median fps over repeats, tip errors (mm) over all frames."""
    flag = [1 if work.side == "right" else 0]
    kin = RobotKinematics(flag, np.zeros((1, 3)))
    q_start = np.r_[ARM_NEUTRAL, HAND_NEUTRAL][None]
    fk0 = kin.fk(q_start[None])
    T = len(work.local_tips)
    palm_pos, palm_rot = np.repeat(fk0.palm_pos, T, 0), np.repeat(fk0.palm_rot, T, 0)
    tips = np.einsum("tij,tkj->tki", palm_rot[:, 0], work.local_tips) + palm_pos[:, 0, None]
    targets = HandTargets(palm_pos, palm_rot, tips[:, None])
    fps, solution = [], None
    for _ in range(repeats):
        ik = MinkRetargeter(flag, np.zeros((1, 3)), work.fps, config, hand_only=True)
        solution = ik.solve(targets, q_start=q_start)
        fps.append(_timed_fps(solution.frame_seconds))
    assert solution is not None
    err = 1000 * np.linalg.norm(kin.fk(solution.qpos).tips[:, 0] - tips, axis=-1)
    return {
        "fps": float(np.median(fps)),
        "fps_runs": fps,
        "tip_err_mm": float(np.median(err)),
        "tip_err_mm_p95": float(np.percentile(err, 95)),
        "tip_err_mm_max": float(err.max()),
        "iterations_mean": float(solution.iterations[1:].mean()),
    }


class Peer:
    """dex-retargeting position retargeting on the release XHAND1 URDF (configured as the anchor note says)."""

    def __init__(self, side: str):
        try:
            from dex_retargeting.retargeting_config import RetargetingConfig
        except ImportError as exc:
            raise UserError(
                f"dex-retargeting is not importable ({exc}); install the peer with "
                "'pip install dex_retargeting six' (it also needs torch, already a dependency)"
            ) from exc
        self._config_cls = RetargetingConfig
        self.side = side
        self.urdf = release_hand_urdf(side)
        self.joint_names = hand_joint_names(side)  # type: ignore[arg-type]
        self.tip_links = [TIP_LINKS[f].format(side=side) for f in FINGERS]

    def config(self, normal_delta: float | None = None) -> dict[str, Any]:
        cfg: dict[str, Any] = {
            "type": "position",
            "urdf_path": str(self.urdf),
            "add_dummy_free_joint": False,
            "target_joint_names": self.joint_names,
            "target_link_names": self.tip_links,
            "target_link_human_indices": [1, 2, 3, 4, 5],
            "scaling_factor": 1.0,
            "low_pass_alpha": 1.0,
        }
        if normal_delta is not None:
            cfg["normal_delta"] = normal_delta
        return cfg

    def build(self, normal_delta: float | None = None, ftol_abs: float | None = None):
        retargeting = self._config_cls.from_dict(self.config(normal_delta)).build()
        if ftol_abs is not None:
            retargeting.optimizer.opt.set_ftol_abs(ftol_abs)
        return retargeting

    def run(
        self, work: HandWorkload, normal_delta: float | None = None, ftol_abs: float | None = None, repeats: int = 3
    ) -> dict[str, Any]:
        """fps (median over repeats) and tip errors (mm, the peer's own FK, all frames)."""
        fps, out = [], None
        for _ in range(repeats):
            r = self.build(normal_delta, ftol_abs)
            robot = r.optimizer.robot
            palm = robot.get_link_index(PALM_LINK.format(side=self.side))
            robot.compute_forward_kinematics(np.zeros(robot.dof))
            base_palm = robot.get_link_pose(palm)
            targets = work.local_tips @ base_palm[:3, :3].T + base_palm[:3, 3]  # into base_link
            out = np.empty((len(targets), robot.dof))
            out[0] = r.retarget(targets[0])
            tic = time.perf_counter()
            for t in range(1, len(targets)):
                out[t] = r.retarget(targets[t])
            fps.append((len(targets) - 1) / (time.perf_counter() - tic))
        assert out is not None
        tips_idx = [robot.get_link_index(n) for n in self.tip_links]
        err = np.empty((len(out), 5))
        for t in range(len(out)):
            robot.compute_forward_kinematics(out[t])
            err[t] = np.linalg.norm(np.array([robot.get_link_pose(i)[:3, 3] for i in tips_idx]) - targets[t], axis=1)
        err *= 1000
        return {
            "fps": float(np.median(fps)),
            "fps_runs": fps,
            "tip_err_mm": float(np.median(err)),
            "tip_err_mm_p95": float(np.percentile(err, 95)),
            "normal_delta": normal_delta,
            "ftol_abs": ftol_abs,
        }


def run_bimanual(clip_name: str = DEFAULT_CLIP, config: RetargetConfig | None = None) -> dict[str, Any]:
    """Arm + hand retargeting of a bimanual release clip from its FK targets; wall time of the whole solve."""
    path = release_clip(clip_name)
    clip = read_clip(path)
    kin = RobotKinematics(clip.is_rhand, clip.base_translation)
    fk = kin.fk(clip.qpos.astype(np.float64))
    targets = targets_from_fk(fk)
    tic = time.perf_counter()
    ik = MinkRetargeter(clip.is_rhand, clip.base_translation, clip.frame_rate, config)
    solution = ik.solve(targets)
    seconds = time.perf_counter() - tic
    err = 1000 * np.linalg.norm(kin.fk(solution.qpos).tips - fk.tips, axis=-1)
    return {
        "frames": clip.num_frames,
        "hands": clip.num_hands,
        "seconds": seconds,
        "solve_seconds": solution.seconds,
        "tip_err_mm": float(np.median(err)),
        "sides": [side_of(f) for f in clip.is_rhand],
    }


def run_bench(
    clip_name: str = DEFAULT_CLIP,
    side: str = "right",
    repeats: int = 3,
    log: Any = None,
    bimanual_clip: str = DEFAULT_CLIP,
) -> dict[str, Any]:
    """The whole comparison; returns the JSON record (see the module docstring).

    ``clip_name`` / ``side`` pick the hand of the fingertip comparison, ``bimanual_clip`` the clip of the
    arm + hand timing (it must have two hands).
    """
    say = log or (lambda _line: None)
    peer = Peer(side)  # fails early when the peer or ../shared is missing
    work = hand_workload(clip_name, side)
    with one_core():
        say(f"ours: hand-only IK on {work.clip.name} ({side}, {len(work.local_tips)} frames) ...")
        ours = run_ours(work, repeats=repeats)
        say(f"  {ours['fps']:.0f} frames/s, median tip error {ours['tip_err_mm']:.5f} mm")
        say("peer at its defaults ...")
        default = peer.run(work, repeats=repeats)
        say(f"  {default['fps']:.0f} frames/s, median tip error {default['tip_err_mm']:.4f} mm")
        tight, sweep = None, []
        for ftol in PEER_FTOLS:
            trial = peer.run(work, normal_delta=0.0, ftol_abs=ftol, repeats=1)
            sweep.append({"ftol_abs": ftol, "fps": trial["fps"], "tip_err_mm": trial["tip_err_mm"]})
            say(
                f"peer tightened, normal_delta 0, ftol_abs {ftol:g}: {trial['fps']:.0f} frames/s, "
                f"median tip error {trial['tip_err_mm']:.5f} mm"
            )
            tight = trial
            if trial["tip_err_mm"] <= ours["tip_err_mm"]:
                break
        assert tight is not None
        reached = tight["tip_err_mm"] <= ours["tip_err_mm"]
        if repeats > 1:
            tight = peer.run(work, normal_delta=0.0, ftol_abs=tight["ftol_abs"], repeats=repeats)
        say("bimanual arm + hand clip ...")
        bimanual = run_bimanual(bimanual_clip)
        say(f"  {bimanual['frames']} frames in {bimanual['seconds']:.2f} s")
    return {
        "ours_fps": ours["fps"],
        "ours_tip_err_mm": ours["tip_err_mm"],
        "peer_fps": tight["fps"],
        "peer_tip_err_mm": tight["tip_err_mm"],
        "peer_default_fps": default["fps"],
        "peer_default_tip_err_mm": default["tip_err_mm"],
        "bimanual_frames": bimanual["frames"],
        "bimanual_seconds": bimanual["seconds"],
        "clip": work.clip.name,
        "hand": side,
        "frames": int(len(work.local_tips)),
        "ours_tip_err_mm_p95": ours["tip_err_mm_p95"],
        "peer_tip_err_mm_p95": tight["tip_err_mm_p95"],
        "peer_ftol_abs": tight["ftol_abs"],
        "peer_normal_delta": 0.0,
        "peer_reached_ours": reached,
        "peer_sweep": sweep,
        "fps_ratio_ours_over_peer": ours["fps"] / tight["fps"],
        "meets_tip_target": ours["tip_err_mm"] <= TARGET_TIP_ERR_MM,
        **physics_versions(),
        "meets_fps_target": ours["fps"] >= tight["fps"],
        "meets_bimanual_target": bimanual["seconds"] < TARGET_BIMANUAL_SECONDS,
        "bimanual_tip_err_mm": bimanual["tip_err_mm"],
        "one_core": True,
    }
