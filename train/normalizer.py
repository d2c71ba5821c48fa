"""Running mean / variance observation normaliser (updated every env step, stored in checkpoints).

Statistics are kept in float64 over every sample seen (Chan et al.'s parallel update), and applied as
``(x - mean) / (std + eps)`` with ``eps`` 0.01 (release, docs/training.md#networks). The normaliser is a
``torch.nn.Module`` with buffers, so it travels inside the policy's ``state_dict`` and an exported policy
carries it.
"""

from __future__ import annotations

import torch
from torch import nn


class RunningNormalizer(nn.Module):
    """Per-feature running mean and variance over all samples seen.

    Args:
        dim: feature size.
        eps: added to the standard deviation when normalising.
        enabled: when False, :meth:`forward` is the identity and :meth:`update` does nothing.
    """

    mean: torch.Tensor  # buffers (registered in __init__)
    var: torch.Tensor
    count: torch.Tensor

    def __init__(self, dim: int, eps: float = 0.01, enabled: bool = True):
        super().__init__()
        self.eps = float(eps)
        self.enabled = bool(enabled)
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold a batch ``x`` (n, dim) into the statistics."""
        if not self.enabled or x.shape[0] == 0:
            return
        x = x.to(torch.float64)
        n = float(x.shape[0])
        batch_mean = x.mean(0)
        batch_var = x.var(0, unbiased=False)
        total = self.count + n
        delta = batch_mean - self.mean
        new_mean = self.mean + delta * (n / total)
        m2 = self.var * self.count + batch_var * n + delta.square() * (self.count * n / total)
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise ``x`` (..., dim); returns float32."""
        if not self.enabled:
            return x.to(torch.float32)
        std = self.var.sqrt() + self.eps
        return ((x.to(torch.float64) - self.mean) / std).to(torch.float32)
