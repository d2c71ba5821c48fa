"""Array code written once for two array kinds: numpy (the host, the C physics path) and torch (a device, the
MuJoCo Warp path; docs/warp_physics.md#scoring-on-the-device).

The scoring math (rewards, observations, contacts, state reads, rotations) is written against the names numpy
and torch share (``xp.exp``, ``xp.einsum``, ``xp.stack(..., axis=)``, ``x.reshape``, ``x.sum(axis=)``, ``@``,
indexing) with ``xp = namespace(x)``, and the few operations whose spelling differs go through the helpers
here. For numpy inputs every helper calls exactly the numpy function the code called before it was written
generically, so the C path's numbers are unchanged bit for bit.

Constants (selector matrices, index tables, reference tables) are numpy arrays; :func:`like` gives them as
a tensor on the device and dtype of a torch input (converted once, then cached), and returns them unchanged
for a numpy input. torch is never imported here: a torch input means torch is loaded already.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

Array = Any
"""A numpy array or a torch tensor."""

_CACHE: dict[tuple[int, str, str], tuple[np.ndarray, Any]] = {}


def is_numpy(x: Array) -> bool:
    return isinstance(x, np.ndarray)


def namespace(x: Array) -> Any:
    """``numpy`` for a numpy array (or anything else that is not a tensor), else the ``torch`` module."""
    if isinstance(x, np.ndarray):
        return np
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(x, torch.Tensor):
        return torch
    return np


def _torch_dtype(torch: Any, dtype: Any) -> Any:
    return {
        np.dtype(np.float64): torch.float64,
        np.dtype(np.float32): torch.float32,
        np.dtype(np.bool_): torch.bool,
        np.dtype(np.int64): torch.int64,
    }[np.dtype(dtype)]


def like(x: Array, const: np.ndarray, dtype: Any = None) -> Array:
    """The numpy constant ``const`` as the kind of ``x``: itself for numpy, else a tensor on ``x``'s device
    (float constants in ``x``'s float dtype, or ``dtype``; integer and bool constants keep theirs).

    The tensor is cached under the constant's identity, and the cache keeps the constant alive so that
    identity is never reused: pass long-lived arrays only (module constants, tables an env owns).
    """
    if isinstance(x, np.ndarray):
        return const
    torch = namespace(x)
    if dtype is not None:
        target = _torch_dtype(torch, dtype)
    elif np.issubdtype(const.dtype, np.floating):
        target = x.dtype if x.dtype.is_floating_point else torch.float64
    else:
        target = _torch_dtype(torch, const.dtype)
    key = (id(const), str(x.device), str(target))
    hit = _CACHE.get(key)
    if hit is None:
        hit = (const, torch.as_tensor(np.ascontiguousarray(const), dtype=target, device=x.device))
        _CACHE[key] = hit
    return hit[1]


def astype(x: Array, dtype: Any) -> Array:
    """``x.astype(dtype)`` (numpy dtype) for either kind."""
    if isinstance(x, np.ndarray):
        return x.astype(dtype)
    return x.to(_torch_dtype(namespace(x), dtype))


def copy(x: Array) -> Array:
    return x.copy() if isinstance(x, np.ndarray) else x.clone()


def permute(x: Array, axes: tuple[int, ...]) -> Array:
    """``x.transpose(axes)`` (numpy) / ``x.permute(axes)`` (torch): a view."""
    return x.transpose(axes) if isinstance(x, np.ndarray) else x.permute(axes)


def maximum(x: Array, value: float, inplace: bool = False) -> Array:
    """Element-wise ``max(x, value)`` with a scalar (``np.maximum``), in place when ``inplace``."""
    if isinstance(x, np.ndarray):
        return np.maximum(x, value, out=x) if inplace else np.maximum(x, value)
    return x.clamp_(min=value) if inplace else x.clamp(min=value)


def minimum(x: Array, value: float, inplace: bool = False) -> Array:
    """Element-wise ``min(x, value)`` with a scalar (``np.minimum``), in place when ``inplace``."""
    if isinstance(x, np.ndarray):
        return np.minimum(x, value, out=x) if inplace else np.minimum(x, value)
    return x.clamp_(max=value) if inplace else x.clamp(max=value)


def empty(x: Array, shape: tuple[int, ...], dtype: Any = np.float64) -> Array:
    """An uninitialised array of ``shape`` and numpy ``dtype``, of ``x``'s kind (and device)."""
    if isinstance(x, np.ndarray):
        return np.empty(shape, dtype=dtype)
    torch = namespace(x)
    return torch.empty(shape, dtype=_torch_dtype(torch, dtype), device=x.device)


def zeros(x: Array, shape: tuple[int, ...], dtype: Any = np.float64) -> Array:
    """Zeros of ``shape`` and numpy ``dtype``, of ``x``'s kind (and device)."""
    if isinstance(x, np.ndarray):
        return np.zeros(shape, dtype=dtype)
    torch = namespace(x)
    return torch.zeros(shape, dtype=_torch_dtype(torch, dtype), device=x.device)


def index(x: Array, rows: Any) -> Any:
    """Row selector of ``x``'s kind: a slice stays a slice, an integer array becomes ``x``'s kind of array."""
    if isinstance(rows, slice) or isinstance(x, np.ndarray):
        return rows
    torch = namespace(x)
    return torch.as_tensor(rows, dtype=torch.int64, device=x.device)


def to_numpy(x: Array) -> np.ndarray:
    """A numpy array of ``x`` (a device -> host copy for a tensor; ``x`` itself for numpy)."""
    if isinstance(x, np.ndarray):
        return x
    return x.detach().cpu().numpy()
