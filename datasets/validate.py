"""Full validation of a clip file: every field that is present, every violation reported.

Each problem becomes a :class:`contrack.core.errors.Violation` printed as
``path: field: problem (expected ...)``. Checked: the file is HDF5 and readable (not truncated),
required keys exist, shapes and dtypes, frame counts agree between groups, finite values where they
are required, unit quaternions, contact points NaN exactly where ``is_contact == 0``, face indices in
range, ``qpos`` within the joint limits of the hand's side, ``urdf_name`` one we have a model for (of the
hand's side), and our extension groups when present.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from contrack.core.errors import ValidationError, Violation, exception_line
from contrack.human.segments import SEGMENT_NAMES
from contrack.robot.spec import CLIP_URDF_NAMES, N_ARM_HAND, joint_limits, side_of, urdf_joint_names

QUAT_NORM_TOL = 1e-3
"""Largest accepted | |q| - 1 | for stored quaternions (the release files hold float32 unit quaternions)."""

JOINT_LIMIT_TOL = 1e-4
"""Tolerance (rad) on joint limits: float32 storage of values at the limit."""

FPS_LIMITS = (0.1, 10000.0)
"""Frame rates (Hz) a clip may hold: resampling to the 60 Hz action rate stays a sane size. The readers of
human motion accept only (1, 1000] Hz unless forced (:mod:`contrack.datasets.plausibility`)."""

MAX_ANGLE_RAD = 100.0
"""Largest articulation angle magnitude (rad)."""

MAX_POSITION_M = 100.0
"""Largest coordinate (m) of an arm base, object position or mesh vertex: the release clips stay within 1 m;
anything beyond this is corrupted or in the wrong unit, and cannot be simulated."""

_REQUIRED_TOP = ("qpos", "base_translation", "is_rhand", "fps", "object_tracks")
_REQUIRED_OBJECT = ("translations", "orientations_xyzw", "vertices", "faces")


class _Checker:
    """Collects violations for one file; keeps the helpers short."""

    def __init__(self, path: Path):
        self.path = str(path)
        self.violations: list[Violation] = []

    def add(self, field: str, problem: str, expected: str = "") -> None:
        self.violations.append(Violation(self.path, field, problem, expected))

    def read(self, f: h5py.Group, key: str) -> np.ndarray | None:
        """Read a dataset; report missing keys and unreadable (truncated) data."""
        if key not in f:
            self.add(f"{f.name.rstrip('/')}/{key}".lstrip("/"), "missing", "a dataset")
            return None
        obj = f[key]
        name = obj.name.lstrip("/")
        if not isinstance(obj, h5py.Dataset):
            self.add(name, "is a group", "a dataset")
            return None
        try:
            return obj[()]
        except (OSError, RuntimeError, ValueError) as exc:
            self.add(name, f"cannot be read ({exception_line(exc)})", "readable data (file truncated?)")
            return None

    def shape(self, name: str, a: np.ndarray, expected: tuple[Any, ...], text: str) -> bool:
        """Check ``a.shape`` against ``expected`` (ints must match, None matches anything)."""
        ok = a.ndim == len(expected) and all(e is None or e == s for e, s in zip(expected, a.shape))
        if not ok:
            self.add(name, f"shape {tuple(a.shape)}", text)
        return ok

    def kind(self, name: str, a: np.ndarray, kinds: str, text: str) -> bool:
        if a.dtype.kind not in kinds:
            self.add(name, f"dtype {a.dtype}", text)
            return False
        return True

    def finite(self, name: str, a: np.ndarray, limit: float | None = None) -> bool:
        """Every value finite (and, with ``limit``, of magnitude at most ``limit`` m)."""
        bad = ~np.isfinite(a)
        if bad.any():
            first = np.argwhere(bad)[0]
            self.add(
                name,
                f"{int(bad.sum())} non-finite values (NaN/Inf), first at index {tuple(int(i) for i in first)}",
                "finite values",
            )
            return False
        far = np.abs(a) > limit if limit is not None else bad
        if far.any():
            first = np.argwhere(far)[0]
            self.add(
                name,
                f"{int(far.sum())} values beyond {limit:g} m, first at index {tuple(int(i) for i in first)} "
                f"({float(a[tuple(first)]):.3g})",
                f"positions within {limit:g} m (metres)",
            )
            return False
        return True


def _check_quaternions(c: _Checker, name: str, q: np.ndarray) -> None:
    err = np.abs(np.linalg.norm(q.astype(np.float64), axis=-1) - 1.0)
    bad = err > QUAT_NORM_TOL
    if bad.any():
        frame = int(np.argmax(bad))
        c.add(
            name,
            f"{int(bad.sum())} non-unit quaternions, first at frame {frame} (norm {np.linalg.norm(q[frame]):.6f})",
            f"unit norm within {QUAT_NORM_TOL}",
        )


def _text(c: _Checker, name: str, value: Any) -> str | None:
    """``value`` (bytes / str / 0-d array) as text; a violation and None when it is not UTF-8 text."""
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value.item()
    if isinstance(value, bytes):
        try:
            return value.decode("utf-8")
        except UnicodeDecodeError:
            c.add(name, f"{value[:40]!r} is not UTF-8 text", "a UTF-8 string")
            return None
    if isinstance(value, str):
        return value
    c.add(name, f"a {type(value).__name__}", "a string")
    return None


def _check_names(c: _Checker, name: str, names: np.ndarray, known: tuple[str, ...] | None) -> None:
    """Contact slot names: text, no repeats, and (``known``) the same set as ``known`` in any order."""
    if names.dtype.kind not in "SUO":
        c.add(name, f"dtype {names.dtype}", "strings")
        return
    read = [_text(c, f"{name}[{i}]", n) for i, n in enumerate(names.tolist())]
    texts = [t for t in read if t is not None]
    if len(texts) < len(read):
        return
    repeated = sorted({t for t in texts if texts.count(t) > 1})
    if repeated:
        c.add(name, f"repeated {repeated}", "each name once")
    if known is not None and set(texts) != set(known):
        odd = sorted(set(texts) - set(known))
        c.add(
            name,
            f"unknown {odd}" if odd else f"missing {sorted(set(known) - set(texts))}",
            "the 15 finger segment names",
        )


def _check_log_path(c: _Checker, g: h5py.Group) -> None:
    if "log_path" in g:
        value = c.read(g, "log_path")
        if value is not None:
            _text(c, g["log_path"].name.lstrip("/"), value)


def _check_contacts(
    c: _Checker, f: h5py.File, group: str, names_key: str, T: int | None, H: int | None, O: int | None, slots: int
) -> None:
    g = f[group]
    names = c.read(g, names_key)
    n_slots = slots
    if names is not None:
        if names.ndim != 1:
            c.add(f"{group}/{names_key}", f"shape {names.shape}", f"({slots},)")
        else:
            n_slots = len(names)
            if n_slots != slots:
                c.add(f"{group}/{names_key}", f"{n_slots} names", f"{slots} names")
            _check_names(c, f"{group}/{names_key}", names, SEGMENT_NAMES if names_key == "segment_names" else None)
    if "contact_threshold" in g:
        thr = c.read(g, "contact_threshold")
        if thr is not None and (
            np.ndim(thr) != 0 or thr.dtype.kind not in "fiu" or not np.isfinite(thr) or float(thr) <= 0
        ):
            c.add(f"{group}/contact_threshold", f"value {thr!r}"[:80], "a positive scalar (m)")
    keys = sorted((k for k in g if k.isdigit()), key=int)
    if O is not None and len(keys) != O:
        c.add(group, f"{len(keys)} object entries", f"one per object track ({O})")
    for k in keys:
        base = f"{group}/{k}"
        _check_log_path(c, g[k])
        flags = c.read(g[k], "is_contact")
        points = c.read(g[k], "points")
        if flags is None or points is None:
            continue
        ok_f = c.shape(f"{base}/is_contact", flags, (T, H, n_slots), f"(T={T}, H={H}, {n_slots})")
        ok_f &= c.kind(f"{base}/is_contact", flags, "uib", "uint8 or bool flags")
        ok_p = c.shape(f"{base}/points", points, (T, H, n_slots, 3), f"(T={T}, H={H}, {n_slots}, 3)")
        ok_p &= c.kind(f"{base}/points", points, "f", "floating point")
        if ok_f:
            values = np.unique(flags)
            if not np.isin(values, [0, 1]).all():
                c.add(f"{base}/is_contact", f"values {values[:5].tolist()}", "0 or 1")
        if ok_f and ok_p and flags.shape == points.shape[:-1]:
            nan_any = np.isnan(points).any(axis=-1)
            finite_all = np.isfinite(points).all(axis=-1)
            on = flags.astype(bool)
            missing = on & ~finite_all  # contact without a finite point
            stray = ~on & ~nan_any  # a point where there is no contact
            partial = ~on & nan_any & ~np.isnan(points).all(axis=-1)
            if missing.any():
                c.add(
                    f"{base}/points",
                    f"{int(missing.sum())} non-finite points where is_contact == 1",
                    "finite points where in contact",
                )
            if stray.any() or partial.any():
                n = int(stray.sum() + partial.sum())
                c.add(
                    f"{base}/points", f"{n} points not NaN where is_contact == 0", "NaN exactly where is_contact == 0"
                )


def _check_free_group(c: _Checker, f: h5py.File, group: str, T: int | None) -> None:
    """Our extension groups: every float array must be finite; per-frame keypoints must have T frames."""

    def visit(name: str, obj: Any) -> None:
        if not isinstance(obj, h5py.Dataset):
            return
        full = f"{group}/{name}"
        try:
            data = obj[()]
        except (OSError, RuntimeError, ValueError) as exc:
            c.add(full, f"cannot be read ({exception_line(exc)})", "readable data")
            return
        if (
            isinstance(data, np.ndarray)
            and data.dtype.kind == "f"
            and name.endswith(("keypoints", "wrist_pos", "wrist_quat_xyzw"))
        ):
            c.finite(full, data)
            if T is not None and data.ndim >= 1 and data.shape[0] != T:
                c.add(full, f"{data.shape[0]} frames", f"T = {T} frames (as qpos)")
        if name.endswith("keypoints") and isinstance(data, np.ndarray):
            c.shape(full, data, (T, 21, 3), f"(T={T}, 21, 3)")
        if name.endswith("wrist_quat_xyzw") and isinstance(data, np.ndarray) and data.ndim == 2:
            _check_quaternions(c, full, data)

    f[group].visititems(visit)


def _check_meta(c: _Checker, f: h5py.File) -> None:
    a = f["meta"].attrs
    if "schema_version" not in a:
        c.add("meta", "no schema_version attribute", "e.g. 'contrack-clip/1'")
    for key in ("schema_version", "source_dataset", "sequence_id", "embodiment"):
        if key in a:
            _text(c, f"meta.{key}", a[key])
    if "stages" in a:
        raw = a["stages"]
        try:
            stages = json.loads(raw.decode() if isinstance(raw, bytes) else str(raw))
            if not isinstance(stages, list) or not all(isinstance(s, dict) and "name" in s for s in stages):
                raise ValueError("not a list of {name, params, version, time}")
        except ValueError as exc:
            c.add("meta.stages", f"invalid ({exception_line(exc)})", "a JSON list of stage records")
    if "frame_range" in a:
        fr = np.asarray(a["frame_range"])
        if fr.shape != (2,) or fr[1] <= fr[0]:
            c.add("meta.frame_range", f"value {fr.tolist()}", "[start, end) with end > start")


def _check_urdf_names(c: _Checker, names: np.ndarray, is_rhand: np.ndarray | None) -> None:
    """Each hand's ``urdf_name`` is a robot we have a model for, of the hand's side."""
    known = " or ".join(sorted(CLIP_URDF_NAMES))
    for h, raw in enumerate(names.tolist()):
        name = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else str(raw)
        side = CLIP_URDF_NAMES.get(name)
        if side is None:
            c.add(f"urdf_name[{h}]", f"'{name[:80]}': no model for this robot", f"{known} (xArm7 + XHAND1)")
        elif is_rhand is not None and h < len(is_rhand) and side != side_of(is_rhand[h]):
            c.add(
                f"urdf_name[{h}]",
                f"'{name}' is a {side} arm but is_rhand[{h}] = {int(is_rhand[h])}",
                f"the {side_of(is_rhand[h])} arm's URDF",
            )


def _check_body(c: _Checker, f: h5py.File) -> None:
    for key in _REQUIRED_TOP:
        if key not in f:
            c.add(key, "missing", "required key")
    qpos = c.read(f, "qpos") if "qpos" in f else None
    T = H = None
    if qpos is not None and c.shape("qpos", qpos, (None, None, N_ARM_HAND), f"(T, H, {N_ARM_HAND})"):
        T, H = qpos.shape[:2]
        if H not in (1, 2):
            c.add("qpos", f"{H} hands", "1 or 2 hands")
        if not c.kind("qpos", qpos, "f", "floating point (float32)"):
            qpos = None
    elif qpos is not None:
        qpos = None

    is_rhand = None
    for key, trailing, kinds, text in (
        ("base_translation", (3,), "f", "float"),
        ("is_rhand", (), "uib", "uint8 0/1"),
        ("fps", (), "fiu", "positive numbers"),
        ("urdf_name", (), "SUO", "strings"),
    ):
        if key not in f:
            continue
        a = c.read(f, key)
        if a is None:
            continue
        if c.shape(
            key, a, (H, *trailing), f"({'H' if H is None else H}{''.join(f', {t}' for t in trailing)})"
        ) and c.kind(key, a, kinds, text):
            if key == "base_translation":
                c.finite(key, a, MAX_POSITION_M)
            elif key == "is_rhand":
                if not np.isin(a, [0, 1]).all():
                    c.add(key, f"values {a.tolist()}", "0 (left) or 1 (right)")
                else:
                    is_rhand = a
            elif key == "fps" and (not np.isfinite(a).all() or (a < FPS_LIMITS[0]).any() or (a > FPS_LIMITS[1]).any()):
                c.add(key, f"values {a.tolist()}", f"frame rates in [{FPS_LIMITS[0]:g}, {FPS_LIMITS[1]:g}] Hz")
            elif key == "urdf_name":
                _check_urdf_names(c, a, is_rhand)

    if qpos is not None and c.finite("qpos", qpos) and is_rhand is not None:
        for h, flag in enumerate(is_rhand):
            side = side_of(flag)
            lim = joint_limits(side)
            names = urdf_joint_names(side)
            q = qpos[:, h, :].astype(np.float64)
            below = q < lim.lower - JOINT_LIMIT_TOL
            above = q > lim.upper + JOINT_LIMIT_TOL
            for j in np.flatnonzero((below | above).any(axis=0)):
                frames = np.flatnonzero(below[:, j] | above[:, j])
                worst = q[frames, j][
                    np.argmax(np.abs(q[frames, j] - np.clip(q[frames, j], lim.lower[j], lim.upper[j])))
                ]
                c.add(
                    f"qpos[:, {h}, {j}]",
                    f"{names[j]} ({side}) outside its limits on {len(frames)} frames, first frame {int(frames[0])}, "
                    f"worst {worst:.4f}",
                    f"[{lim.lower[j]:.4f}, {lim.upper[j]:.4f}] rad",
                )

    O = None
    if "object_tracks" in f:
        tracks = f["object_tracks"]
        keys = sorted((k for k in tracks if k.isdigit()), key=int)
        if not keys:
            c.add("object_tracks", "no objects", "at least one object group 0, 1, ...")
        O = len(keys)
        for k in keys:
            g = tracks[k]
            base = f"object_tracks/{k}"
            _check_log_path(c, g)
            for key in _REQUIRED_OBJECT:
                if key not in g:
                    c.add(f"{base}/{key}", "missing", "required key")
            t = c.read(g, "translations") if "translations" in g else None
            if (
                t is not None
                and c.shape(f"{base}/translations", t, (T, 3), f"(T={T}, 3)")
                and c.kind(f"{base}/translations", t, "f", "float")
            ):
                c.finite(f"{base}/translations", t, MAX_POSITION_M)
            quats = c.read(g, "orientations_xyzw") if "orientations_xyzw" in g else None
            if (
                quats is not None
                and c.shape(f"{base}/orientations_xyzw", quats, (T, 4), f"(T={T}, 4)")
                and c.kind(f"{base}/orientations_xyzw", quats, "f", "float")
                and c.finite(f"{base}/orientations_xyzw", quats)
            ):
                _check_quaternions(c, f"{base}/orientations_xyzw", quats)
            v = c.read(g, "vertices") if "vertices" in g else None
            n_vertices = None
            if (
                v is not None
                and c.shape(f"{base}/vertices", v, (None, 3), "(V, 3)")
                and c.kind(f"{base}/vertices", v, "f", "float")
                and c.finite(f"{base}/vertices", v, MAX_POSITION_M)
            ):
                n_vertices = len(v)
                if n_vertices < 4:
                    c.add(f"{base}/vertices", f"{n_vertices} vertices", "a mesh with at least 4 vertices")
            fc = c.read(g, "faces") if "faces" in g else None
            if (
                fc is not None
                and c.shape(f"{base}/faces", fc, (None, 3), "(F, 3)")
                and c.kind(f"{base}/faces", fc, "iu", "integer indices (uint32)")
            ):
                if len(fc) == 0:
                    c.add(f"{base}/faces", "no faces", "at least one triangle")
                elif n_vertices is not None and (fc.min() < 0 or fc.max() >= n_vertices):
                    c.add(
                        f"{base}/faces",
                        f"indices in [{int(fc.min())}, {int(fc.max())}]",
                        f"indices in [0, {n_vertices - 1}]",
                    )

    for key in f:
        if key.startswith("articulation_"):
            parts = key.split("_")
            if len(parts) != 3 or not (parts[1].isdigit() and parts[2].isdigit()):
                c.add(key, "bad name", "articulation_<i>_<j>")
                continue
            i, j = int(parts[1]), int(parts[2])
            if O is not None and (i >= O or j >= O or i == j):
                c.add(key, f"joins objects {i} and {j}", f"two different objects among 0..{O - 1}")
            a = c.read(f, key)
            if (
                a is not None
                and c.shape(key, a, (T,), f"(T={T},)")
                and c.kind(key, a, "f", "float")
                and c.finite(key, a)
                and (np.abs(a) > MAX_ANGLE_RAD).any()
            ):
                c.add(key, f"angle {float(np.abs(a).max()):.3g} rad", f"hinge angles within {MAX_ANGLE_RAD:g} rad")

    if "contacts" in f:
        _check_contacts(c, f, "contacts", "segment_names", T, H, O, 15)
    if "link_contacts" in f:
        _check_contacts(c, f, "link_contacts", "link_names", T, H, O, 10)
    for group in ("human", "robot"):
        if group in f:
            _check_free_group(c, f, group, T)
    if "meta" in f:
        _check_meta(c, f)


def validate_clip_file(path: str | Path) -> list[Violation]:
    """Every violation in the file at ``path`` (an empty list for a valid clip). Never raises on bad data."""
    path = Path(path)
    c = _Checker(path)
    if not path.exists():
        c.add("<file>", "does not exist", "an existing clip file (.h5)")
        return c.violations
    if not path.is_file():
        c.add("<file>", "is not a file", "an HDF5 clip file")
        return c.violations
    if not h5py.is_hdf5(path):
        c.add("<file>", "not an HDF5 file", "an HDF5 clip file (.h5)")
        return c.violations
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        c.add("<file>", f"cannot be opened ({exception_line(exc)})", "a complete HDF5 file (truncated?)")
        return c.violations
    try:
        _check_body(c, f)
    except (OSError, RuntimeError, KeyError, ValueError, TypeError, IndexError) as exc:  # h5py on corrupted metadata
        c.add("<file>", f"cannot be read ({exception_line(exc)})", "a complete HDF5 file (truncated?)")
    finally:
        f.close()
    return c.violations


def raise_if_invalid(path: str | Path) -> None:
    """Raise :class:`ValidationError` with every violation when the clip at ``path`` is invalid."""
    violations = validate_clip_file(path)
    if violations:
        raise ValidationError(violations)
