"""Value types for command-line flags, shared by every ``contrack`` command.

``argparse``'s plain ``type=float`` accepts ``nan`` and ``inf``, which then fail deep inside a stage (an
``arange`` of NaN length, an optimiser refusing its learning rate). Every float flag uses
:func:`finite_float` instead, or a ranged variant from :func:`float_range`; a bad value is an argparse
error naming the flag, e.g. ``contrack export-real: error: argument --period: 'nan' is not a finite
number``. :func:`port` checks TCP ports (1-65535).

Example:
    >>> parser.add_argument("--period", type=POSITIVE_FLOAT)   # doctest: +SKIP
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def parse_finite(text: str) -> float:
    """``text`` as a finite float; :class:`ValueError` (with a one-line reason) otherwise."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"'{text}' is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"'{text}' is not a finite number")
    return value


def finite_float(text: str) -> float:
    """argparse type: a finite float (no ``nan``, ``inf``)."""
    try:
        return parse_finite(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def float_range(
    low: float | None = None, high: float | None = None, *, low_open: bool = False
) -> Callable[[str], float]:
    """argparse type: a finite float in ``[low, high]`` (``(low, high]`` with ``low_open``); None = unbounded."""
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        parts.append(f"<= {high:g}")
    expected = " and ".join(parts)

    def parse(text: str) -> float:
        value = finite_float(text)
        too_low = low is not None and (value <= low if low_open else value < low)
        if too_low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"{text} (expected a number {expected})")
        return value

    parse.__name__ = "finite_float"
    return parse


POSITIVE_FLOAT = float_range(0.0, low_open=True)
"""argparse type: a finite float > 0."""
NON_NEGATIVE_FLOAT = float_range(0.0)
"""argparse type: a finite float >= 0."""


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not an integer (expected 1 or more)") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} (expected an integer >= 1)")
    return value


POSITIVE_INT = positive_int
"""argparse type: an integer >= 1."""


def port(text: str) -> int:
    """argparse type: a TCP port number, 1-65535."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a port number (expected an integer 1-65535)") from None
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"{value} (expected a port number 1-65535)")
    return value


__all__ = [
    "NON_NEGATIVE_FLOAT",
    "POSITIVE_FLOAT",
    "POSITIVE_INT",
    "positive_int",
    "finite_float",
    "float_range",
    "parse_finite",
    "port",
]
