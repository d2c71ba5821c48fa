"""Run independent tasks (one per clip, or per clip x seed) on local processes or on Ray.

:func:`run_tasks` hands each :class:`Task` to a worker and calls ``on_done`` in the calling process as each
one finishes, in the order they finish, so the caller (the only writer of the dataset index) can record
the result at once. A task that raises is not an error of the batch: the worker turns the exception into
one line (:class:`Outcome` ``ok=False``) and the other tasks go on.

* ``workers=N`` (default :func:`usable_cores`): a pool of N spawned processes, kept for the next batch of
  the same process (N = 1: the tasks run in the calling process, one after the other).
* ``ray=ADDRESS`` (``"auto"``, ``"ray://host:10001"``, ``"host:6379"``) connects to a running Ray cluster;
  ``ray=""`` starts a local Ray with ``workers`` CPUs (docs/datasets.md#parallel). Each task asks for
  ``threads`` CPUs.

Every task runs with ``threads`` threads (default: the usable cores / workers, at least 1): the
``OMP/MKL/OPENBLAS`` variables are set before the stage's libraries are imported in a worker, torch's
intra-op threads are set before each task, and the task gets ``threads`` as its argument to pass to the
physics (``env.sim.nthread``), so N workers never start N x cores threads.
"""

from __future__ import annotations

import atexit
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context
from typing import Any

from contrack.core.cores import usable_cores
from contrack.core.errors import UserError

THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")
"""Thread-count variables of the numeric libraries, set in every worker."""


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(*args, threads=threads)`` in a worker; ``key`` names it in the results."""

    key: str
    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()


@dataclass
class Outcome:
    """What came back from a task: its value, or the one-line error; wall seconds in the worker."""

    key: str
    ok: bool
    value: Any = None
    error: str = ""
    seconds: float = 0.0
    worker: int = 0  # the worker's process id
    raised: bool = False  # the task raised (its input or settings), rather than its worker being lost


@dataclass(frozen=True)
class Parallel:
    """Where tasks run: ``workers`` local processes (None: :func:`usable_cores`), or Ray (``ray``: a cluster
    address, ``""`` a local Ray); ``progress``: a progress bar on stderr."""

    workers: int | None = None
    ray: str | None = None
    progress: bool = True


@dataclass
class Counts:
    """Progress of a batch: finished ok, skipped (up to date, never sent), failed."""

    done: int = 0
    skipped: int = 0
    failed: int = 0
    seconds: float = 0.0
    failures: list[tuple[str, str]] = field(default_factory=list)

    def with_earlier_failures(self, failures: list[tuple[str, str]]) -> Counts:
        """These counts with ``failures`` (skipped: failed before on the same inputs) counted as failed."""
        self.skipped -= len(failures)
        self.failed += len(failures)
        self.failures = [*failures, *self.failures]
        return self


def threads_per_worker(workers: int) -> int:
    """Threads each of ``workers`` workers may use without oversubscribing the usable cores."""
    return max(1, usable_cores() // max(1, workers))


def limit_threads(threads: int) -> None:
    """Set the numeric libraries' thread counts in this process (variables, and torch when loaded)."""
    for name in THREAD_VARIABLES:
        os.environ[name] = str(threads)
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != threads:
        torch.set_num_threads(threads)


def _error_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    message = text[0] if text else ""
    if isinstance(exc, UserError):
        return message or type(exc).__name__
    return f"{type(exc).__name__}: {message}" if message else type(exc).__name__


def execute(task: Task, threads: int, limit: bool = True) -> Outcome:
    """Run ``task`` here (in a worker) with ``threads`` threads; an exception becomes a failed outcome.

    ``limit=False`` (one worker: the tasks run in the calling process) leaves this process's thread settings
    as they are.
    """
    if limit:
        limit_threads(threads)
    t0 = time.perf_counter()
    try:
        value = task.fn(*task.args, threads=threads)
    except Exception as exc:  # noqa: BLE001 - a failing clip is recorded with its message; the batch goes on
        seconds = time.perf_counter() - t0
        return Outcome(task.key, False, error=_error_line(exc), seconds=seconds, worker=os.getpid(), raised=True)
    return Outcome(task.key, True, value=value, seconds=time.perf_counter() - t0, worker=os.getpid())


def _progress(total: int, skipped: int, enabled: bool, desc: str):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=skipped, desc=desc, unit="task", dynamic_ncols=True, file=sys.stderr)


def run_tasks(
    tasks: Sequence[Task],
    on_done: Callable[[Outcome], None],
    parallel: Parallel | None = None,
    *,
    skipped: int = 0,
    desc: str = "batch",
) -> Counts:
    """Run ``tasks`` as ``parallel`` says (default: local processes on every usable core), calling
    ``on_done`` here as each finishes; the counts at the end.

    ``skipped`` tasks (already up to date, not in ``tasks``) count toward the bar's total.
    """
    parallel = parallel or Parallel()
    workers = max(1, parallel.workers or usable_cores())
    threads = threads_per_worker(workers)
    counts = Counts(skipped=skipped)
    bar = _progress(len(tasks) + skipped, skipped, parallel.progress, desc)
    t0 = time.perf_counter()

    def finished(outcome: Outcome) -> None:
        if outcome.ok:
            counts.done += 1
        else:
            counts.failed += 1
            counts.failures.append((outcome.key, outcome.error))
        on_done(outcome)
        if bar is not None:
            bar.set_postfix_str(f"done {counts.done} skipped {counts.skipped} failed {counts.failed}", refresh=False)
            bar.update(1)

    try:
        if not tasks:
            pass
        elif parallel.ray is not None:
            _run_ray(tasks, finished, parallel.ray, workers, threads)
        elif workers == 1:
            for task in tasks:  # in this process, one after the other
                finished(execute(task, threads, limit=False))
        else:
            _run_local(tasks, finished, workers, threads)
    finally:
        if bar is not None:
            bar.close()
    counts.seconds = time.perf_counter() - t0
    return counts


def _init_worker(threads: int) -> None:
    limit_threads(threads)


_POOLS: dict[tuple[int, int], ProcessPoolExecutor] = {}


def _pool(workers: int, threads: int) -> ProcessPoolExecutor:
    """The process pool of ``workers`` x ``threads``, kept for the next batch of this process (the workers'
    imports are paid once: retarget then contacts reuse them)."""
    pool = _POOLS.get((workers, threads))
    if pool is None:
        # spawn: fresh interpreters (no threads or locks inherited from this process, and the thread-count
        # variables are set before the numeric libraries load), as Ray's workers are
        pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=get_context("spawn"), initializer=_init_worker, initargs=(threads,)
        )
        _POOLS[(workers, threads)] = pool
    return pool


def shutdown_pools() -> None:
    """Stop the kept worker processes (also done at exit)."""
    while _POOLS:
        _, pool = _POOLS.popitem()
        pool.shutdown(wait=True, cancel_futures=True)


atexit.register(shutdown_pools)


def _run_local(tasks: Sequence[Task], finished: Callable[[Outcome], None], workers: int, threads: int) -> None:
    pool = _pool(workers, threads)
    pending: dict[Future, Task] = {pool.submit(execute, task, threads): task for task in tasks}
    broken = False
    try:
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                task = pending.pop(future)
                try:
                    outcome = future.result()
                except Exception as exc:  # noqa: BLE001 - a worker that died (killed, out of memory) fails its task only
                    broken = broken or isinstance(exc, BrokenProcessPool)
                    outcome = Outcome(task.key, False, error=f"worker failed: {_error_line(exc)}")
                finished(outcome)
    except BaseException:
        for future in pending:
            future.cancel()
        raise
    finally:
        if broken:  # a pool that lost a worker takes no more tasks: start a new one next time
            _POOLS.pop((workers, threads), None)
            pool.shutdown(wait=False, cancel_futures=True)


def start_ray(address: str, cpus: int) -> Any:
    """Import and start Ray: connect to ``address``, or (``""``) start a new local Ray with ``cpus`` CPUs."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if not address:  # read when ray is imported: a private local Ray needs no token (~/.ray/auth_token)
        os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    try:
        import ray
    except ImportError:
        raise UserError("--ray: Ray is not installed (pip install -e '.[cluster]')") from None
    if not ray.is_initialized():
        quiet: dict[str, Any] = {"log_to_driver": False, "logging_level": "ERROR"}
        if address:
            ray.init(address=address, **quiet)
        else:  # "local": always a new Ray of our own, never one that happens to run on this machine
            ray.init(address="local", num_cpus=cpus, include_dashboard=False, **quiet)
    return ray


def _run_ray(
    tasks: Sequence[Task], finished: Callable[[Outcome], None], address: str, workers: int, threads: int
) -> None:
    ray = start_ray(address, workers * threads)
    remote = ray.remote(num_cpus=threads, max_retries=0)(execute)
    pending = {remote.remote(task, threads): task for task in tasks}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            task = pending.pop(ref)
            try:
                outcome = ray.get(ref)
            except Exception as exc:  # noqa: BLE001 - a crashed or lost Ray worker fails its task only
                outcome = Outcome(task.key, False, error=f"ray: {_error_line(exc)}")
            finished(outcome)


__all__ = [
    "Counts",
    "Outcome",
    "Parallel",
    "Task",
    "execute",
    "limit_threads",
    "run_tasks",
    "shutdown_pools",
    "start_ray",
    "threads_per_worker",
]
