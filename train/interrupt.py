"""Stopping a training run on SIGINT / SIGTERM without losing work.

The first signal lets the update under way finish; the trainer then saves its checkpoint and raises
:class:`TrainingInterrupted`, which says how far it got (the CLI exits 130 / 143 with the command that
resumes). A second signal abandons the update at once (:class:`Abandoned`); the last checkpoint on disk
stays, checkpoint writes being atomic.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from pathlib import Path
from typing import Any

from contrack.core.errors import Interrupted


class TrainingInterrupted(Interrupted):
    """Training stopped by SIGINT / SIGTERM; ``saved_update`` is the update of the checkpoint on disk (None: none)."""

    def __init__(self, signum: int, update: int, target: int, saved_update: int | None, checkpoint: Path):
        self.signum, self.update, self.target, self.saved_update = signum, update, target, saved_update
        saved = (
            "no checkpoint was written" if saved_update is None else f"checkpoint {checkpoint} at update {saved_update}"
        )
        super().__init__(
            f"interrupted by {signal.Signals(signum).name} at update {update} of {target}; {saved}", 128 + signum
        )

    def with_hint(self, resume: str, restart: str) -> Interrupted:
        """The same stop with the command that continues it (``restart`` when nothing was saved)."""
        how = f"resume with: {resume}" if self.saved_update is not None else f"start it again with: {restart}"
        return Interrupted(f"{self}; {how}", self.exit_code)


class Abandoned(BaseException):
    """Raised by the second stop signal wherever training is."""

    def __init__(self, signum: int):
        self.signum = signum


class StopSignals:
    """SIGINT / SIGTERM while training (main thread only): the first sets :attr:`signum`, the loop then
    finishes the update, saves and stops; a second raises :class:`Abandoned`. Old handlers come back on exit."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, enabled: bool):
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        if self.enabled:
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._old.items():
            signal.signal(s, handler)
        self._old.clear()

    def _handle(self, signum: int, frame: object) -> None:
        if self.signum is not None:
            raise Abandoned(signum)
        self.signum = signum
        message = (
            f"{signal.Signals(signum).name}: finishing this update, then saving the checkpoint "
            "(send it again to stop at once; the last checkpoint stays)\n"
        )
        with contextlib.suppress(OSError):  # an unbuffered write: a print could re-enter a stream being written
            os.write(2, message.encode())
