"""Executors for units of work (harness §3): in-process, or a local process pool of ``jobs`` workers."""

from __future__ import annotations

import multiprocessing as mp
import queue
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from lscbench.evaluate import Unit, UnitResult, crashed_unit, run_unit


def _run_reporting(unit: Unit, events) -> UnitResult:
    return run_unit(unit, on_episode=lambda: events.put(1))


def run_local(units: list[Unit], jobs: int, on_episode: Callable[[], None]) -> Iterator[UnitResult]:
    """Yield each unit's result as it finishes; ``on_episode`` is called once per evaluated episode."""
    if jobs == 1 or len(units) == 1:
        for unit in units:
            yield run_unit(unit, on_episode)
        return
    ctx = mp.get_context("spawn")  # fork is unsafe once torch or BLAS threads exist
    with ctx.Manager() as manager, ProcessPoolExecutor(max_workers=min(jobs, len(units)), mp_context=ctx) as pool:
        events = manager.Queue()
        submitted = {pool.submit(_run_reporting, unit, events): unit for unit in units}
        pending = set(submitted)
        while pending:
            done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            _drain(events, on_episode)
            for future in done:
                try:
                    yield future.result()
                except Exception:  # the worker process died: record the unit as failed, keep the others
                    yield crashed_unit(submitted[future], traceback.format_exc())
        _drain(events, on_episode)


def _drain(events, on_episode: Callable[[], None]) -> None:
    while True:
        try:
            events.get_nowait()
        except queue.Empty:
            return
        on_episode()
