"""Interrupts that always land: SIGINT (Ctrl-C) and SIGTERM (``kill``) for the long commands.

Python's own SIGINT handler raises ``KeyboardInterrupt`` wherever the main thread happens to
be, and an exception raised inside a garbage-collector callback, a ``__del__`` or a weakref
callback is printed as "Exception ignored in ..." and dropped: a Ctrl-C that arrived while
Dask's ``GCDiagnosis`` callback ran was lost and the campaign ran to its end.  Here a signal is
also *recorded*; the long loops call :func:`check` between units of work (a batch of cases, a
trial), which raises a recorded signal that did not land.

Starting worker processes is a critical section: a process inherits its parent's blocked
signals, so :func:`deferred` blocks SIGINT while workers are started (they never see a
terminal's Ctrl-C, which goes to the whole process group, and print no tracebacks), and
delivers a SIGINT that arrived meanwhile when the section ends — where the old code ignored
SIGINT for the section and so lost it.

:func:`handled` installs the handlers for the duration of one command and restores the
previous ones afterwards (a command run in-process, as the tests do, leaves the process as it
found it).
"""

from __future__ import annotations

import contextlib
import gc
import signal
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["Terminated", "check", "deferred", "handled", "start_resource_tracker"]


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that every ``finally`` runs (staged outputs are
    removed) before the process exits with 143."""


#: signals received while :func:`handled` is active (the last one is raised by :func:`check`)
_pending: list[int] = []
#: depth of :func:`deferred` sections: a signal is recorded, not raised, inside one
_deferring = [0]


def _exception(signum: int) -> BaseException:
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def _in_gc_callback(frame: Any) -> bool:
    """Whether ``frame`` runs inside a garbage-collector callback (where a raised exception
    is printed as "Exception ignored" and dropped)."""
    codes = set()
    for cb in gc.callbacks:
        code = getattr(getattr(cb, "__func__", cb), "__code__", None)
        if code is not None:
            codes.add(code)
    depth = 0
    while frame is not None and codes and depth < 64:
        if frame.f_code in codes:
            return True
        frame, depth = frame.f_back, depth + 1
    return False


def _on_signal(signum: int, frame: Any) -> None:
    _pending.append(signum)
    if not _deferring[0] and not _in_gc_callback(frame):
        raise _exception(signum)


def check() -> None:
    """Raise the interrupt of a signal that was recorded but has not ended the command (its
    exception was swallowed where it was raised, or it came inside a :func:`deferred`
    section).  Cheap: call it between units of work."""
    if _pending:
        raise _exception(_pending[-1])


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def handled() -> Iterator[None]:
    """SIGINT raises ``KeyboardInterrupt`` and SIGTERM :class:`Terminated` in the main thread,
    both recorded for :func:`check`; the previous handlers are restored on exit.  A SIGINT
    that the process was started ignoring (a shell's background job) stays ignored."""
    if not _main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    if previous[signal.SIGINT] == signal.SIG_IGN:
        del previous[signal.SIGINT]  # a shell's background job: Ctrl-C is not for it
    _pending.clear()
    for s in previous:
        signal.signal(s, _on_signal)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        _pending.clear()


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT during the section (start worker processes inside it): blocked in this
    thread, so that the processes and threads it starts inherit the block and never receive
    a terminal's Ctrl-C, and recorded rather than raised if another thread of this process
    takes it; a SIGINT held is raised when the section ends."""
    if not _main_thread() or not hasattr(signal, "pthread_sigmask"):  # (Windows has no mask)
        yield
        return
    _deferring[0] += 1
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)  # a held SIGINT is delivered here
        _deferring[0] -= 1
    check()


def start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker now, before a :func:`deferred` section that
    starts worker processes: started by the first spawned process instead, it *unblocks*
    SIGINT in the spawning thread (Dask's IO loop, a pool's manager), whose later children
    would take a terminal's Ctrl-C again.  POSIX only (elsewhere there is nothing to start)."""
    try:
        from multiprocessing import resource_tracker
    except ImportError:  # pragma: no cover - Windows
        return
    resource_tracker.ensure_running()
