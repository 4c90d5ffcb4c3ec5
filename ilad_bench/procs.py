"""Process lifetime (issue 13) and the one worker pool of the suite (issue 14).

Every parallel loop (the local executor's jobs, asset builds, demo attempts) runs through
`imap_unordered`: spawn worker processes, each with a pipe of its own, fed one item at a time
from the thread that iterates. Its guarantees:

- workers die with their parent, kill -9 included (`die_with_parent`, first thing in a worker);
- a worker that dies (kill -9, the OOM killer, a segfault in the simulator, ``os._exit``) fails
  only the item it ran: that item's outcome is a `WorkerDied`, a new worker takes its place and
  the other items go on (a ``ProcessPoolExecutor`` breaks as a whole instead, every running job
  with it: ``BrokenProcessPool``);
- an exception raised by the function is raised where the results are read, with the worker's
  traceback as its ``__cause__``; an exception raised by the initializer likewise;
- closing the iterator early, an exception, KeyboardInterrupt (Ctrl-C, or SIGTERM under
  `sigterm_as_interrupt`) or SystemExit terminates the workers without waiting for their items.

Workers ignore SIGINT: Ctrl-C reaches the whole process group, and the parent stops them.
Commands that run pools wrap their work in `sigterm_as_interrupt`.

Why not pebble's ProcessPool (5.2.3, which also fails only the task of a dead worker): its
workers share one task pipe behind process-shared locks, and a worker killed while holding them
can stall the pool (pebble issue #163); by its source, a worker that dies right after taking a
task, before the pool has read its acknowledgement, leaves that task's future pending; and an
initializer's exception is only logged in the worker (the tasks fail with "All workers
expired"). Here a worker shares nothing with the others that its death could leave locked.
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
import traceback
from multiprocessing.connection import Connection, wait
from typing import Any, Callable, Iterable, Iterator, TypeVar

from ilad_bench.errors import IladBenchError

T = TypeVar("T")
R = TypeVar("R")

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
    Call it first in a worker process (the workers of `imap_unordered` do).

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


class WorkerDied(IladBenchError):
    """The outcome of an item whose worker process died while it ran the item (kill -9, the OOM
    killer, a crash in native code, ``os._exit``). `exitcode` is the process's exit status as
    multiprocessing gives it: negative for a signal (-9: SIGKILL), None when unknown."""

    def __init__(self, pid: int | None, exitcode: int | None):
        self.pid, self.exitcode = pid, exitcode
        if exitcode is not None and exitcode < 0:
            try:
                name = signal.Signals(-exitcode).name
            except ValueError:
                name = f"signal {-exitcode}"
            how = f"killed by {name}"
            how += ": killed, or out of memory?" if -exitcode == signal.SIGKILL else ": a crash, or killed?"
        elif exitcode is None:
            how = "exit status unknown: killed, or out of memory?"
        else:
            how = f"exit code {exitcode}"
        super().__init__(f"worker process {pid} died ({how})")

    def __reduce__(self) -> tuple:
        return type(self), (self.pid, self.exitcode)


class RemoteTraceback(Exception):
    """The traceback of an exception raised in a worker (the ``__cause__`` of the re-raised one)."""

    def __init__(self, tb: str):
        super().__init__(tb)
        self.tb = tb

    def __str__(self) -> str:
        return f'\n"""\n{self.tb}"""'


def _send_error(conn: Connection, kind: str, e: BaseException) -> None:
    tb = "".join(traceback.format_exception(type(e), e, e.__traceback__))
    try:
        conn.send((kind, e, tb))
    except Exception:  # noqa: BLE001 - an exception that does not pickle: its type and message
        conn.send((kind, RuntimeError(f"{type(e).__name__}: {e}"), tb))


def _worker_main(conn: Connection, parent_pid: int, fn: Callable[[Any], Any],
                 initializer: Callable[..., Any] | None, initargs: tuple) -> None:
    """A worker's loop: run `fn` on each item the parent sends, send back ("ok", result) or
    ("error", exception, traceback); exit when the pipe closes (or the parent dies)."""
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent terminates the workers
    if initializer is not None:
        try:
            initializer(*initargs)
        except BaseException as e:  # noqa: BLE001 - reported to the parent, which raises it
            _send_error(conn, "init-error", e)
            return
    while True:
        try:
            item = conn.recv()
        except (EOFError, OSError):  # the parent closed the pipe: no more items
            return
        try:
            out = fn(item)
        except BaseException as e:  # noqa: BLE001 - raised again in the parent
            _send_error(conn, "error", e)
            continue
        try:
            conn.send(("ok", out))
        except Exception as e:  # noqa: BLE001 - a result that does not pickle (nothing was sent)
            _send_error(conn, "error", e)


class _Worker:
    """One worker process and the parent's end of its pipe."""

    def __init__(self, ctx: Any, fn: Callable[[Any], Any], initializer: Callable[..., Any] | None, initargs: tuple):
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, os.getpid(), fn, initializer, initargs),
                                name="ilad-bench-worker")
        self.proc.start()
        child.close()  # the worker holds the other end: its death reads as EOF here

    def died(self) -> WorkerDied:
        """The outcome for the item this worker ran when its pipe closed."""
        self.proc.join(5.0)
        if self.proc.is_alive():  # the pipe closed, the process lingers: finish it
            self.proc.kill()
            self.proc.join(5.0)
        return WorkerDied(self.proc.pid, self.proc.exitcode)


def _stop_workers(workers: list[_Worker], busy: bool, timeout_s: float = 5.0) -> None:
    """Close the pipes (idle workers exit by themselves); with `busy`, terminate the workers
    first (SIGTERM, SIGKILL after `timeout_s`); return once all have exited."""
    for w in workers:
        w.conn.close()
        if busy and w.proc.is_alive():
            w.proc.terminate()
    deadline = time.monotonic() + timeout_s
    for w in workers:
        w.proc.join(max(0.0, deadline - time.monotonic()))
    for w in workers:
        if w.proc.is_alive():
            w.proc.kill()
            w.proc.join()


def imap_unordered(fn: Callable[[T], R], items: Iterable[T], workers: int, *,
                   initializer: Callable[..., Any] | None = None, initargs: tuple = (),
                   more: Callable[[T, int], bool] | None = None) -> Iterator[tuple[T, R | WorkerDied]]:
    """Run ``fn(item)`` for each of `items` in `workers` spawn processes and yield
    ``(item, result)`` as each finishes. With `workers` <= 1 it runs in this process
    (`initializer` first), with the same results.

    Items are taken from `items` in order, one when a worker is free: at most `workers` are in
    flight (sent to a worker, not yet yielded), and `items` may be a lazy or endless iterator.
    Before each submission ``more(item, in_flight)`` is asked (when given): False holds `item`
    back until another item finishes, when it is asked again; with nothing in flight, False
    ends the iteration (`item` is never run).

    A worker process that dies fails only the item it ran: its result is a `WorkerDied` (an
    IladBenchError naming the exit code or signal), a new worker replaces it and the other items
    go on. An exception raised by `fn` or `initializer` is raised here, the worker's traceback
    as its ``__cause__``. Closing the iterator before its end (``contextlib.closing``, or an
    exception or interrupt while it runs) terminates the workers without waiting for their
    items; iterate it from one thread that outlives the workers (they die with it: see
    `die_with_parent`), such as the main thread.

    :param fn: a module-level function (spawn pickles it by name), called with one item
    :param items: the items, pickled to the workers
    :param workers: number of worker processes (started as items need them)
    :param initializer: called with ``*initargs`` once in each worker before its first item
        (in this process when `workers` <= 1), after `die_with_parent`
    :param initargs: arguments of `initializer`
    :param more: ``more(item, in_flight) -> bool``, asked before each submission
    :return: an iterator of ``(item, result or WorkerDied)`` in the order items finish
    """
    if workers <= 1:
        yield from _imap_here(fn, items, initializer, initargs, more)
    else:
        yield from _imap_pool(fn, items, workers, initializer, initargs, more)


def _imap_here(fn: Callable[[T], R], items: Iterable[T], initializer: Callable[..., Any] | None, initargs: tuple,
               more: Callable[[T, int], bool] | None) -> Iterator[tuple[T, R]]:
    started = False
    for item in items:
        if more is not None and not more(item, 0):
            return
        if not started and initializer is not None:
            initializer(*initargs)
        started = True
        yield item, fn(item)


def _imap_pool(fn: Callable[[T], R], items: Iterable[T], workers: int, initializer: Callable[..., Any] | None,
               initargs: tuple, more: Callable[[T, int], bool] | None) -> Iterator[tuple[T, R | WorkerDied]]:
    ctx = mp.get_context("spawn")
    it = iter(items)
    held: list[T] = []  # the next item, when `more` held it back
    idle: list[_Worker] = []
    busy: dict[Connection, tuple[_Worker, T]] = {}
    finished = False
    try:
        while True:
            while len(busy) < workers:
                if not held:
                    try:
                        held.append(next(it))
                    except StopIteration:
                        break
                if more is not None and not more(held[0], len(busy)):
                    break
                item = held.pop()
                worker = None
                while idle and worker is None:  # an idle worker may have died meanwhile
                    worker = idle.pop()
                    if not worker.proc.is_alive():
                        worker.conn.close()
                        worker = None
                worker = worker or _Worker(ctx, fn, initializer, tuple(initargs))
                busy[worker.conn] = (worker, item)  # before send: on a pickling error it is stopped too
                try:
                    worker.conn.send(item)
                except (BrokenPipeError, ConnectionResetError):  # it died: read as such below
                    pass
            if not busy:
                finished = True
                return
            for conn in wait(list(busy)):
                worker, item = busy.pop(conn)  # type: ignore[index]
                try:
                    msg = conn.recv()  # type: ignore[union-attr]
                except (EOFError, OSError):
                    conn.close()  # type: ignore[union-attr]
                    yield item, worker.died()
                    continue
                except BaseException:  # a result that does not unpickle here, an interrupt: stop it too
                    busy[conn] = (worker, item)  # type: ignore[index]
                    raise
                idle.append(worker)
                if msg[0] != "ok":  # "error" (fn raised) or "init-error" (the initializer did)
                    raise msg[1] from RemoteTraceback(msg[2])
                yield item, msg[1]
    finally:
        _stop_workers(idle + [w for w, _ in busy.values()], busy=not finished)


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
