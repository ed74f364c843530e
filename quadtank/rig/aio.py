"""Running the rig's asyncio code from anywhere: a script, a test, or a Jupyter kernel whose loop already runs.

asyncua is asyncio. A script runs its coroutines with :func:`asyncio.run`;
inside Jupyter an event loop already runs in the main thread, and
:func:`asyncio.run` refuses. :func:`run` takes either path: without a
running loop it runs the coroutine here (SIGINT and SIGTERM go to
:class:`Stop`), with one it runs it in a thread of its own and turns a
KeyboardInterrupt of the waiting thread (the kernel's interrupt) into the
same request to stop, then waits for the coroutine to finish its cleanup.
"""

from __future__ import annotations

import asyncio
import signal
import threading

__all__ = ["Stop", "run"]


class Stop:
    """A request to stop, from a signal or an interrupt: the coroutine watches ``event``."""

    def __init__(self):
        self.received = []  # the signals that asked to stop
        self.event = None  # asyncio.Event of the running loop
        self._loop = None

    def bind(self) -> asyncio.Event:
        """Bind to the running loop (call first thing in the coroutine).

        Returns
        -------
        asyncio.Event
            Set when a stop is requested.
        """
        self._loop = asyncio.get_running_loop()
        self.event = asyncio.Event()
        if self.received:
            self.event.set()
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._loop.add_signal_handler(sig, self.request, sig)
        return self.event

    def request(self, signum: int) -> None:
        """Ask the coroutine to stop (from any thread).

        Parameters
        ----------
        signum : int
            The signal that asks.
        """
        self.received.append(int(signum))
        if self._loop is not None and self.event is not None:
            self._loop.call_soon_threadsafe(self.event.set)


def run(make, stop: Stop | None = None):
    """Run the coroutine ``make()`` to its end, here or in a thread of its own (see the module's docstring).

    Parameters
    ----------
    make : callable
        Returns the coroutine.
    stop : Stop, optional
        Where a signal or an interrupt is sent; the coroutine binds it.

    Returns
    -------
    object
        What the coroutine returns; what it raises is raised here.
    """
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)} \
            if threading.current_thread() is threading.main_thread() else {}
        try:
            return asyncio.run(make())
        finally:
            for sig, handler in saved.items():
                signal.signal(sig, handler)
    out = {}

    def target():
        try:
            out["value"] = asyncio.run(make())
        except BaseException as exc:  # handed to the waiting thread
            out["error"] = exc

    worker = threading.Thread(target=target, name="quadtank-rig", daemon=True)
    worker.start()
    interrupted = False
    while worker.is_alive():
        try:
            worker.join(0.1)
        except KeyboardInterrupt:
            interrupted = True
            if stop is not None:
                stop.request(signal.SIGINT)
    if "error" in out:
        raise out["error"]
    if interrupted and stop is None:
        raise KeyboardInterrupt
    return out.get("value")
