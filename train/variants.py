"""Named training variants: the ablations as config changes, and the method name of a config.

Variants (docs/training.md#ablations; paper Tables "Ablation for adaptive vs. fixed task-style mixing", "... reset
library trick", "... contact prior reward"):

==================  ===============================================
``full``            ConTrack as configured (adaptive w, reset library, contact priors)
``fixed_task``      w = 1
``fixed_equal``     w = 0.5 (fixed 1:1)
``fixed_w=X``       any fixed w
``alpha=X``         adaptive w with target ratio X (the alpha sweep)
``reset_start``     always reset at frame 0 with the reference state
``reset_uniform``   uniform reset frame with the reference state
``no_contact``      contact_reward weight 0
``no_contact_dist`` contact_distance_reward weight 0
==================  ===============================================

:func:`method_name` is the inverse: the name every result of a config carries (``method`` in
``eval.json``, the rows of the ablation and report tables). The study itself is
:mod:`contrack.experiments.ablation`.
"""

from __future__ import annotations

from typing import Any

from contrack.core.errors import UserError
from contrack.train.config import TrainConfig, with_overrides

VARIANTS: dict[str, dict[tuple[str, ...], Any]] = {
    "full": {},
    "fixed_task": {("dual", "mode"): "fixed", ("dual", "fixed_w"): 1.0},
    "fixed_equal": {("dual", "mode"): "fixed", ("dual", "fixed_w"): 0.5},
    "reset_start": {("reset", "reset_mode"): "start"},
    "reset_uniform": {("reset", "reset_mode"): "uniform"},
    "no_contact": {("env", "rewards", "contact_reward"): 0.0},
    "no_contact_dist": {("env", "rewards", "contact_distance_reward"): 0.0},
}


def variant_overrides(name: str) -> dict[tuple[str, ...], Any]:
    """The config changes of a variant name (``fixed_w=X`` for any fixed weight)."""
    if name in VARIANTS:
        return VARIANTS[name]
    if name.startswith("fixed_w="):
        try:
            w = float(name.split("=", 1)[1])
        except ValueError:
            w = float("nan")
        if not 0.0 <= w <= 1.0:
            raise UserError(f"variant {name}: the fixed weight must be a number in [0, 1]")
        return {("dual", "mode"): "fixed", ("dual", "fixed_w"): w}
    if name.startswith("alpha="):
        try:
            a = float(name.split("=", 1)[1])
        except ValueError:
            a = float("nan")
        if not 0.0 < a <= 1.0:
            raise UserError(f"variant {name}: alpha must be a number in (0, 1]")
        return {("dual", "alpha"): a}
    raise UserError(f"unknown variant {name!r} (expected one of {', '.join(VARIANTS)}, fixed_w=X or alpha=X)")


def variant_config(base: TrainConfig, name: str) -> TrainConfig:
    return with_overrides(base, variant_overrides(name))


def method_name(cfg: TrainConfig) -> str:
    """``contrack`` for the full method, the preset's name (``maniptrans``, ``dexmachina``), else the
    ablation variant's name (``+``-joined if several)."""
    if cfg.run.preset != "contrack":
        return cfg.run.preset
    parts = []
    if cfg.dual.mode == "fixed":
        parts.append({1.0: "fixed_task", 0.5: "fixed_equal"}.get(cfg.dual.fixed_w, f"fixed_w={cfg.dual.fixed_w:g}"))
    elif cfg.dual.alpha != TrainConfig().dual.alpha:
        parts.append(f"alpha={cfg.dual.alpha:g}")
    if cfg.reset.reset_mode != "library":
        parts.append(f"reset_{cfg.reset.reset_mode}")
    if cfg.env.rewards.contact_reward == 0.0:
        parts.append("no_contact")
    if cfg.env.rewards.contact_distance_reward == 0.0:
        parts.append("no_contact_dist")
    return "+".join(parts) if parts else "contrack"
