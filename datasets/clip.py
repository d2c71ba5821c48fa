"""The clip file: one HDF5 file per clip, the interchange format of every stage.

The layout is the official release's (``docs/clip_format.md#release-keys``), so a release file loads
here as it is and a file we write loads in the release's loader. Our extensions
(docs/clip_format.md#our-extensions) are optional groups every reader copes without:

* ``meta`` (attributes): schema version, source dataset, sequence id, raw frame range, embodiment and,
  for each stage that wrote the file, its name, parameters, toolkit version and time (JSON).
* ``human/``: the human motion the robot motion was retargeted from, per hand ``h`` (file hand order):
  ``human/<h>/keypoints`` (T, 21, 3) world (the 21-keypoint order of :mod:`contrack.human.mano`),
  ``human/<h>/wrist_pos`` (T, 3), ``human/<h>/wrist_quat_xyzw`` (T, 4), ``human/<h>/vertices``
  (T, 778, 3) MANO vertices in world (when the source had MANO), ``human/<h>/mano/<param>`` the MANO
  parameters used, and ``human/vertex_segment`` (778,) int8: each vertex's finger segment index into
  ``contacts/segment_names`` (-1 = palm, in no segment). The contact stage needs only this group.
* ``robot/``: joint names and per-frame retarget diagnostics (free-form arrays).
* ``link_contacts/``: the 10 link-group contact targets at the raw rate.

Shapes use T raw frames, H hands, O objects, S contact segments (15) or links (10).

Example:
    >>> clip = read_clip("clip.h5")                       # doctest: +SKIP
    >>> clip.num_frames, clip.sides, clip.duration_s      # doctest: +SKIP
    >>> write_clip(clip.with_stage("contacts", {"threshold": 0.005}), "clip.h5")  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from contrack import __version__
from contrack.core.atomic import atomic_path
from contrack.core.errors import UserError, exception_line, field_error
from contrack.datasets.validate import raise_if_invalid, validate_clip_file
from contrack.robot.spec import Side, clip_urdf_name, side_of

SCHEMA_VERSION = "contrack-clip/1"
"""Written to ``meta.attrs['schema_version']``. Release files have no ``meta`` group."""

# Three segments per finger and row (the formatter would put each name on a line of its own).
# fmt: off
SEGMENT_NAMES: tuple[str, ...] = (
    "index_proximal", "index_middle", "index_distal",
    "middle_proximal", "middle_middle", "middle_distal",
    "pinky_proximal", "pinky_middle", "pinky_distal",
    "ring_proximal", "ring_middle", "ring_distal",
    "thumb_proximal", "thumb_middle", "thumb_distal",
)
"""The 15 finger segments in the release files' order (pinky before ring)."""
# fmt: on

DEFAULT_CONTACT_THRESHOLD = 0.005


@dataclass
class ObjectTrack:
    """One rigid object (or object part): its mesh in the object frame and its pose per frame."""

    translations: np.ndarray  # (T, 3) float32, world, m
    orientations_xyzw: np.ndarray  # (T, 4) float32, unit, scalar last
    vertices: np.ndarray  # (V, 3) float32, object frame
    faces: np.ndarray  # (F, 3) uint32
    log_path: str = ""  # release: e.g. "object/cubemedium" (informational)

    def __post_init__(self) -> None:
        self.translations = np.asarray(self.translations, dtype=np.float32)
        self.orientations_xyzw = np.asarray(self.orientations_xyzw, dtype=np.float32)
        self.vertices = np.asarray(self.vertices, dtype=np.float32)
        self.faces = np.asarray(self.faces, dtype=np.uint32)

    @property
    def name(self) -> str:
        return self.log_path.rsplit("/", 1)[-1] if self.log_path else ""


@dataclass
class ContactTrack:
    """Contacts of every hand with one object: flags and object-frame points (NaN where no contact)."""

    is_contact: np.ndarray  # (T, H, S) uint8
    points: np.ndarray  # (T, H, S, 3) float32

    def __post_init__(self) -> None:
        self.is_contact = np.asarray(self.is_contact, dtype=np.uint8)
        self.points = np.asarray(self.points, dtype=np.float32)


@dataclass
class ContactSet:
    """Contacts with every object, one :class:`ContactTrack` per object, sharing the names of the S slots."""

    names: list[str]
    per_object: list[ContactTrack]
    threshold: float | None = None  # segment contacts carry the distance threshold (m)
    log_paths: list[str] = field(default_factory=list)  # release: "contact/<object>" per object

    def __post_init__(self) -> None:
        if self.threshold is not None:  # stored as float32 (as in the release); keep that value exactly
            self.threshold = float(np.float32(self.threshold))

    def any_contact(self) -> np.ndarray:
        """(T,) bool: any hand touches any object in any slot."""
        flags = [track.is_contact.reshape(len(track.is_contact), -1).any(axis=1) for track in self.per_object]
        return np.logical_or.reduce(flags) if flags else np.zeros(0, dtype=bool)


@dataclass
class StageRecord:
    """Provenance of one stage that wrote the file."""

    name: str
    params: dict[str, Any]
    version: str = __version__
    time: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "params": self.params, "version": self.version, "time": self.time}


@dataclass
class ClipMeta:
    """The ``meta`` group of our files (absent from release files)."""

    schema_version: str = SCHEMA_VERSION
    source_dataset: str = ""
    sequence_id: str = ""
    frame_range: tuple[int, int] | None = None  # raw source frames [start, end)
    embodiment: str = "xarm7_xhand"
    stages: list[StageRecord] = field(default_factory=list)


@dataclass
class Clip:
    """A whole clip in memory. Arrays keep the file's dtypes, so write -> read is exact."""

    qpos: np.ndarray  # (T, H, 19) float32
    base_translation: np.ndarray  # (H, 3) float32
    is_rhand: np.ndarray  # (H,) uint8
    fps: np.ndarray  # (H,) float32
    objects: list[ObjectTrack]
    urdf_name: list[str] = field(default_factory=list)
    contacts: ContactSet | None = None
    link_contacts: ContactSet | None = None
    articulations: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)
    human: dict[str, np.ndarray] = field(default_factory=dict)  # "<path under human/>" -> array
    robot: dict[str, np.ndarray] = field(default_factory=dict)  # "<path under robot/>" -> array
    meta: ClipMeta | None = None
    source_path: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        self.qpos = np.asarray(self.qpos, dtype=np.float32)
        self.base_translation = np.asarray(self.base_translation, dtype=np.float32)
        self.is_rhand = np.asarray(self.is_rhand, dtype=np.uint8)
        self.fps = np.asarray(self.fps, dtype=np.float32)
        self.articulations = {k: np.asarray(v, dtype=np.float32) for k, v in self.articulations.items()}
        if not self.urdf_name:
            self.urdf_name = [clip_urdf_name(side) for side in self.sides]

    # ---- derived facts ----------------------------------------------------------------------------
    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    @property
    def num_hands(self) -> int:
        return int(self.qpos.shape[1])

    @property
    def num_objects(self) -> int:
        return len(self.objects)

    @property
    def sides(self) -> list[Side]:
        return [side_of(v) for v in self.is_rhand]

    @property
    def frame_rate(self) -> float:
        """The raw frame rate (the release uses ``max(fps)``)."""
        return float(np.max(self.fps))

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.frame_rate

    @property
    def is_articulated(self) -> bool:
        return bool(self.articulations)

    @property
    def name(self) -> str:
        if self.source_path is not None:
            return self.source_path.stem
        return self.meta.sequence_id if self.meta and self.meta.sequence_id else "clip"

    def with_stage(self, name: str, params: dict[str, Any]) -> Clip:
        """A copy whose provenance records that ``name`` ran with ``params`` (now)."""
        meta = dataclasses.replace(self.meta) if self.meta else ClipMeta()
        now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        meta.stages = [*meta.stages, StageRecord(name, _jsonable(params), __version__, now)]
        return dataclasses.replace(self, meta=meta)


# ---- writing --------------------------------------------------------------------------------------


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.generic,)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def _bytes_array(strings: list[str]) -> np.ndarray:
    width = max((len(s.encode()) for s in strings), default=1)
    return np.array([s.encode() for s in strings], dtype=f"S{max(width, 1)}")


def _write_dataset(group: h5py.Group, name: str, data: np.ndarray, compress: bool = False) -> None:
    data = np.asarray(data)
    if compress and data.ndim >= 1 and data.size > 0:
        group.create_dataset(name, data=data, compression="gzip", compression_opts=4)
    else:
        group.create_dataset(name, data=data)


def _write_contact_set(f: h5py.File, group_name: str, contacts: ContactSet, names_key: str) -> None:
    g = f.create_group(group_name)
    for i, track in enumerate(contacts.per_object):
        gi = g.create_group(str(i))
        _write_dataset(gi, "is_contact", track.is_contact, compress=True)
        _write_dataset(gi, "points", track.points, compress=True)
        if i < len(contacts.log_paths) and contacts.log_paths[i]:
            gi.create_dataset("log_path", data=np.bytes_(contacts.log_paths[i].encode()))
    g.create_dataset(names_key, data=_bytes_array(contacts.names))
    if contacts.threshold is not None:
        g.create_dataset("contact_threshold", data=np.float32(contacts.threshold))


def _write_free_group(f: h5py.File, group_name: str, arrays: dict[str, np.ndarray]) -> None:
    if not arrays:
        return
    g = f.create_group(group_name)
    for key, value in arrays.items():
        value = np.asarray(value)
        if value.dtype.kind == "U":
            value = value.astype("S")
        _write_dataset(g, key, value, compress=value.size > 1024)


def write_clip(clip: Clip, path: str | Path) -> Path:
    """Write ``clip`` to ``path`` atomically (temporary file, then rename). Returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.create_dataset("qpos", data=clip.qpos)
        f.create_dataset("base_translation", data=clip.base_translation)
        f.create_dataset("is_rhand", data=clip.is_rhand)
        f.create_dataset("fps", data=clip.fps)
        f.create_dataset("urdf_name", data=_bytes_array(clip.urdf_name))
        tracks = f.create_group("object_tracks")
        for i, obj in enumerate(clip.objects):
            g = tracks.create_group(str(i))
            g.create_dataset("translations", data=obj.translations)
            g.create_dataset("orientations_xyzw", data=obj.orientations_xyzw)
            _write_dataset(g, "vertices", obj.vertices, compress=True)
            _write_dataset(g, "faces", obj.faces, compress=True)
            if obj.log_path:
                g.create_dataset("log_path", data=np.bytes_(obj.log_path.encode()))
        if clip.contacts is not None:
            _write_contact_set(f, "contacts", clip.contacts, "segment_names")
        if clip.link_contacts is not None:
            _write_contact_set(f, "link_contacts", clip.link_contacts, "link_names")
        for (i, j), angle in sorted(clip.articulations.items()):
            f.create_dataset(f"articulation_{i}_{j}", data=angle)
        _write_free_group(f, "human", clip.human)
        _write_free_group(f, "robot", clip.robot)
        if clip.meta is not None:
            m = f.create_group("meta")
            m.attrs["schema_version"] = clip.meta.schema_version
            m.attrs["source_dataset"] = clip.meta.source_dataset
            m.attrs["sequence_id"] = clip.meta.sequence_id
            if clip.meta.frame_range is not None:
                m.attrs["frame_range"] = np.asarray(clip.meta.frame_range, dtype=np.int64)
            m.attrs["embodiment"] = clip.meta.embodiment
            m.attrs["stages"] = json.dumps([s.to_json() for s in clip.meta.stages])
    return path


# ---- reading --------------------------------------------------------------------------------------


def write_valid_clip(clip: Clip, out: str | Path) -> Path:
    """Write ``clip`` to ``out`` atomically only if it passes the clip validation (``inspect``); else one line.

    Input accepted with ``--force`` can still give a clip nothing downstream could use (arm bases hundreds of
    metres away): that is refused here rather than written.
    """
    out = Path(out)
    with atomic_path(out) as tmp:
        write_clip(clip, tmp)
        problems = validate_clip_file(tmp)
        if problems:
            first = dataclasses.replace(problems[0], path=str(out))
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise UserError(f"{first}{more}; not written: the retargeted clip would not be a valid clip")
    return out


def _decode(value: Any) -> str:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray) and value.shape == ():
        return _decode(value.item())
    return str(value)


def _numeric_keys(group: h5py.Group) -> list[str]:
    return sorted((k for k in group if k.isdigit()), key=int)


def _read_contact_set(group: h5py.Group, names_key: str) -> ContactSet:
    per_object, log_paths = [], []
    for key in _numeric_keys(group):
        g = group[key]
        per_object.append(ContactTrack(g["is_contact"][()], g["points"][()]))
        log_paths.append(_decode(g["log_path"][()]) if "log_path" in g else "")
    names = [_decode(n) for n in group[names_key][()]] if names_key in group else []
    threshold = float(group["contact_threshold"][()]) if "contact_threshold" in group else None
    return ContactSet(names, per_object, threshold, log_paths if any(log_paths) else [])


def _read_free_group(group: h5py.Group) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}

    def visit(name: str, obj: Any) -> None:
        if isinstance(obj, h5py.Dataset):
            out[name] = obj[()]

    group.visititems(visit)
    return out


def _read_meta(group: h5py.Group) -> ClipMeta:
    a = group.attrs
    stages = [
        StageRecord(s["name"], s.get("params", {}), s.get("version", ""), s.get("time", ""))
        for s in json.loads(_decode(a.get("stages", "[]")))
    ]
    fr = a.get("frame_range")
    return ClipMeta(
        schema_version=_decode(a.get("schema_version", "")),
        source_dataset=_decode(a.get("source_dataset", "")),
        sequence_id=_decode(a.get("sequence_id", "")),
        frame_range=(int(fr[0]), int(fr[1])) if fr is not None else None,
        embodiment=_decode(a.get("embodiment", "")),
        stages=stages,
    )


def read_clip(path: str | Path, validate: bool = True) -> Clip:
    """Read a clip file (release or ours).

    With ``validate`` (the default) the file is first checked by :func:`contrack.datasets.validate.validate_clip_file`
    and every violation is raised at once as a :class:`contrack.core.errors.ValidationError`.
    """
    path = Path(path)
    if validate:
        raise_if_invalid(path)
    try:
        with h5py.File(path, "r") as f:
            return _read_open(f, path)
    except (OSError, KeyError, RuntimeError, ValueError, TypeError, IndexError) as exc:  # corrupted, not validated
        raise field_error(
            path, "<file>", f"cannot be read ({exception_line(exc)})", "a complete clip file (truncated?)"
        ) from None


def _read_open(f: h5py.File, path: Path) -> Clip:
    objects = []
    for key in _numeric_keys(f["object_tracks"]):
        g = f["object_tracks"][key]
        objects.append(
            ObjectTrack(
                g["translations"][()],
                g["orientations_xyzw"][()],
                g["vertices"][()],
                g["faces"][()],
                _decode(g["log_path"][()]) if "log_path" in g else "",
            )
        )
    articulations = {}
    for key in f:
        if key.startswith("articulation_"):
            _, i, j = key.split("_")
            articulations[(int(i), int(j))] = f[key][()]
    return Clip(
        qpos=f["qpos"][()],
        base_translation=f["base_translation"][()],
        is_rhand=f["is_rhand"][()],
        fps=f["fps"][()],
        objects=objects,
        urdf_name=[_decode(n) for n in f["urdf_name"][()]] if "urdf_name" in f else [],
        contacts=_read_contact_set(f["contacts"], "segment_names") if "contacts" in f else None,
        link_contacts=_read_contact_set(f["link_contacts"], "link_names") if "link_contacts" in f else None,
        articulations=articulations,
        human=_read_free_group(f["human"]) if "human" in f else {},
        robot=_read_free_group(f["robot"]) if "robot" in f else {},
        meta=_read_meta(f["meta"]) if "meta" in f else None,
        source_path=path,
    )
