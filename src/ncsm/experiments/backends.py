"""Where trials run: this process, local worker processes, or an existing Dask distributed cluster.

A backend maps a function over keyed items and yields ``(key, result)`` pairs as results arrive
(in completion order, not submission order). The sweep loop consumes them one at a time, so the
store is written by one process only, whatever the backend.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import signal
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from ncsm.experiments.errors import SweepError

MapUnordered = Callable[[Callable[[Any], Any], Iterable[tuple[int, Any]]], Iterator[tuple[int, Any]]]


@dataclass(frozen=True)
class Backend:
    """A way to run trials: ``map_unordered(fn, items)`` yields ``(key, fn(item))`` as each finishes."""

    description: str  # for the user, e.g. "2 local worker processes"
    map_unordered: MapUnordered


@contextmanager
def open_backend(workers: int, scheduler: str | None, connect_timeout_s: float) -> Iterator[Backend]:
    """The backend for ``--workers K`` (1: this process) or ``--scheduler ADDRESS``; torn down on exit.

    Raises SweepError, before anything is written anywhere, for K < 1 or a scheduler that cannot be
    reached (or has no worker) within ``connect_timeout_s`` seconds.
    """
    if workers < 1:
        raise SweepError(f"--workers: must be >= 1, got {workers}")
    if connect_timeout_s <= 0:
        raise SweepError(f"--connect-timeout: must be > 0 s, got {connect_timeout_s}")
    if scheduler is not None:
        with _dask_backend(scheduler, connect_timeout_s) as backend:
            yield backend
    elif workers == 1:
        yield Backend("1 process (this one)", _map_serial)
    else:
        # spawn: workers start clean (no copy of the parent's open store or threads).
        context = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_ignore_sigint)
        try:
            yield Backend(f"{workers} local worker processes", _executor_map(pool))
        finally:  # on Ctrl-C too: drop the queued trials, let the running ones end (their results are dropped)
            pool.shutdown(wait=True, cancel_futures=True)


@contextmanager
def _in_trial(key: int) -> Iterator[None]:
    """Name the trial on any exception raised while running it."""
    try:
        yield
    except Exception as e:
        e.add_note(f"ncsm sweep: in trial {key}")
        raise


def _map_serial(fn: Callable[[Any], Any], items: Iterable[tuple[int, Any]]) -> Iterator[tuple[int, Any]]:
    for key, item in items:
        with _in_trial(key):
            result = fn(item)
        yield key, result


def _executor_map(executor: Executor) -> MapUnordered:
    def map_unordered(fn: Callable[[Any], Any], items: Iterable[tuple[int, Any]]) -> Iterator[tuple[int, Any]]:
        futures = {executor.submit(fn, item): key for key, item in items}
        try:
            for future in as_completed(futures):
                key = futures[future]
                with _in_trial(key):
                    result = future.result()
                yield key, result
        finally:
            for future in futures:
                future.cancel()

    return map_unordered


def _ignore_sigint() -> None:
    """Local workers leave Ctrl-C to the parent, which stops the sweep and keeps what is stored."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def _dask_backend(address: str, timeout_s: float) -> Iterator[Backend]:
    try:
        from distributed import Client
        from distributed.comm import connect
    except ImportError:
        raise SweepError("--scheduler: needs dask[distributed]; install it with: pip install 'ncsm[cluster]'") from None

    async def probe() -> None:
        comm = await connect(address, timeout=timeout_s)
        await comm.close()

    try:  # a bare probe first: a Client that fails to connect leaves noisy finalizers behind
        asyncio.run(probe())
    except (OSError, ValueError) as e:
        raise SweepError(f"--scheduler {address}: cannot reach a Dask scheduler ({e})") from None
    with Client(address, timeout=timeout_s, set_as_default=False) as client:
        try:
            client.wait_for_workers(1, timeout=timeout_s)
        except TimeoutError:
            raise SweepError(f"--scheduler {address}: the scheduler has no worker after {timeout_s:g} s") from None
        n = len(client.scheduler_info()["workers"])
        executor = client.get_executor(pure=False)
        yield Backend(f"Dask cluster {address} ({n} workers)", _executor_map(executor))
