"""Ctrl-C, ``kill`` and a closed terminal end a run cleanly, wherever they arrive.

Python's default SIGINT handler raises KeyboardInterrupt at once, wherever the main
thread is, also in the Python code numba runs *inside* a compiled kernel's call (it
unpickles the objects a kernel needs through Python); the kernel cannot unwind a Python
exception and the process crashes (segmentation fault, or a ``SystemError`` traceback).
SIGTERM and SIGHUP kill the process outright, so no clean-up runs and staging folders
are left behind.

Inside :func:`handled` the three signals raise a KeyboardInterrupt subclass
(:class:`Interrupt`, :class:`Terminate`, :class:`Hangup`) only where that is safe: when
the interrupted code is inside numba (a kernel's callback, a compilation) the delivery
is retried every :data:`RETRY_S` s with SIGALRM until it is ordinary Python again. Every
``finally`` and ``except BaseException`` clean-up then runs as for an ordinary Ctrl-C.

:func:`deferred` holds the signals back for a short critical step (the renames of a
results folder's swap), so that step is never cut in half; also the SIGALRM of a retry.
"""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import threading

__all__ = ["Hangup", "Interrupt", "Terminate", "as_worker", "deferred", "exit_at_once",
           "exit_status", "handled", "held_for_children", "stop_workers"]


class Interrupt(KeyboardInterrupt):
    """SIGINT (Ctrl-C) arrived; exit status 130."""

    signum = int(signal.SIGINT)


class Terminate(KeyboardInterrupt):
    """SIGTERM arrived (``kill``); exit status 143."""

    signum = int(getattr(signal, "SIGTERM", 15))


class Hangup(KeyboardInterrupt):
    """SIGHUP arrived (the terminal closed); exit status 129."""

    signum = int(getattr(signal, "SIGHUP", 1))


_EXCEPTIONS = {cls.signum: cls for cls in (Interrupt, Terminate, Hangup)}

#: the signals that end a run
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, n))

#: the signal a pool's parent sends its workers to stop their logs (POSIX; see as_worker)
STOP_WORKER = getattr(signal, "SIGUSR1", None)

#: the signals deferred() holds back: the stop signals and a worker's own
_HELD = STOP_SIGNALS + ((STOP_WORKER,) if STOP_WORKER is not None else ())

#: and SIGALRM, which delivers a stop signal that came inside compiled code (_raise_later)
_DEFERRED = _HELD + ((signal.SIGALRM,) if hasattr(signal, "SIGALRM") else ())


def exit_status(exc: BaseException) -> int:
    """Return the shell's exit status for an interrupt: 128 + the signal (130 for Ctrl-C).

    Parameters
    ----------
    exc : BaseException
        A KeyboardInterrupt, possibly one of this module's subclasses.

    Returns
    -------
    int
    """
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


#: modules whose Python code runs inside a compiled call (numba unpickles the objects
#: a kernel needs through Python): an exception raised there crashes the process
_COMPILED = ("numba", "llvmlite")

#: how long to wait before trying again to deliver a held-back signal, s
RETRY_S = 0.05


def _inside_compiled(frame) -> bool:
    """Whether the interrupted Python code runs inside numba's machinery."""
    while frame is not None:
        name = frame.f_globals.get("__name__", "") or ""
        if name.split(".")[0] in _COMPILED:
            return True
        frame = frame.f_back
    return False


def _raise_later(signum: int, frame) -> None:
    """Signal handler: raise the signal's exception now, or as soon as it is safe.

    Inside numba (a kernel's callback into Python, a compilation) raising would crash
    the process, so the delivery is retried every RETRY_S s (SIGALRM) until the
    interrupted code is ordinary Python again.
    """
    cls = _EXCEPTIONS.get(int(signum), Interrupt)
    if not _inside_compiled(frame) or not hasattr(signal, "setitimer"):
        _cancel_retry()
        raise cls
    signal.signal(signal.SIGALRM, functools.partial(_retry, int(signum)))
    signal.setitimer(signal.ITIMER_REAL, RETRY_S)


def _retry_pending() -> int | None:
    """Return the signal whose delivery a SIGALRM retry still holds back, or None."""
    if not hasattr(signal, "SIGALRM"):
        return None
    pending = signal.getsignal(signal.SIGALRM)
    if isinstance(pending, functools.partial) and pending.func is _retry:
        return int(pending.args[0])
    return None


def _cancel_retry() -> None:
    """Forget a held-back signal once one is delivered: one signal, one exception."""
    if _retry_pending() is not None:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, signal.SIG_IGN)


def _retry(signum: int, _alarm: int, frame) -> None:
    """SIGALRM handler of a held-back signal: deliver it (or wait once more)."""
    _raise_later(signum, frame)


def _exit_now(signum: int, _frame) -> None:
    """Signal handler before a command runs: nothing to clean up, exit at once."""
    try:
        os.write(2, b"Aborted!\n")
    finally:
        os._exit(128 + int(signum))


def exit_at_once() -> None:
    """Make SIGINT, SIGTERM and SIGHUP end the process at once with ``Aborted!``.

    For the start of the ``softobs`` command (the imports), when nothing is written yet;
    :func:`handled` takes over while a command runs. Ignored signals stay ignored.
    """
    if threading.current_thread() is not threading.main_thread():
        return
    for s in STOP_SIGNALS:
        with contextlib.suppress(ValueError, OSError):
            if signal.getsignal(s) != signal.SIG_IGN:
                signal.signal(s, _exit_now)


@contextlib.contextmanager
def handled():
    """Route SIGINT, SIGTERM and SIGHUP to a clean KeyboardInterrupt inside the block.

    For a command-line run, from the main thread (elsewhere the block runs unchanged);
    the previous handlers are restored at the end. A signal that is ignored (a
    background job's SIGINT, ``nohup``'s SIGHUP) stays ignored.

    Yields
    ------
    None
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    alarm = getattr(signal, "SIGALRM", None)
    try:
        if alarm is not None:
            old[alarm] = signal.getsignal(alarm)
        for s in STOP_SIGNALS:
            with contextlib.suppress(ValueError, OSError):
                if signal.getsignal(s) != signal.SIG_IGN:
                    old[s] = signal.signal(s, _raise_later)
        yield
    finally:
        if alarm is not None:
            signal.setitimer(signal.ITIMER_REAL, 0)
        held = _retry_pending()              # a signal still held back: deliver it now
        for s, h in old.items():
            signal.signal(s, h)
        if held is not None:
            raise _EXCEPTIONS.get(held, Interrupt)


@contextlib.contextmanager
def deferred():
    """Hold SIGINT, SIGTERM, SIGHUP (and SIGUSR1, SIGALRM) back for the block.

    Python runs signal handlers in the main thread only, so swapping the handlers for a
    recorder there makes the block atomic with respect to Ctrl-C and ``kill``: a signal
    that arrives inside is delivered (its previous handler called) when the block ends.
    A signal that is ignored (a worker's SIGINT, ``nohup``'s SIGHUP) stays ignored, so
    it cannot take the place of one that is not. In other threads the block runs
    unchanged.

    Yields
    ------
    None
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    old = {}
    try:
        for s in _DEFERRED:
            if signal.getsignal(s) != signal.SIG_IGN:     # an ignored signal stays so
                old[s] = signal.signal(s, lambda signum, _frame: got.append(signum))
        yield
    finally:
        with _blocked():           # here a signal waits until every handler is back
            for s, h in old.items():
                signal.signal(s, h)
        if got:
            signum = got[0]
            handler = old[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(signum)


@contextlib.contextmanager
def _blocked(signals=_DEFERRED):
    """Block ``signals`` in this thread while the block runs (POSIX; else nothing)."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, signals)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def as_worker(running, stopped) -> None:
    """Make this process a worker of a pool whose parent handles the stop signals.

    - SIGINT and SIGHUP are ignored: a Ctrl-C or a closed terminal reaches every process
      of the group, and the parent decides (it stops the pool with :func:`stop_workers`).
    - :data:`STOP_WORKER` (the parent's stop) calls ``stopped()``, so the worker starts no
      further log, and raises :class:`Interrupt` while ``running()`` is true (delivered
      when it is safe, as inside :func:`handled`): that log's clean-up runs once.
    - SIGTERM (the pool ending a worker, a ``kill`` of the worker, or, on Linux, its
      parent's death) does the same and raises :class:`Terminate`, whose catcher ends
      the process; between logs it ends the process at once (status 143).

    The signals are unblocked at the end (see :func:`held_for_children`).

    Parameters
    ----------
    running : callable
        ``running() -> bool``: whether the worker is running a log now.
    stopped : callable
        ``stopped() -> None``: called when a stop arrives.
    """
    if threading.current_thread() is not threading.main_thread():
        return
    for s in STOP_SIGNALS:
        with contextlib.suppress(ValueError, OSError):
            signal.signal(s, signal.SIG_IGN)

    def _stop(_signum, frame):
        stopped()
        if running():
            _raise_later(int(signal.SIGINT), frame)

    def _end(_signum, frame):
        stopped()
        if not running():
            os._exit(128 + int(signal.SIGTERM))
        _raise_later(int(signal.SIGTERM), frame)

    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, _end)
    if STOP_WORKER is not None:
        signal.signal(STOP_WORKER, _stop)
    _end_with_parent()
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _HELD)


def _end_with_parent() -> None:
    """Linux: SIGTERM this process when its parent dies (no orphaned worker runs on)."""
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM))           # PR_SET_PDEATHSIG
    except (OSError, AttributeError):                # pragma: no cover - no prctl
        return
    if os.getppid() == 1:                            # the parent died before the call
        os._exit(128 + int(signal.SIGTERM))


@contextlib.contextmanager
def held_for_children():
    """Block the stop signals in this process while it starts child processes.

    A child forked inside the block starts with them blocked (a signal then waits instead
    of reaching a handler it has not set yet); :func:`as_worker` unblocks them once its
    own handlers are in place. Here they are delivered when the block ends.

    Yields
    ------
    None
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    with _blocked(_HELD):
        yield


def stop_workers() -> None:
    """Send :data:`STOP_WORKER` to every child process (the workers of :func:`as_worker`)."""
    import multiprocessing

    if STOP_WORKER is None:
        return
    for child in multiprocessing.active_children():
        with contextlib.suppress(OSError):       # already gone
            os.kill(child.pid, STOP_WORKER)
