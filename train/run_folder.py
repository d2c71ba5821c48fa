"""Run folders: the files a training run writes, the checks before a run starts, and the run's clip.

* :data:`RUN_FILES` / :data:`RUN_SUBDIR_FILES` name every file a run (and ``contrack eval``) writes in its
  folder; :func:`clear_run` (``--overwrite``) deletes exactly those, so a run folder that is also the
  user's own folder loses nothing else. :func:`prepare_run_dir` refuses a folder that already holds a run
  unless ``--resume`` or ``--overwrite`` says what to do with it.
* ``config.json`` (:func:`read_run_meta`) records the clip as an absolute path with the sha256 of its
  bytes; :func:`run_clip` refuses a clip whose content changed since training unless the user names a
  clip explicitly (``--clip``), and :func:`check_env_fits` refuses a clip the policy cannot run on.
"""

from __future__ import annotations

import hashlib
import json
import shlex
from pathlib import Path
from typing import Any

from contrack.core import config_tree
from contrack.core.atomic import write_text_atomic
from contrack.core.errors import UserError, field_error
from contrack.core.versions import physics_versions
from contrack.sim.api import TrackingEnvAPI
from contrack.train.config import TrainConfig, config_from_dict, config_to_dict, flag_of

RUN_FILES = (
    "config.json",
    "log.csv",
    "reset_hist.npy",
    "reset_library.npz",
    "eval_curve.csv",
    "replay.json",
    "eval.json",
    "eval_best.json",
)
"""Files directly in a run folder."""
RUN_SUBDIR_FILES = {
    "checkpoints": ("last.pt", "best.pt", "ckpt_[0-9]*.pt"),
    "plots": ("dual.png", "task_ratio.png", "reset_hist.png", "progress.png"),
    "tb": ("events.out.tfevents.*",),
}
"""Glob patterns of the files in a run folder's subfolders (removed with the folder when it is then empty)."""

CLIP_HELP = (
    "run a run folder's policy on this clip instead of its own (needed when the run's clip changed since "
    "training; same hands and objects)"
)
"""Help of the ``--clip`` flag of the commands that run a run folder's policy."""

RESUME_OVERRIDABLE = (
    "updates",
    "max_minutes",
    "checkpoint_every",
    "checkpoint_minutes",
    "keep_checkpoints",
    "eval_every",
    "eval_episodes",
    "torch_threads",
    "learner_threads",
    "device",
    "progress_bar",
    "plots",
)
"""Run options (``RunConfig`` fields) a resumed run may change: they do not enter the training computation
(``device`` moves it: a run continues on another device with that device's floating-point results)."""


def _run_paths(run_dir: Path, temporaries: bool) -> list[Path]:
    """Existing run files (``temporaries``: the leftovers of interrupted atomic writes instead)."""
    found: list[Path] = []
    groups = [(run_dir, RUN_FILES), *((run_dir / sub, pats) for sub, pats in RUN_SUBDIR_FILES.items())]
    for folder, patterns in groups:
        if not folder.is_dir() or (folder != run_dir and folder.is_symlink()):
            continue  # a linked subfolder is not ours to empty
        for pattern in patterns:
            glob = f".{pattern}.*.tmp*" if temporaries else pattern
            found += [p for p in folder.glob(glob) if p.is_file() and not p.is_symlink()]
    return sorted(set(found))


def holds_run(run_dir: str | Path) -> bool:
    """Whether ``run_dir`` holds any file a training run writes."""
    return bool(_run_paths(Path(run_dir), temporaries=False))


def remove_temporaries(run_dir: str | Path) -> None:
    """Delete the temporary files of atomic writes a killed run left behind (they never replaced a file)."""
    for path in _run_paths(Path(run_dir), temporaries=True):
        path.unlink(missing_ok=True)


def clear_run(run_dir: str | Path) -> int:
    """Delete the files a run wrote in ``run_dir`` (and its subfolders when they are left empty); return the count."""
    run_dir = Path(run_dir)
    paths = _run_paths(run_dir, temporaries=False) + _run_paths(run_dir, temporaries=True)
    for path in paths:
        path.unlink(missing_ok=True)
    for sub in RUN_SUBDIR_FILES:
        folder = run_dir / sub
        if folder.is_dir() and not folder.is_symlink() and not any(folder.iterdir()):
            folder.rmdir()
    return len(paths)


def prepare_run_dir(run_dir: str | Path, resume: bool, overwrite: bool, checkpoint: Path) -> None:
    """Check ``--out`` before ``contrack train`` starts (or continues) a run in it; clear it for ``--overwrite``."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise field_error(run_dir, "--out", "exists and is not a folder", "a run folder")
    if resume and overwrite:
        raise UserError("--resume and --overwrite exclude each other (continue the run, or start it again)")
    if resume:
        if checkpoint.is_file():
            return
        if holds_run(run_dir):
            raise UserError(
                f"{run_dir}: nothing to resume (the run stopped before its first checkpoint); "
                "start it again with --overwrite"
            )
        raise UserError(f"{run_dir}: nothing to resume (no checkpoints/{checkpoint.name}); start without --resume")
    if overwrite:
        clear_run(run_dir)
    elif holds_run(run_dir):
        raise UserError(
            f"{run_dir}: already holds a run; continue it with --resume, or start again with --overwrite "
            "(deletes its checkpoints, logs, plots and tb/)"
        )


# ---------------------------------------------------------------------------------------------- config.json


def write_run_config(
    run_dir: Path,
    clip: str,
    clip_sha256: str | None,
    cfg: TrainConfig,
    env: TrackingEnvAPI,
    device: str = "cpu",
    plan: tuple[str, str] | None = None,
) -> None:
    """Write ``RUN/config.json``: the clip and the sha256 of its bytes, the plan's (``plan`` = (absolute path,
    sha256) of the ``--plan`` trajectory, else null), the whole configuration, the physics versions, the
    env's sizes (:func:`env_meta`) and the learner's device (its name, e.g. ``cpu`` or
    ``cuda:0 (NVIDIA H100 80GB HBM3)``; ``config.run.device`` is what was asked for)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    meta = {
        "clip": clip,
        "clip_sha256": clip_sha256,
        "plan": None if plan is None else plan[0],
        "plan_sha256": None if plan is None else plan[1],
        "config": config_to_dict(cfg),
        **physics_versions(),
        "env": env_meta(env),
        "device": device,
    }
    write_text_atomic(run_dir / "config.json", json.dumps(meta, indent=2) + "\n")


def read_run_meta(run_dir: str | Path) -> dict[str, Any]:
    """``RUN/config.json``, checked: ``clip``, ``config`` and the env sizes the policy was built for."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise field_error(path, "<file>", "missing: not a complete run folder", "the config.json contrack train writes")
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise field_error(path, "<file>", f"unreadable ({exc})", "the JSON contrack train writes") from None
    if not isinstance(meta, dict):
        raise field_error(path, "<file>", f"a JSON {type(meta).__name__}", "a JSON object")
    checks: list[tuple[str, Any, type[Any], str]] = [
        ("clip", meta.get("clip"), str, "a path"),
        ("config", meta.get("config"), dict, "an object"),
    ]
    env = meta.get("env")
    checks.append(("env", env, dict, "an object"))
    for key in ("num_frames", "obs_dim", "critic_obs_dim", "action_dim"):
        checks.append((f"env.{key}", env.get(key) if isinstance(env, dict) else None, int, "a positive integer"))
    for name, value, tp, expected in checks:
        if not isinstance(value, tp) or isinstance(value, bool) or (tp is int and value < 1):
            raise field_error(path, name, "missing" if value is None else f"{value!r:.60}", expected)
    try:
        config_from_dict(TrainConfig, meta["config"])
    except (UserError, TypeError, ValueError, AttributeError) as exc:
        raise field_error(path, "config", str(exc), "the training configuration contrack train writes") from None
    return meta


def config_differences(stored: dict[str, Any], cfg: TrainConfig) -> list[str]:
    """Flags whose value in a stored config differs from ``cfg``, run options a resume may change aside."""
    old = config_from_dict(TrainConfig, stored)
    return [
        f"{flag_of(p)} {_show(config_tree.get(old, p))} in the run, {_show(config_tree.get(cfg, p))} now"
        for p in config_tree.differences(old, cfg)
        if not (p[0] == "run" and p[1] in RESUME_OVERRIDABLE)
    ]


def _show(v: Any) -> str:
    return " ".join(map(str, v)) if isinstance(v, tuple) else str(v)


# ---------------------------------------------------------------------------------------------- the clip


def file_sha256(path: str | Path) -> str:
    """The sha256 (hex) of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def clip_identity(clip: str | Path) -> tuple[str, str | None]:
    """``(absolute path, sha256)`` of a clip file; ``(label, None)`` for a label that is no file (the toy env)."""
    path = Path(clip)
    if path.is_file():
        return str(path.resolve()), file_sha256(path)
    return str(clip), None


def clip_changed(clip: str, sha256: str | None) -> str | None:
    """Why the recorded clip can no longer be used as it is (missing, changed), or None when it can."""
    if sha256 is None:
        return None  # a label, no file
    if not Path(clip).is_file():
        return f"its clip {clip} is missing"
    now = file_sha256(clip)
    if now != sha256:
        return f"its clip {clip} changed since training (sha256 {sha256[:12]}... then, {now[:12]}... now)"
    return None


def run_clip(run_dir: str | Path, clip: str, sha256: str | None, override: str | Path | None = None) -> str:
    """The clip to run a trained policy on: ``override`` (``--clip``) when given, else the recorded clip if
    unchanged."""
    if override is not None:
        path = Path(override)
        if not path.is_file():
            raise field_error(path, "--clip", "file not found", "a clip file (.h5)")
        return str(path.resolve())
    problem = clip_changed(clip, sha256)
    if problem is not None:
        use = (
            f"--clip {shlex.quote(clip)} to use it anyway"
            if Path(clip).is_file()
            else "--clip CLIP to use another clip"
        )
        raise UserError(f"{run_dir}: {problem}; give {use}")
    return clip


def env_meta(env: TrackingEnvAPI) -> dict[str, Any]:
    """What ``config.json`` records of the training env (the policy's input and output sizes, the hands)."""
    meta: dict[str, Any] = {
        "num_frames": int(env.num_frames),
        "obs_dim": int(env.obs_dim),
        "critic_obs_dim": int(env.critic_obs_dim),
        "action_dim": int(env.action_dim),
    }
    if env.hands:
        meta["hands"] = list(env.hands)
    return meta


def check_env_fits(run_dir: str | Path, meta_env: dict[str, Any], env: TrackingEnvAPI, clip: str) -> None:
    """Refuse an env (built from ``clip``) whose hands or observation / action sizes differ from the run's."""
    hands, now = meta_env.get("hands"), list(env.hands)
    if hands is not None and now and hands != now:
        raise UserError(
            f"{clip}: hands {'+'.join(now)}, but the policy of {run_dir} was trained on {'+'.join(hands)} "
            "(give a clip with the same hands and objects)"
        )
    if (env.obs_dim, env.action_dim) != (meta_env["obs_dim"], meta_env["action_dim"]):
        raise UserError(
            f"{clip}: {env.obs_dim} observations and {env.action_dim} actions per step, but the policy of "
            f"{run_dir} takes {meta_env['obs_dim']} and {meta_env['action_dim']} "
            "(give a clip with the same hands and objects)"
        )
