"""How many torch threads the CPU learner's PPO epochs use (docs/training.md#devices).

The epochs are matrix products of 256-row minibatches. On an otherwise idle machine the physics threads
are asleep during the update and two threads run it about 1.3-1.9x faster than one; on a machine whose
cores are busy with other work (a second training, say) the same two threads wait on each other at every
kernel and the update gets several times slower. So the count is best chosen from timings while training
runs, which is only sound where the count cannot change a number. On this project's networks it does not
(the same numbers bit for bit, ``tests/test_learner_threads.py``), but that is a property of the math
library and the shapes: MKL splits some products' sums differently at another thread count (e.g. the
weight gradient of a 6-wide output layer).

:class:`LearnerThreads` either holds a fixed count (``--learner-threads N``) or, with ``0`` (the default),
chooses between one thread and every usable core. Before the first update the learner checks that the
candidates give the same gradients bit for bit on one real minibatch (:meth:`PPO.same_numbers
<contrack.train.ppo.PPO.same_numbers>`); where they do not, it stays on one thread, so a seed's numbers
never depend on timing. Then it tries each count on three updates (the first of each is a warm-up and
not counted: thread pools and per-thread buffers start), keeps the faster by the median of its recent
update times, and every ``reprobe_every`` updates tries the other count once again, so a machine that
becomes busy (or quiet) is followed.

Example::

    threads = LearnerThreads(setting=0, cores=2)
    threads.checked(same_numbers=True)  # PPO.update runs the check itself
    n = threads.next()  # the count for this update
    ...  # run the update on n threads, taking `seconds`
    threads.record(n, seconds)
"""

from __future__ import annotations

import statistics

RECENT = 3
"""Update times kept per thread count (their median decides)."""


class LearnerThreads:
    """The torch thread count of each PPO update: fixed (``setting`` > 0) or timed (``setting`` = 0).

    Attributes:
        candidates: the counts it chooses from (one when fixed or on a one-core machine).
        used: updates run per count so far.
    """

    def __init__(self, setting: int, cores: int, reprobe_every: int = 100):
        if setting < 0 or cores < 1 or reprobe_every < 1:
            raise ValueError(f"LearnerThreads: setting >= 0, cores >= 1, reprobe_every >= 1 (got {setting}, {cores})")
        self.candidates: list[int] = [setting] if setting > 0 else sorted({cores, 1}, reverse=True)
        self.reprobe_every = int(reprobe_every)
        self.used: dict[int, int] = dict.fromkeys(self.candidates, 0)
        self._warm: set[int] = set()  # counts whose first (warm-up) update has run
        self._recent: dict[int, list[float]] = {c: [] for c in self.candidates}
        self._updates = 0
        self._same_numbers: bool | None = None  # the bit-for-bit check of the candidates (None: not yet)

    def needs_check(self) -> bool:
        """Whether the candidates still await the bit-for-bit check (never when the count is fixed)."""
        return not self.fixed and self._same_numbers is None

    def checked(self, same_numbers: bool) -> None:
        """The check's answer: where the counts differ in a single bit, only one thread remains."""
        self._same_numbers = bool(same_numbers)
        if not same_numbers:
            self.candidates = [1]
            self.used = {1: self.used.get(1, 0)}
            self._recent = {1: self._recent.get(1, [])}

    @property
    def fixed(self) -> bool:
        return len(self.candidates) == 1

    def probing(self) -> bool:
        """Whether some candidate still has fewer than two counted timings."""
        return not self.fixed and any(len(self._recent[c]) < 2 for c in self.candidates)

    def best(self) -> int:
        """The count with the lowest median recent update time (the first candidate before any timing)."""
        timed = [c for c in self.candidates if self._recent[c]]
        if not timed:
            return self.candidates[0]
        return min(timed, key=lambda c: statistics.median(self._recent[c]))

    def next(self) -> int:
        """The count for the next update."""
        if self.fixed:
            return self.candidates[0]
        if self.probing():  # a warm-up update and two timed ones per count
            return next(c for c in self.candidates if len(self._recent[c]) < 2)
        best = self.best()
        if self._updates % self.reprobe_every == 0:  # look again at the others, once each
            others = [c for c in self.candidates if c != best]
            return others[(self._updates // self.reprobe_every) % len(others)]
        return best

    def record(self, threads: int, seconds: float) -> None:
        """An update ran on ``threads`` threads in ``seconds``."""
        self._updates += 1
        if threads not in self._recent:
            return
        self.used[threads] += 1
        if threads not in self._warm:  # its first update: pools and buffers starting, not a timing
            self._warm.add(threads)
            return
        recent = self._recent[threads]
        recent.append(float(seconds))
        del recent[:-RECENT]

    def describe(self) -> str:
        """E.g. ``"2"`` (fixed) or ``"auto 2|1: 2 (8 updates), 1 (2 updates)"``."""
        if self._same_numbers is False:
            return "1 (auto: more threads change the numbers on these shapes)"
        if self.fixed:
            return str(self.candidates[0])
        parts = ", ".join(f"{c} ({self.used[c]} updates)" for c in self.candidates)
        return f"auto {'|'.join(map(str, self.candidates))}: {parts}"


__all__ = ["LearnerThreads", "RECENT"]
