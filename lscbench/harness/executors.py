"""Executors for units of work (harness §3): in-process, a local process pool of ``jobs`` workers, or Ray tasks.

Each yields a unit's result as soon as it finishes; the caller stores it. Every executor runs the same
``run_unit``, so they give the same records.
"""

from __future__ import annotations

import functools
import multiprocessing as mp
import os
import queue
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from lscbench import methods
from lscbench.harness.evaluate import Unit, UnitResult, crashed_unit, run_unit
from lscbench.model.scenario import ConfigError, Scenario


@dataclass(frozen=True)
class Progress:
    """Callbacks of a run: after each eval episode, and with (unit, records) for the training records a unit
    reported since the last call (one at a time in-process; a worker's arrive in batches)."""

    on_episode: Callable[[], None] = lambda: None
    on_training: Callable[[Unit, list[dict[str, Any]]], None] = lambda unit, records: None


def estimated_seconds(unit: Unit) -> float:
    """A unit's seconds on one core by the static cost model that orders submissions (harness §3): its fit
    (``fit_seconds_per_episode`` per episode of the method's ``fit_work`` at the unit's profile) plus
    ``eval_seconds_per_episode`` per eval episode it plays, scaled by the scenario's N·M·T against the default
    preset's. Only the order matters, so the method's constants are rounded measurements of the committed
    `quick` units."""
    method, s = methods.get(unit.method), unit.scenario
    first, stop = unit.episode_range
    size = s.n_antennas * s.n_uavs * s.n_slots / _default_size()
    return size * (method.fit_work(unit.profile, unit.simulated_episodes) * method.fit_seconds_per_episode
                   + (stop - first) * method.eval_seconds_per_episode)


@functools.cache
def _default_size() -> int:
    """N·M·T of the default preset, the size the methods' cost constants were measured at."""
    base = Scenario.preset("default")
    return base.n_antennas * base.n_uavs * base.n_slots


def longest_first(units: list[Unit]) -> list[Unit]:
    """``units`` in decreasing ``estimated_seconds`` (ties in their given order), so that the short ones fill the
    workers' gaps at the end."""
    return sorted(units, key=estimated_seconds, reverse=True)


# The fields of a training record that travel to the progress display.
TRAINING_FIELDS = ("episode", "sum_rate", "sensing_snr_db")
REPORT_EVERY_S = 0.2
"""How often a worker sends its training records to the progress display. One message per record cost the
parent and the queue's manager about a fifth of a core at 300 training episodes/s (two SB3 learners at 300 000
simulated episodes on 2 cores), taken from the workers."""


class TrainingReports:
    """A worker's training records, sent to ``events`` as one (unit, records) message every ``REPORT_EVERY_S``
    seconds and when the unit ends."""

    def __init__(self, unit: Unit, events) -> None:
        self.unit, self.events = unit, events
        self.pending: list[dict[str, Any]] = []
        self.sent = time.monotonic()

    def add(self, record: dict[str, Any]) -> None:
        self.pending.append({k: record[k] for k in TRAINING_FIELDS})
        if time.monotonic() - self.sent >= REPORT_EVERY_S:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            self.events.put((self.unit, self.pending))
            self.pending = []
        self.sent = time.monotonic()


def _run_reporting(unit: Unit, events) -> UnitResult:
    training = TrainingReports(unit, events)
    try:
        return run_unit(unit, on_episode=lambda: events.put(None), on_training=training.add)
    finally:
        training.flush()


# What a local worker would otherwise import on its first unit: on two cores each worker's own imports of these
# cost about 3 s, on the critical path of a parallel run (harness §3, bench jobs).
PRELOAD = ("lscbench.harness.evaluate", "lscbench.model.presets", "torch", "torch._dynamo", "cvxpy", "clarabel")


def pool_context() -> mp.context.BaseContext:
    """The start method of local workers: on Linux, a fork server that has imported ``PRELOAD`` and forks each
    worker from itself; elsewhere spawn (macOS's system libraries are not safe to fork once loaded, and Windows
    cannot fork). Forking this process is unsafe once torch's OpenMP pool exists in it; the server only imports,
    so it has none. The server starts once per process, with one thread for torch and BLAS; each worker then sets
    torch's threads to its share of the cores."""
    if not sys.platform.startswith("linux"):
        return mp.get_context("spawn")
    from multiprocessing import forkserver

    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(PRELOAD))
    previous = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        forkserver.ensure_running()
    finally:
        if previous is None:
            del os.environ["OMP_NUM_THREADS"]
        else:
            os.environ["OMP_NUM_THREADS"] = previous
    return ctx


def _limit_threads(threads: int) -> None:
    """Torch's intra-op threads: torch reads OMP_NUM_THREADS when it loads, so a spawned worker whose units never
    train never pays for loading it; a worker that already has it (forked from the server, a reused Ray worker) is
    told directly."""
    os.environ["OMP_NUM_THREADS"] = str(threads)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


@contextmanager
def sigterm_as_exit() -> Iterator[None]:
    """Within the block, a SIGTERM to this process (``kill PID``, a scheduler's time limit) raises
    SystemExit(128 + SIGTERM) as Ctrl-C raises KeyboardInterrupt, so that the code stopping the workers runs. By
    default it ended this process alone, and its local workers went on training for hours (Ray tasks stayed
    queued). Off the main thread, where Python cannot set a handler, the default stays; so does a SIGTERM that
    this process ignores or that a handler outside Python holds."""
    previous = signal.getsignal(signal.SIGTERM)
    if threading.current_thread() is not threading.main_thread() or previous in (None, signal.SIG_IGN):
        yield
        return
    signal.signal(signal.SIGTERM, _exit_on_signal)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _exit_on_signal(signum: int, frame) -> None:
    signal.signal(signum, signal.SIG_IGN)  # a second one must not cut short the cleanup that the first started
    raise SystemExit(128 + signum)


def stop_workers(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's worker processes, with the units they are running: what Python 3.14's
    ``terminate_workers`` does, through the pool's process table before it. Shutting the pool down instead waits
    for every running unit to finish."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    for process in list((pool._processes or {}).values()):
        process.terminate()


def run_local(units: list[Unit], jobs: int, progress: Progress = Progress()) -> Iterator[UnitResult]:
    """Yield each unit's result as it finishes, reporting progress through ``progress``. Stopped early (Ctrl-C, a
    SIGTERM under ``sigterm_as_exit``, the caller closing the iterator), it terminates its workers."""
    if jobs == 1:
        for unit in units:
            yield run_unit(unit, progress.on_episode, lambda record, unit=unit: progress.on_training(unit, [record]))
        return
    ctx = pool_context()
    workers = min(jobs, len(units))
    # Workers share the cores instead of oversubscribing them. The count depends on --jobs alone, so a resumed
    # run trains with the threads of an uninterrupted one.
    threads = max(1, (os.cpu_count() or 1) // jobs)
    # A manager's queue, not a pipe shared by the workers: a worker that dies while writing to it cannot leave
    # the others waiting on a lock.
    with ctx.Manager() as manager, ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_limit_threads, initargs=(threads,)
    ) as pool:
        events = manager.Queue()
        submitted = {}
        try:  # from the first submission: a pool left with queued units would wait for all of them on exit
            for unit in units:
                submitted[pool.submit(_run_reporting, unit, events)] = unit
            pending = set(submitted)
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(events, progress)
                for future in done:
                    try:
                        yield future.result()
                    except Exception:  # the worker process died: record the unit as failed, keep the others
                        yield crashed_unit(submitted[future], traceback.format_exc())
            _drain(events, progress)
        except BaseException:
            stop_workers(pool)
            raise


@contextmanager
def ray_session(address: str | None) -> Iterator[None]:
    """Join the Ray cluster at ``address`` (or the instance this process already joined, or a new local one) for
    the block; a cluster this call started is shut down after it. Failing to start or join is a ConfigError."""
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        try:
            ray.init(address=address, include_dashboard=False, logging_level="warning")
        except Exception as exc:  # Ray raises ConnectionError, ValueError, RuntimeError ... by cause
            where = f"at {address!r}" if address else "locally"
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ConfigError(f"--ray-address: cannot start or join Ray {where}: {reason}") from None
    try:
        yield
    finally:
        if started_here:
            ray.shutdown()


def run_ray(units: list[Unit], progress: Progress = Progress()) -> Iterator[UnitResult]:
    """Run each unit as a Ray task holding one CPU, inside a ``ray_session``. Needs the ``lscbench[cluster]``
    extra."""
    import ray
    from ray.util.queue import Queue

    events = Queue()
    task = ray.remote(num_cpus=1, max_retries=0)(_run_ray_task)
    submitted, pending = {}, []
    try:  # from the first submission, so that an interrupt while submitting cancels what went out
        for unit in units:
            ref = task.remote(unit, events)
            submitted[ref] = unit
            pending.append(ref)
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=0.2)
            _drain_ray(events, progress)
            for ref in done:
                try:
                    yield ray.get(ref)
                except Exception:  # the task or its worker died: record the unit as failed, keep the others
                    yield crashed_unit(submitted[ref], traceback.format_exc())
        _drain_ray(events, progress)
    finally:
        for ref in pending:  # stopped early (Ctrl-C, a failed write): free the cluster
            ray.cancel(ref)


def _run_ray_task(unit: Unit, events) -> UnitResult:
    _limit_threads(1)  # a task holds one CPU of the cluster
    return _run_reporting(unit, events)


def _drain_ray(events, progress: Progress) -> None:
    size = events.qsize()
    for event in events.get_nowait_batch(size) if size else ():
        _dispatch(event, progress)


def _drain(events, progress: Progress) -> None:
    while True:
        try:
            event = events.get_nowait()
        except queue.Empty:
            return
        _dispatch(event, progress)


def _dispatch(event, progress: Progress) -> None:
    if event is None:
        progress.on_episode()
    else:
        progress.on_training(*event)
