"""Process lifetime (issue 13): worker processes die with their parent, kill -9 included, and
SIGTERM stops a command as Ctrl-C does.

Every pool of the suite is made by `worker_pool` (a spawn `ProcessPoolExecutor`): each worker
first calls `die_with_parent`, and an interrupt in the parent cancels the queued jobs and
terminates the workers instead of waiting for their jobs. Commands that run pools wrap their
work in `sigterm_as_interrupt`.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Callable, Iterator

#: prctl option of <linux/prctl.h>: the signal the kernel sends when the parent exits.
_PR_SET_PDEATHSIG = 1


def _set_pdeathsig(sig: int) -> bool:
    """Ask the kernel to send `sig` to this process when its parent exits (Linux only).
    Returns False where prctl is unavailable or refuses."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        ulong = ctypes.c_ulong
        return libc.prctl(_PR_SET_PDEATHSIG, ulong(sig), ulong(0), ulong(0), ulong(0)) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int, interval_s: float = 0.5) -> threading.Thread:
    """Start a daemon thread that ends this process once its parent is no longer `parent_pid`
    (the fallback where prctl is unavailable: an orphan is re-parented, so its ppid changes)."""

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(interval_s)

    thread = threading.Thread(target=watch, name="ilad-bench-parent-watchdog", daemon=True)
    thread.start()
    return thread


def die_with_parent(parent_pid: int) -> None:
    """Make this process die when its parent `parent_pid` does (kill -9 of the parent included).
    Call it first in a worker process (the pool initializer of `worker_pool` does).

    On Linux the kernel sends SIGKILL when the parent exits (prctl PR_SET_PDEATHSIG; strictly,
    when the parent's thread that started this process exits: start workers from a thread that
    outlives them, e.g. the main thread); elsewhere a daemon thread polls the parent pid. If the
    parent is already gone, this process exits at once.

    :param parent_pid: pid of the process that started this one (``os.getpid()`` in the parent)
    """
    if not _set_pdeathsig(signal.SIGKILL):
        _watch_parent(parent_pid)
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def _init_worker(parent_pid: int, initializer: Callable[..., Any] | None, initargs: tuple) -> None:
    die_with_parent(parent_pid)
    if initializer is not None:
        initializer(*initargs)


def terminate_pool(pool: ProcessPoolExecutor, timeout_s: float = 5.0) -> None:
    """Cancel the queued jobs of `pool`, terminate its workers (SIGTERM, then SIGKILL after
    `timeout_s`) and return once they have exited, without waiting for their running jobs.

    :param pool: the process pool (it is shut down and unusable afterwards)
    :param timeout_s: seconds to wait for the workers after SIGTERM before killing them
    """
    procs = list((getattr(pool, "_processes", None) or {}).values())  # as Python 3.14's terminate_workers
    pool.shutdown(wait=False, cancel_futures=True)
    for how in ("terminate", "kill"):
        alive = []
        for p in procs:
            try:
                if p.is_alive():
                    getattr(p, how)()
                    alive.append(p)
            except (ValueError, OSError):  # closed or already gone
                continue
        deadline = time.monotonic() + timeout_s
        for p in alive:  # reaped here or by the pool's manager thread: gone either way
            try:
                p.join(max(0.0, deadline - time.monotonic()))
            except (ValueError, OSError):
                continue
        procs = alive


@contextlib.contextmanager
def worker_pool(max_workers: int, initializer: Callable[..., Any] | None = None,
                initargs: tuple = ()) -> Iterator[ProcessPoolExecutor]:
    """A spawn ``ProcessPoolExecutor`` whose workers die with this process. On KeyboardInterrupt
    (Ctrl-C, or SIGTERM under `sigterm_as_interrupt`) or SystemExit inside the block, queued jobs
    are cancelled and the workers terminated (`terminate_pool`); on an ordinary exception or
    normal exit the pool shuts down as the ``with ProcessPoolExecutor(...)`` block did.

    :param max_workers: number of worker processes
    :param initializer: called with ``*initargs`` in each worker, after `die_with_parent`
    :param initargs: arguments of `initializer`
    :return: the executor, inside the ``with`` block
    """
    pool = ProcessPoolExecutor(max_workers=max_workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                               initargs=(os.getpid(), initializer, tuple(initargs)))
    try:
        yield pool
    except Exception:
        pool.shutdown(wait=True)
        raise
    except BaseException:
        terminate_pool(pool)
        raise
    pool.shutdown(wait=True)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Inside the block, SIGTERM raises KeyboardInterrupt in the main thread, so `kill PID` stops
    a command the way Ctrl-C does (pools terminated, ``interrupted``, exit code 130). Outside the
    main thread it does nothing (signal handlers can only be set there).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
