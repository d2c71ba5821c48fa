"""Adam over a module's parameters held in one flat buffer: the arithmetic of ``torch.optim.Adam``, per
element, in a handful of kernel calls instead of about ten per parameter tensor.

:class:`FlatAdam` makes every parameter a view of one contiguous buffer and steps one Adam over that
buffer; each step it gathers the parameters' gradients into the buffer's gradient (one copy). Adam's
update is element-wise and all parameters share the step count, so the result is bit-identical to Adam
over the separate tensors (the PPO update's pinned numbers do not move). Its :meth:`FlatAdam.state_dict`
is in the per-tensor layout of ``torch.optim.Adam(params)`` (state per parameter index), so checkpoints
stay interchangeable with that optimiser's.

The parameters must keep their storage afterwards: move the module to its device first, and copy into the
parameters (``load_state_dict``) rather than replacing them.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch

STATE_BUFFERS = ("exp_avg", "exp_avg_sq")


class FlatAdam:
    """Adam (``lr``, torch's other defaults) over ``params`` held in one flat buffer.

    Attributes:
        params: the parameters (views of the buffer), in the order given.
        optimizer: the ``torch.optim.Adam`` over the buffer (its ``param_groups`` set the learning rate).
    """

    def __init__(self, params: Iterable[torch.nn.Parameter], lr: float):
        self.params = list(params)
        flat = torch.cat([p.detach().reshape(-1) for p in self.params])
        self._slices: list[slice] = []
        start = 0
        for p in self.params:
            self._slices.append(slice(start, start + p.numel()))
            p.data = flat[self._slices[-1]].view_as(p)
            start += p.numel()
        self.flat = torch.nn.Parameter(flat)  # the same storage as the parameters' views
        self.optimizer = torch.optim.Adam([self.flat], lr=lr, foreach=False)

    @property
    def param_groups(self) -> list[dict[str, Any]]:
        return self.optimizer.param_groups

    def zero_grad(self) -> None:
        """Drop every gradient (the next backward allocates them afresh)."""
        for p in self.params:
            p.grad = None
        self.flat.grad = None

    def step(self) -> None:
        """One Adam step from the parameters' current gradients (every parameter must have one)."""
        grads = [p.grad for p in self.params]
        if any(g is None for g in grads):
            raise RuntimeError("FlatAdam.step: a parameter has no gradient (it did not enter the loss)")
        self.flat.grad = torch.cat([g.reshape(-1) for g in grads if g is not None])
        self.optimizer.step()

    def state_dict(self) -> dict[str, Any]:
        """The state in ``torch.optim.Adam(params).state_dict()``'s per-parameter layout."""
        sd = self.optimizer.state_dict()
        group = {k: v for k, v in sd["param_groups"][0].items() if k != "params"}
        group["params"] = list(range(len(self.params)))
        state: dict[int, dict[str, torch.Tensor]] = {}
        flat_state = sd["state"].get(0)
        if flat_state:
            for i, (p, sl) in enumerate(zip(self.params, self._slices)):
                state[i] = {"step": flat_state["step"].clone()}
                state[i].update({k: flat_state[k][sl].view_as(p).clone() for k in STATE_BUFFERS})
        return {"state": state, "param_groups": [group]}

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` (or ``torch.optim.Adam(params)``'s, the same layout)."""
        groups = sd["param_groups"]
        if len(groups) != 1 or len(groups[0]["params"]) != len(self.params):
            raise ValueError(f"optimizer state for {len(groups[0]['params'])} parameters, not {len(self.params)}")
        group = {**groups[0], "params": [0]}
        state = sd["state"]
        flat_state = {}
        if state:
            ids = groups[0]["params"]
            flat_state[0] = {"step": state[ids[0]]["step"].clone()}
            for k in STATE_BUFFERS:
                flat_state[0][k] = torch.cat([state[i][k].reshape(-1) for i in ids]).to(self.flat.device)
        self.optimizer.load_state_dict({"state": flat_state, "param_groups": [group]})
