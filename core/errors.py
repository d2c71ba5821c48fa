"""Errors the command line reports as one clear line (no traceback).

Every stage raises :class:`UserError` (or a subclass) for problems with the user's input: a missing file,
a field with the wrong shape, an out-of-range flag. The message names the file, the field and what was
expected, e.g. ``clip.h5: qpos: shape (10, 2, 18) (expected (T, H, 19))``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


class UserError(Exception):
    """A problem with the user's input. The CLI prints ``error: <message>`` and exits with code 1."""


@dataclass(frozen=True)
class Violation:
    """One problem found while validating a file: ``path: field: problem (expected ...)``."""

    path: str
    field: str
    problem: str
    expected: str = ""

    def __str__(self) -> str:
        tail = f" (expected {self.expected})" if self.expected else ""
        return f"{self.path}: {self.field}: {self.problem}{tail}"


class ValidationError(UserError):
    """A file failed validation; carries every violation found, not only the first."""

    def __init__(self, violations: list[Violation]):
        self.violations = list(violations)
        super().__init__("\n".join(str(v) for v in self.violations))


def field_error(path: str | Path, field: str, problem: str, expected: str = "") -> UserError:
    """Build a :class:`UserError` whose message has the ``path: field: problem (expected ...)`` form."""
    return UserError(str(Violation(str(path), field, problem, expected)))


class Interrupted(Exception):
    """A command stopped by a signal after saving what it needs to continue.

    The CLI prints the message (one line: what was saved and how to continue) and exits with
    ``exit_code`` (128 + the signal number: 130 for SIGINT, 143 for SIGTERM).
    """

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = int(exit_code)


def exception_line(exc: BaseException, limit: int = 300) -> str:
    """``ExcType: message`` of a library exception on one line (whitespace collapsed, at most ``limit`` chars)."""
    text = " ".join(f"{exc.__class__.__name__}: {exc}".split())
    return text if len(text) <= limit else text[: limit - 3] + "..."
