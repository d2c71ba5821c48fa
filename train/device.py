"""The learner's device (``--device cpu|cuda|auto``) and moving the env's host arrays onto it.

The policy, its observation normalisers, the rollout storage and the PPO update live on one torch device
(docs/training.md#devices). ``cpu`` is the default and gives exactly the numbers of a seed that the CPU
learner always gave; ``cuda`` needs a CUDA build of torch and a visible GPU (else one line, exit 1);
``auto`` takes CUDA when there is one.

When the physics runs on the CPU (C MuJoCo), one env step makes one batched upload: the env's
observations, rewards and flags are packed into one float32 host array and sent with one copy
(:func:`to_device`), and the actions come back with one copy.
"""

from __future__ import annotations

import numpy as np
import torch

from contrack.core.errors import UserError
from contrack.train.config import DEVICE_CHOICES

__all__ = ["DEVICE_CHOICES", "device_name", "resolve_device", "to_device"]


def resolve_device(name: str) -> torch.device:
    """The torch device of ``--device NAME``; :class:`UserError` for ``cuda`` without a usable GPU."""
    if name == "cpu":
        return torch.device("cpu")
    if name == "auto":
        return torch.device("cuda") if torch.cuda.is_available() else torch.device("cpu")
    if name == "cuda":
        if not torch.cuda.is_available():
            build = f"CUDA {torch.version.cuda}" if torch.version.cuda else "a CPU-only build"
            raise UserError(
                f"--device cuda: no CUDA device is available (torch {torch.__version__}, {build}); "
                "use --device cpu or auto"
            )
        return torch.device("cuda")
    raise UserError(f"--device: {name!r} (expected one of {', '.join(DEVICE_CHOICES)})")


def device_name(device: torch.device) -> str:
    """A readable name: ``cpu``, or ``cuda:0 (NVIDIA H100 80GB HBM3)``."""
    if device.type == "cuda":
        index = device.index if device.index is not None else torch.cuda.current_device()
        return f"cuda:{index} ({torch.cuda.get_device_name(index)})"
    return str(device)


def to_device(arrays: list[np.ndarray], device: torch.device, pack: bool | None = None) -> list[torch.Tensor]:
    """Each host array (n, ...) as a float32 tensor on ``device``, with one host-to-device copy.

    ``pack`` (default: on any device but the CPU) packs them into one contiguous ``(n, sum of widths)``
    block, copied once and split there (views); without it each array is converted on its own (on the CPU
    no copy beyond the float32 cast). Both give the same values.
    """
    if not (device.type != "cpu" if pack is None else pack):
        return [torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)).to(device) for a in arrays]
    n = arrays[0].shape[0]
    flat = [np.asarray(a, dtype=np.float32).reshape(n, -1) for a in arrays]
    block = torch.from_numpy(np.concatenate(flat, axis=1)).to(device)
    out, start = [], 0
    for a, f in zip(arrays, flat):
        out.append(block[:, start : start + f.shape[1]].reshape(a.shape))
        start += f.shape[1]
    return out
