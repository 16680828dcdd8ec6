"""Where trials run: this process, local worker processes, or an existing Dask distributed cluster.

A backend maps a function over keyed items and yields ``(key, result)`` pairs as results arrive
(in completion order, not submission order). The sweep loop consumes them one at a time, so the
store is written by one process only, whatever the backend.

Local workers never outlive the sweep and never see Ctrl-C: they start with SIGINT and SIGTERM
blocked and then ignore SIGINT (the parent alone stops the sweep, on SIGINT or SIGTERM), and on
Linux the kernel kills each worker when the sweep process dies, even by ``kill -9``
(``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import asyncio
import ctypes
import multiprocessing
import os
import signal
import socket
import struct
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass
from typing import Any

import cv2

from ncsm.errors import echo, echo_name
from ncsm.experiments.errors import SweepError

MapUnordered = Callable[[Callable[[Any], Any], Iterable[tuple[int, Any]]], Iterator[tuple[int, Any]]]
MAX_CONNECT_TIMEOUT_S = 3600.0
WORKERS_PER_CPU = 4  # trials are CPU-bound: more local workers than this only cost memory
DASK_HANDSHAKE_MAX_BYTES = 1 << 20  # a Dask comm's first message (its handshake) is a few hundred bytes
STOP_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})
_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>


@dataclass(frozen=True)
class Backend:
    """A way to run trials: ``map_unordered(fn, items)`` yields ``(key, fn(item))`` as each finishes."""

    description: str  # for the user, e.g. "2 local worker processes"
    map_unordered: MapUnordered


@contextmanager
def open_backend(workers: int, scheduler: str | None, connect_timeout_s: float) -> Iterator[Backend]:
    """The backend for ``--workers K`` (1: this process) or ``--scheduler ADDRESS``; torn down on exit.

    Raises SweepError, before anything is written anywhere, for K outside [1, max_local_workers()], a
    timeout outside (0, MAX_CONNECT_TIMEOUT_S], or a scheduler that cannot be reached, is not a Dask
    scheduler or has no worker within ``connect_timeout_s`` seconds.
    """
    limit = max_local_workers()
    if not 1 <= workers <= limit:
        raise SweepError(f"--workers: must be in [1, {limit}] ({WORKERS_PER_CPU} per CPU of this machine), got {echo(workers)}")
    if not 0.0 < connect_timeout_s <= MAX_CONNECT_TIMEOUT_S:  # NaN fails this too
        raise SweepError(f"--connect-timeout: must be in (0, {MAX_CONNECT_TIMEOUT_S:g}] s, got {echo(connect_timeout_s)}")
    if scheduler is not None:
        with _dask_backend(scheduler, connect_timeout_s) as backend:
            yield backend
    elif workers == 1:
        yield Backend("1 process (this one)", _map_serial)
    else:
        # spawn: workers start clean (no copy of the parent's open store or threads).
        context = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker,
                                   initargs=(os.getpid(),))
        try:  # the workers start in the first submits, with the stop signals deferred
            yield Backend(f"{workers} local worker processes", _executor_map(pool, while_submitting=_stop_signals_deferred))
        finally:  # on Ctrl-C too: drop the queued trials, let the running ones end (their results are dropped)
            pool.shutdown(wait=True, cancel_futures=True)


def max_local_workers() -> int:
    """The most local worker processes ``--workers`` accepts on this machine."""
    return WORKERS_PER_CPU * (os.cpu_count() or 1)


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


def _executor_map(
    executor: Executor, while_submitting: Callable[[], AbstractContextManager[Any]] = nullcontext
) -> MapUnordered:
    def map_unordered(fn: Callable[[Any], Any], items: Iterable[tuple[int, Any]]) -> Iterator[tuple[int, Any]]:
        with while_submitting():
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


@contextmanager
def _stop_signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM held back while workers start: each starts whole (an interrupted start leaves a worker
    that prints a traceback), inherits both signals blocked (so a Ctrl-C cannot reach it before its initializer
    ignores SIGINT), and this process acts on a signal that arrived meanwhile as soon as the block ends.

    Other threads (BLAS pools) may take the signal while this one blocks it, so the Python handlers are
    swapped for a recorder too. Outside the main thread (where signals are not handled) this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = {s: signal.signal(s, lambda signum, _frame: caught.append(signum)) for s in STOP_SIGNALS}
    signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)  # a pending one reaches the recorder here
        for s, handler in previous.items():
            signal.signal(s, handler)
        for s in dict.fromkeys(caught):
            signal.raise_signal(s)  # now handled as usual: KeyboardInterrupt, the CLI's SIGTERM handler …


def _init_worker(parent_pid: int) -> None:
    """Local workers leave Ctrl-C to the parent, which stops the sweep and keeps what is stored, and die with it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # also drops a Ctrl-C held pending since the worker started
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != parent_pid:  # the parent died before the line above, so no signal will come
        os._exit(1)
    # One worker per core: OpenCV's own thread pool would only contend for it (a realistic rendered trial took
    # 60 s of CPU on one thread, 91 s with OpenCV's threads).
    cv2.setNumThreads(1)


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

    shown = echo_name(address)
    try:  # bare probes first: a Client that fails to connect leaves noisy finalizers behind
        _check_dask_greeting(address, timeout_s)
        asyncio.run(probe())
    except SweepError:
        raise
    except (OSError, ValueError) as e:
        raise SweepError(f"--scheduler {shown}: cannot reach a Dask scheduler ({e})") from None
    with Client(address, timeout=timeout_s, set_as_default=False) as client:
        try:
            client.wait_for_workers(1, timeout=timeout_s)
        except TimeoutError:
            raise SweepError(f"--scheduler {shown}: the scheduler has no worker after {timeout_s:g} s") from None
        n = len(client.scheduler_info()["workers"])
        executor = client.get_executor(pure=False)
        yield Backend(f"Dask cluster {address} ({n} workers)", _executor_map(executor))


def _check_dask_greeting(address: str, timeout_s: float) -> None:
    """For a ``tcp://`` address: raise SweepError unless the service there greets like a Dask comm.

    A Dask listener writes its handshake as soon as it accepts a connection: a message whose 8-byte
    length prefix ("Q", as distributed packs it) is small. Another service (an HTTP server, say)
    sends nothing or other bytes, which distributed would read as a length of exabytes.
    """
    from distributed.comm.addressing import parse_address, parse_host_port

    scheme, location = parse_address(address)
    if scheme != "tcp":
        return
    host, port = parse_host_port(location)
    shown = echo_name(address)
    with socket.create_connection((host, port), timeout=timeout_s) as sock:
        header = b""
        try:
            while len(header) < 8 and (chunk := sock.recv(8 - len(header))):
                header += chunk
        except TimeoutError:
            raise SweepError(f"--scheduler {shown}: not a Dask scheduler (no Dask handshake within {timeout_s:g} s)") from None
    if len(header) < 8:
        raise SweepError(f"--scheduler {shown}: not a Dask scheduler (it closed the connection without a Dask handshake)")
    (length,) = struct.unpack("Q", header)
    if not 0 < length <= DASK_HANDSHAKE_MAX_BYTES:
        raise SweepError(f"--scheduler {shown}: not a Dask scheduler (its first bytes {echo(header)} are not a Dask handshake)")
