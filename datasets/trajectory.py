"""Trajectory files: a joint-target sequence for a clip, found by a method (sampling, a policy rollout).

A trajectory names the clip it was made for, so ``contrack eval TRAJ`` and ``contrack export-real TRAJ``
need no other argument. It stores the joint position targets the controller was given at the action
rate (60 Hz), in clip joint order, and, where the method simulated them, the joint positions and object
poses the simulation reached. HDF5 layout (one file, written atomically):

* ``q_target`` (T, H, 19) float32: joint position targets at ``rate_hz``.
* ``qpos`` (T, H, 19) float32, optional: simulated joint positions after each step.
* ``object_pos`` (T, O, 3), ``object_quat_xyzw`` (T, O, 4), optional: simulated object poses.
* attributes: ``clip`` (path of the clip file as given), ``clip_name``, ``method``, ``rate_hz``,
  ``is_rhand`` (H,), ``base_translation`` (H, 3), ``params`` (JSON), ``toolkit_version``, ``created``.
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from contrack import __version__
from contrack.core.atomic import atomic_path
from contrack.core.errors import field_error
from contrack.robot.spec import N_ARM_HAND

TRAJECTORY_KIND = "contrack-trajectory/1"


@dataclass
class Trajectory:
    """Joint targets for a clip at ``rate_hz`` (plus what the simulation reached, when known)."""

    q_target: np.ndarray  # (T, H, 19)
    rate_hz: float
    clip: str
    method: str
    is_rhand: np.ndarray  # (H,)
    base_translation: np.ndarray  # (H, 3)
    qpos: np.ndarray | None = None
    object_pos: np.ndarray | None = None
    object_quat_xyzw: np.ndarray | None = None
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.q_target = np.asarray(self.q_target, dtype=np.float32)
        self.is_rhand = np.asarray(self.is_rhand, dtype=np.uint8)
        self.base_translation = np.asarray(self.base_translation, dtype=np.float32)

    @property
    def num_frames(self) -> int:
        return int(self.q_target.shape[0])

    @property
    def clip_name(self) -> str:
        return Path(self.clip).stem


def is_trajectory_file(path: str | Path) -> bool:
    """True for an HDF5 file written by :func:`write_trajectory`."""
    path = Path(path)
    if not path.is_file() or not h5py.is_hdf5(path):
        return False
    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("kind") == TRAJECTORY_KIND
    except OSError:
        return False


def write_trajectory(traj: Trajectory, path: str | Path) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["kind"] = TRAJECTORY_KIND
        f.attrs["clip"] = str(traj.clip)
        f.attrs["clip_name"] = traj.clip_name
        f.attrs["method"] = traj.method
        f.attrs["rate_hz"] = float(traj.rate_hz)
        f.attrs["is_rhand"] = traj.is_rhand
        f.attrs["base_translation"] = traj.base_translation
        f.attrs["params"] = json.dumps(traj.params, default=str)
        f.attrs["toolkit_version"] = __version__
        f.attrs["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        f.create_dataset("q_target", data=traj.q_target)
        for name in ("qpos", "object_pos", "object_quat_xyzw"):
            value = getattr(traj, name)
            if value is not None:
                f.create_dataset(name, data=np.asarray(value, dtype=np.float32))
    return path


def read_trajectory(path: str | Path) -> Trajectory:
    path = Path(path)
    if not is_trajectory_file(path):
        raise field_error(
            path, "<file>", "not a trajectory file", f"an HDF5 file with attribute kind = '{TRAJECTORY_KIND}'"
        )
    with h5py.File(path, "r") as f:
        q = f["q_target"][()]
        if q.ndim != 3 or q.shape[2] != N_ARM_HAND:
            raise field_error(path, "q_target", f"shape {q.shape}", f"(T, H, {N_ARM_HAND})")
        if not np.isfinite(q).all():
            raise field_error(path, "q_target", "non-finite values", "finite joint targets")
        opt = {k: f[k][()] for k in ("qpos", "object_pos", "object_quat_xyzw") if k in f}
        a = f.attrs
        return Trajectory(
            q_target=q,
            rate_hz=float(a["rate_hz"]),
            clip=str(a["clip"]),
            method=str(a["method"]),
            is_rhand=np.asarray(a["is_rhand"]),
            base_translation=np.asarray(a["base_translation"]),
            params=json.loads(str(a.get("params", "{}"))),
            **opt,
        )


def resolve_clip_path(traj: Trajectory, traj_path: str | Path) -> Path:
    """The clip a trajectory names: as stored, else relative to the trajectory's folder."""
    stored = Path(traj.clip)
    candidates = [stored, Path(traj_path).parent / stored, Path(traj_path).parent / stored.name]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise field_error(
        traj_path, "clip", f"names {traj.clip}, which does not exist", "the clip file the trajectory was made for"
    )
