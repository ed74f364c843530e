"""SIGTERM deferral: sections a termination must not cut in half."""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["sigterm_deferred", "sigterm_allowed", "terminate_on_sigterm", "terminated"]


_STATE = threading.local()  # per thread: depth of the sections a SIGTERM must not interrupt

_PENDING = []  # a SIGTERM that arrived inside one

_RECEIVED = []  # signals the SIGTERM handler has received


def _depth() -> int:
    return getattr(_STATE, "depth", 0)


def _main() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def sigterm_deferred():
    """Hold a SIGTERM (of :func:`terminate_on_sigterm`) back inside this block, except in :func:`sigterm_allowed`.

    For code that calls a library whose bookkeeping a SIGTERM must not cut
    in two (an Optuna trial between its creation and its first heartbeat):
    the signal then lands only where the caller allows it, or when the block
    ends. Python runs signal handlers in the main thread, so only the main
    thread's sections count; in other threads the block changes nothing.

    Yields
    ------
    None
        Nothing.
    """
    with uninterrupted():
        yield


@contextlib.contextmanager
def sigterm_allowed():
    """Inside :func:`sigterm_deferred`, let a SIGTERM through again (one held back lands at once).

    Yields
    ------
    None
        Nothing.
    """
    saved, _STATE.depth = _depth(), 0
    try:
        if _PENDING and _main():
            raise SystemExit(128 + _PENDING.pop())
        yield
    finally:
        _STATE.depth = saved


@contextlib.contextmanager
def uninterrupted():
    _STATE.depth = _depth() + 1
    try:
        yield
    finally:
        _STATE.depth = _depth() - 1
    if _PENDING and not _depth() and _main():
        raise SystemExit(128 + _PENDING.pop())


def terminate_on_sigterm():
    """Turn SIGTERM into ``SystemExit(143)``, so every ``finally`` runs: temporary files go, workers stop.

    Inside the few instructions where :func:`atomic_write` creates its
    temporary file and keeps its name, the exit waits until the name is
    kept. Call it from the main thread (the command line does).

    Returns
    -------
    object
        The previous handler, for :func:`signal.signal`.
    """
    def handler(signum, frame):
        _RECEIVED.append(signum)
        if _depth():  # the handler runs in the main thread: its sections count
            _PENDING.append(signum)
            return
        raise SystemExit(128 + signum)

    _RECEIVED.clear()  # counted from this installation on
    return signal.signal(signal.SIGTERM, handler)


def terminated() -> bool:
    """Whether the handler of :func:`terminate_on_sigterm` has received a SIGTERM since it was installed.

    Returns
    -------
    bool
        True once a SIGTERM arrived.
    """
    return bool(_RECEIVED)
