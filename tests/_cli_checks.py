"""Checks shared by the command-line tests."""

from __future__ import annotations


def one_line_error(capfd, *parts: str) -> str:
    """The captured stderr is one ``error: ...`` line containing every one of ``parts``; return it."""
    err = capfd.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    for part in parts:
        assert part in err, err
    return err
