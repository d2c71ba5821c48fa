"""Reading pickled data (MANO ``.pkl``, object arrays in ``.npz`` / ``.npy``) without running code from it.

A pickle is a small program: its ``GLOBAL`` / ``STACK_GLOBAL`` instructions name any importable callable
and ``REDUCE`` calls it, so ``pickle.load`` on a file from someone else can run ``os.system``. Every pickle
this project reads goes through this module, which

1. scans the whole pickle first (:func:`pickle_globals`, with :mod:`pickletools`, nothing executed) and
   refuses it with ``PATH: pickle refers to module.name, which a data file must not contain`` when it names
   anything outside :data:`ALLOWED_GLOBALS`, builds a name at load time, or uses the extension registry;
2. then unpickles it with a :class:`pickle.Unpickler` whose ``find_class`` resolves only the same allowlist
   (to our own objects, never by importing the named module).

The allowlist is what real data files reference (GRAB ``.npz``, ARCTIC ``.mano.npy``, the MANO model files
written by Python 2 / numpy 1 with chumpy and scipy, and files written by numpy 2):

* numpy arrays, dtypes and scalars: ``numpy.ndarray``, ``numpy.dtype``, ``_reconstruct`` and ``scalar`` of
  ``numpy.core.multiarray`` (numpy 1; ``numpy._core.multiarray`` in numpy 2, also ``_multiarray_umath``),
  ``numpy.core.numeric._frombuffer`` (protocol 5);
* scipy sparse matrices (``scipy.sparse.csc.csc_matrix``, ``scipy.sparse._csc.csc_matrix``, csr, coo, the
  ``*_array`` classes): resolved to :class:`SparseStandIn`, which keeps the pickled arrays and runs no scipy
  code;
* every chumpy class (``chumpy.ch.Ch``, ``chumpy.reordering.*``, ...): resolved to :class:`ChumpyStandIn`,
  which keeps the pickled attributes (chumpy need not be installed);
* a few builtins the pickle protocols use for plain data: ``set``, ``frozenset``, ``bytes`` and ``bytearray``
  (from bytes or text only), ``complex``, ``slice``, ``object`` (``__builtin__`` in Python 2 files),
  ``collections.OrderedDict``,
  ``copyreg._reconstructor`` restricted to ``object`` bases, ``_codecs.encode`` restricted to latin-1 (how
  protocol 2 stores ``bytes``).

:func:`load_npy` and :func:`load_npz` read numpy files with plain (non-object) arrays parsed directly from
the ``.npy`` header and data (no pickle involved); object arrays are unpickled through the restricted
unpickler, or refused where a format has none (``allow_objects=False``). A file that is not what its name
says (text, HDF5, truncated, corrupted) is one :class:`~contrack.core.errors.UserError` line.
"""

from __future__ import annotations

import codecs
import collections
import io
import math
import os
import pickle
import pickletools
import tokenize
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, cast

import numpy as np

from contrack.core.errors import UserError, exception_line, field_error

# ---------------------------------------------------------------------------------------------------------
# Stand-ins for chumpy and scipy.sparse objects


def _merge_state(state: Any) -> dict[str, Any]:
    """A pickled ``__dict__`` (``(dict, slots)`` pairs merged); anything else is kept under ``x``."""
    if isinstance(state, tuple) and len(state) == 2 and all(s is None or isinstance(s, dict) for s in state):
        return {**(state[0] or {}), **(state[1] or {})}
    return dict(state) if isinstance(state, dict) else {"x": state}


class ChumpyStandIn:
    """Takes the place of any chumpy class while unpickling; keeps the pickled attribute dict."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.__dict__["_args"] = args

    def __setstate__(self, state: Any) -> None:
        self.__dict__.update(_merge_state(state))

    def to_array(self) -> np.ndarray:
        """The array a chumpy ``Ch`` holds (its ``x``); derived chumpy expressions are not evaluated."""
        if "x" in self.__dict__:
            x = self.__dict__["x"]
            return x.to_array() if isinstance(x, ChumpyStandIn) else np.asarray(x)
        raise ValueError(f"a derived chumpy expression, not plain array data (attributes {sorted(self.__dict__)})")


class SparseStandIn:
    """Takes the place of a scipy sparse matrix class while unpickling (robust across scipy versions)."""

    format = "csc"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __setstate__(self, state: Any) -> None:
        self.__dict__.update(_merge_state(state))

    def to_array(self) -> np.ndarray:
        """The dense matrix; ValueError when the pickled state lacks the arrays of its format."""
        import scipy.sparse as sp

        d = self.__dict__
        try:
            raw_shape = d.get("_shape", d.get("shape"))
            if raw_shape is None:
                raise KeyError("_shape")
            shape = tuple(int(n) for n in raw_shape)
            if self.format == "coo":
                coords = d.get("coords", (None, None))
                row, col = d.get("row", coords[0]), d.get("col", coords[1])
                return sp.coo_matrix((d["data"], (row, col)), shape=shape).toarray()
            cls = sp.csr_matrix if self.format == "csr" else sp.csc_matrix
            return cls((d["data"], d["indices"], d["indptr"]), shape=shape).toarray()
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise ValueError(f"a {self.format} sparse matrix without readable data ({exception_line(exc)})") from None


_SPARSE_CLASSES = {fmt: type(f"Sparse_{fmt}", (SparseStandIn,), {"format": fmt}) for fmt in ("csc", "csr", "coo")}
_SPARSE_MODULES = {"scipy.sparse"} | {f"scipy.sparse.{p}{fmt}" for p in ("", "_") for fmt in ("csc", "csr", "coo")}


def plain_value(value: Any) -> Any:
    """A stand-in as its numpy array (ValueError for a chumpy expression); anything else unchanged."""
    if isinstance(value, (ChumpyStandIn, SparseStandIn)):
        return value.to_array()
    return value


# ---------------------------------------------------------------------------------------------------------
# The allowlist


def _latin1_encode(text: Any, encoding: str = "latin1") -> bytes:
    """``_codecs.encode`` as pickle protocol 2 uses it for ``bytes``: latin-1 only."""
    if not isinstance(text, str) or codecs.lookup(encoding).name != "iso8859-1":
        raise pickle.UnpicklingError(f"_codecs.encode with {encoding!r} (only latin-1 bytes are data)")
    return text.encode("latin-1")


def _bytes_of(kind: type) -> Any:
    """``bytes`` / ``bytearray`` as the pickle protocols call them (empty, or from bytes / latin-1 text);
    an integer size (a memory bomb) is refused."""

    def make(source: Any = b"", encoding: str | None = None) -> Any:
        if not isinstance(source, (bytes, bytearray, str)) or (isinstance(source, str) and encoding is None):
            raise pickle.UnpicklingError(f"{kind.__name__}({type(source).__name__}) (only bytes or text are data)")
        return kind(source, encoding) if isinstance(source, str) else kind(source)

    make.__name__ = kind.__name__
    return make


def _reconstructor(cls: type, base: type, state: Any) -> Any:
    """``copyreg._reconstructor`` (protocol 0/1 objects) for ``object`` bases only."""
    if base is not object:
        raise pickle.UnpicklingError(f"copyreg._reconstructor with base {getattr(base, '__name__', base)!r}")
    return object.__new__(cls)


def _numpy_function(module: str, name: str) -> Any:
    for candidate in (module, module.replace("numpy._core", "numpy.core")):
        try:
            return getattr(__import__(candidate, fromlist=[name]), name)
        except (ImportError, AttributeError):
            continue
    return None


def _numpy_globals() -> dict[tuple[str, str], Any]:
    table: dict[tuple[str, str], Any] = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype}
    for module in ("numpy._core.multiarray", "numpy._core._multiarray_umath"):
        for name in ("_reconstruct", "scalar"):
            table[(module, name)] = _numpy_function(module, name)
    table[("numpy._core.numeric", "_frombuffer")] = _numpy_function("numpy._core.numeric", "_frombuffer")
    return {k: v for k, v in table.items() if v is not None}


ALLOWED_GLOBALS: dict[tuple[str, str], Any] = {
    **_numpy_globals(),
    **{("builtins", b.__name__): b for b in (set, frozenset, complex, slice, object)},
    ("builtins", "bytes"): _bytes_of(bytes),
    ("builtins", "bytearray"): _bytes_of(bytearray),
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("copyreg", "_reconstructor"): _reconstructor,
    ("_codecs", "encode"): _latin1_encode,
}
"""``(module, name)`` -> the object it resolves to (numpy 1 ``numpy.core`` names and Python 2 module names
are mapped onto these first; chumpy and scipy.sparse classes resolve to the stand-ins)."""

_PY2_MODULES = {"__builtin__": "builtins", "copy_reg": "copyreg"}


def resolve_global(module: str, name: str) -> Any | None:
    """What ``module.name`` resolves to when unpickling data, or None when a data file must not name it."""
    module = _PY2_MODULES.get(module, module)
    if module == "numpy.core" or module.startswith("numpy.core."):  # numpy < 2 names
        module = "numpy._core" + module[len("numpy.core") :]
    if (module == "chumpy" or module.startswith("chumpy.")) and name.isidentifier():
        return ChumpyStandIn
    if module in _SPARSE_MODULES:
        fmt, _, kind = name.partition("_")
        if fmt in _SPARSE_CLASSES and kind in ("matrix", "array"):
            return _SPARSE_CLASSES[fmt]
        return None
    return ALLOWED_GLOBALS.get((module, name))


def data_global_allowed(module: str, name: str) -> bool:
    """Whether a data file's pickle may refer to ``module.name`` (:func:`resolve_global` knows it)."""
    return resolve_global(module, name) is not None


# ---------------------------------------------------------------------------------------------------------
# Scanning and loading


class _Refused(Exception):
    """A global outside the allowlist (or one the scan cannot name)."""

    def __init__(self, what: str):
        super().__init__(what)
        self.what = what


_STRING_OPS = {"STRING", "BINSTRING", "SHORT_BINSTRING", "UNICODE", "BINUNICODE", "SHORT_BINUNICODE", "BINUNICODE8"}
_GET_OPS = {"GET", "BINGET", "LONG_BINGET"}
_PUT_OPS = {"PUT", "BINPUT", "LONG_BINPUT"}


def pickle_globals(data: bytes) -> list[tuple[str, str]]:
    """Every ``(module, name)`` the pickle ``data`` refers to, found without executing it.

    Follows the strings pushed (directly or from the memo) before each ``STACK_GLOBAL``; a ``STACK_GLOBAL``
    whose operands are not such strings, or an extension-registry opcode, raises :class:`_Refused`
    (the standard pickler never writes either for data). ValueError for a malformed pickle.
    """
    found: list[tuple[str, str]] = []
    memo: dict[int, str | None] = {}
    tail: list[str | None] = []  # the values pushed since the last opcode we do not follow (None: not a string)
    for op, arg, _pos in pickletools.genops(data):
        name = op.name
        if name in _STRING_OPS:
            tail.append(arg if isinstance(arg, str) else None)
        elif name in _GET_OPS:
            tail.append(memo.get(cast(int, arg)))  # GET / PUT opcodes carry an int memo index
        elif name == "MEMOIZE":
            memo[len(memo)] = tail[-1] if tail else None
        elif name in _PUT_OPS:
            memo[cast(int, arg)] = tail[-1] if tail else None
        elif name in ("PROTO", "FRAME"):
            pass
        elif name in ("GLOBAL", "INST"):
            module, _, attr = str(arg).partition(" ")
            found.append((module, attr))
            tail = [None]
        elif name == "STACK_GLOBAL":
            if len(tail) < 2 or not (isinstance(tail[-2], str) and isinstance(tail[-1], str)):
                raise _Refused("a global named at load time")
            found.append((tail[-2], tail[-1]))
            tail = [None]
        elif name.startswith("EXT"):
            raise _Refused("the copyreg extension registry")
        else:
            tail = [None]
    return found


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        obj = resolve_global(module, name)
        if obj is None:
            raise _Refused(f"{module}.{name}")
        return obj

    def persistent_load(self, pid: Any) -> Any:
        raise _Refused("a persistent id")


def refusal(path: str | Path, what: str) -> UserError:
    """The one-line error for a pickle that names ``what``."""
    return UserError(f"{path}: pickle refers to {what}, which a data file must not contain")


def first_unlisted(data: bytes, allowed: Callable[[str, str], bool]) -> str | None:
    """The first thing the pickle ``data`` refers to that ``allowed(module, name)`` rejects (``module.name``,
    or a description such as "a global named at load time"), or None; found by :func:`pickle_globals`,
    nothing executed. ValueError / EOFError / UnicodeDecodeError for data that is not a whole pickle.

    The one scan behind every pickle this project reads: data files (:func:`check_pickle`, with
    :data:`ALLOWED_GLOBALS`) and training checkpoints (their own allowlist, ``train/checkpoint.py``).
    """
    try:
        refs = pickle_globals(data)
    except _Refused as exc:
        return exc.what
    for module, name in refs:
        if not allowed(module, name):
            return f"{module}.{name}"
    return None


def check_pickle(data: bytes, path: str | Path, expected: str = "a data pickle", field: str = "file") -> None:
    """Refuse ``data`` (UserError) when it names anything outside the allowlist or is not a pickle."""
    try:
        what = first_unlisted(data, data_global_allowed)
    except (ValueError, EOFError, UnicodeDecodeError) as exc:
        kind = describe_content(data[:64])
        problem = "truncated or corrupted pickle" if kind == "a pickle" else f"{kind}, not a pickle"
        raise field_error(path, field, f"{problem} ({exception_line(exc)})", expected) from None
    if what is not None:
        raise refusal(path, what)


def loads(data: bytes, path: str | Path, expected: str = "a data pickle", field: str = "file") -> Any:
    """Unpickle ``data`` after :func:`check_pickle`, through the restricted unpickler (latin-1 for Python 2).

    ``path`` names the file in messages (a refusal reads ``PATH: pickle refers to ...``), ``field`` the
    part of it (an ``.npz`` member) in other errors.
    """
    check_pickle(data, path, expected, field)
    try:
        return _RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except _Refused as exc:
        raise refusal(path, exc.what) from None
    except Exception as exc:  # noqa: BLE001 - only allowlisted constructors ran; any failure is bad data
        raise field_error(path, field, f"cannot unpickle ({exception_line(exc)})", expected) from None


def load_pickle(path: str | Path, expected: str = "a data pickle") -> Any:
    """Read and unpickle the file at ``path`` (see :func:`loads`)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise field_error(path, "file", f"cannot read ({exc.strerror or exc})", expected) from None
    if not data or data.startswith((_HDF5_MAGIC, _NPY_MAGIC, b"PK")):
        raise field_error(path, "file", f"{describe_content(data[:64])}, not a pickle", expected)
    return loads(data, path, expected)


# ---------------------------------------------------------------------------------------------------------
# numpy files

_NPY_MAGIC = b"\x93NUMPY"
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def describe_content(head: bytes) -> str:
    """A few words on what a file starting with ``head`` is (for "not a numpy file" messages)."""
    if not head:
        return "an empty file"
    if head.startswith(_HDF5_MAGIC):
        return "an HDF5 file"
    if head.startswith(_NPY_MAGIC):
        return "a numpy .npy array"
    if head.startswith(b"PK"):
        return "a zip archive"
    if head.startswith(b"\x80"):
        return "a pickle"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = ""
    if text and all(c.isprintable() or c in "\t\r\n" for c in text):
        return "a text file"
    return f"an unknown format (starts with bytes {head[:8].hex(' ')})"


def _read_npy(fh: IO[bytes], size: int, path: Path, field: str, allow_objects: bool, expected: str) -> np.ndarray:
    """One ``.npy`` stream of ``size`` bytes: header, then raw data or a pickle (restricted)."""
    fmt = np.lib.format
    try:
        version = fmt.read_magic(fh)
        if version not in ((1, 0), (2, 0), (3, 0)):
            raise ValueError(f".npy format version {version[0]}.{version[1]} (numpy writes 1.0 to 3.0)")
        read_header = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
        shape, fortran, dtype = read_header(fh)
    except (ValueError, SyntaxError, tokenize.TokenError) as exc:  # numpy parses the header as Python literals
        raise field_error(path, field, f"not a readable .npy header ({exception_line(exc)})", expected) from None
    rest = fh.read()
    if dtype.hasobject:
        if not allow_objects:
            raise field_error(path, field, "holds pickled Python objects (an object array)", expected)
        arr = loads(rest, path, expected, field)
        if not isinstance(arr, np.ndarray):
            raise field_error(path, field, f"pickle holds a {type(arr).__name__}", f"{expected} (a pickled array)")
        return arr
    count = math.prod(shape)
    nbytes = count * dtype.itemsize
    if nbytes > size or len(rest) < nbytes:
        raise field_error(
            path, field, f"truncated: {len(rest)} bytes of data for shape {tuple(shape)} {dtype}", expected
        )
    if nbytes == 0:
        return np.zeros(shape, dtype=dtype)
    arr = np.frombuffer(bytearray(rest[:nbytes]), dtype=dtype, count=count)
    return arr.reshape(shape[::-1]).transpose() if fortran else arr.reshape(shape)


_READ_ERRORS = (
    ValueError,
    OSError,
    EOFError,
    zipfile.BadZipFile,
    zlib.error,
    NotImplementedError,
    OverflowError,
    MemoryError,
)


def load_npy(path: str | Path, *, allow_objects: bool = True, expected: str = "a numpy .npy file") -> np.ndarray:
    """The array in a ``.npy`` file; object arrays through the restricted unpickler (or refused)."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            head = fh.read(8)
            if not head.startswith(_NPY_MAGIC):
                raise field_error(path, "file", f"{describe_content(head)}, not a numpy .npy array", expected)
            fh.seek(0)
            return _read_npy(fh, os.fstat(fh.fileno()).st_size, path, "file", allow_objects, expected)
    except UserError:
        raise
    except _READ_ERRORS as exc:
        raise field_error(path, "file", f"cannot read ({exception_line(exc)})", expected) from None


def load_npz(
    path: str | Path, *, allow_objects: bool = True, expected: str = "a numpy .npz file"
) -> dict[str, np.ndarray]:
    """Every array of a ``.npz`` archive by name (numpy ``savez``); object arrays as in :func:`load_npy`."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            head = fh.read(8)
        if not head.startswith(b"PK"):
            raise field_error(path, "file", f"{describe_content(head)}, not a numpy .npz archive", expected)
        out: dict[str, np.ndarray] = {}
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    raise field_error(path, info.filename, "not a .npy member", expected)
                key = info.filename[: -len(".npy")]
                with zf.open(info) as member:
                    out[key] = _read_npy(member, info.file_size, path, key, allow_objects, expected)
        return out
    except UserError:
        raise
    except _READ_ERRORS as exc:
        raise field_error(path, "file", f"cannot read ({exception_line(exc)})", expected) from None


def _check_writable(value: np.ndarray, path: Path) -> None:
    """Refuse (ValueError) an object array whose pickle :func:`loads` would refuse: a writer makes only
    files this module reads back."""
    if value.dtype.hasobject:
        what = first_unlisted(pickle.dumps(value, protocol=3), data_global_allowed)
        if what is not None:
            raise ValueError(f"{path}: an object array referring to {what} would not be readable data")


def save_npy(path: str | Path, value: Any) -> None:
    """Write ``value`` as a ``.npy`` file; an object array (e.g. ARCTIC's pickled dict layout) only when
    its pickle refers to nothing but :data:`ALLOWED_GLOBALS` (checked before writing)."""
    path = Path(path)
    array = np.asanyarray(value)
    _check_writable(array, path)
    # a write: the pickle in it names only what the restricted reader (load_npy) resolves
    np.save(path, array, allow_pickle=array.dtype.hasobject)


def save_npz(path: str | Path, **arrays: Any) -> None:
    """Write a compressed ``.npz``; object members (GRAB's 0-d dict arrays) as in :func:`save_npy`."""
    path = Path(path)
    values = {k: np.asanyarray(v) for k, v in arrays.items()}
    for key, value in values.items():
        _check_writable(value, path / key)
    np.savez_compressed(path, allow_pickle=any(v.dtype.hasobject for v in values.values()), **values)


def unwrap(value: Any) -> Any:
    """A 0-d object array's element (how GRAB / ARCTIC store dicts); anything else unchanged."""
    if isinstance(value, np.ndarray) and value.dtype == object and value.ndim == 0:
        return value.item()
    return value


__all__ = [
    "ALLOWED_GLOBALS",
    "ChumpyStandIn",
    "SparseStandIn",
    "check_pickle",
    "describe_content",
    "first_unlisted",
    "load_npy",
    "load_npz",
    "load_pickle",
    "loads",
    "pickle_globals",
    "plain_value",
    "refusal",
    "resolve_global",
    "unwrap",
]
