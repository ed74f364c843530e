"""Worker counts, compute threads and the allocator's kept memory."""

from __future__ import annotations

import contextlib
import os

from quadtank.core.validate import positive_int

__all__ = ["THREADS_ENV", "MAX_JOBS", "check_jobs", "compute_threads", "thread_limit", "keep_freed_memory"]

THREADS_ENV = "QUADTANK_THREADS"  # compute threads of this process (default: the cores it may run on)

MAX_JOBS = 64  #: most parallel workers one call may start


def check_jobs(n_jobs, name: str = "n_jobs") -> int:
    """Validate a count of parallel workers: an integer in ``[1, MAX_JOBS]``.

    Parameters
    ----------
    n_jobs : int
        The count.
    name : str
        Field name in the error message.

    Returns
    -------
    int
        The count.
    """
    n = positive_int(n_jobs, name)
    if n > MAX_JOBS:
        raise ValueError(f"{name} must be at most {MAX_JOBS} (one worker each), got {n}")
    return n


def compute_threads(workers: int = 1) -> int:
    """Compute threads for each of ``workers`` concurrent workers of this process.

    The budget is ``$QUADTANK_THREADS`` when set, else ``$OMP_NUM_THREADS``,
    else the cores this process may run on (its CPU affinity). It is split
    evenly between the workers, at least one thread each. The count never
    depends on the machine's momentary load, so a training gives the same
    weights however busy the machine is.

    Parameters
    ----------
    workers : int
        Workers that compute at the same time (Optuna's ``n_jobs``, for example).

    Returns
    -------
    int
        Threads per worker.
    """
    workers = positive_int(workers, "workers")
    for env in (THREADS_ENV, "OMP_NUM_THREADS"):
        value = os.environ.get(env, "").strip()
        if value:
            try:
                budget = int(value)
            except ValueError:
                raise ValueError(f"${env} must be a positive integer, got {value!r}") from None
            if budget < 1:
                raise ValueError(f"${env} must be a positive integer, got {value!r}")
            break
    else:
        budget = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, budget // workers)


_LIMITS = []  # thread limits of the enclosing thread_limit sections, innermost last


@contextlib.contextmanager
def thread_limit(threads: int):
    """Run a section with at most ``threads`` BLAS, OpenMP and torch threads; restore them afterwards.

    Nested sections keep the smaller limit, so a pool that gives each of
    its workers one thread is not overridden by a training inside it.

    Parameters
    ----------
    threads : int
        Thread limit of the section.
    """
    import sys

    import threadpoolctl

    n = positive_int(threads, "threads")
    if _LIMITS:
        n = min(n, _LIMITS[-1])
    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else None
    _LIMITS.append(n)
    try:
        with threadpoolctl.threadpool_limits(n):
            if torch is not None:
                torch.set_num_threads(n)
            yield n
    finally:
        _LIMITS.pop()
        if torch is not None:
            torch.set_num_threads(before)


#: glibc's ``mallopt`` parameters and the values :func:`keep_freed_memory` sets.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3

KEPT_HEAP = 256 << 20  #: freed memory at the top of the heap that is kept, not returned to the system [bytes]

MMAP_ABOVE = 32 << 20  #: blocks at least this large are still mapped on their own (glibc's largest automatic value) [bytes]

_KEPT = []  # whether this process's allocator was set (True), or cannot be (False); empty: not tried


def keep_freed_memory() -> bool:
    """Let this process reuse the memory it frees instead of returning it to the system at once.

    A full-batch training allocates and frees the same large tensors at
    every iteration. glibc's allocator returns the top of its heap to the
    system whenever more than twice the largest recent block lies free
    there, so every iteration faults its tensors' pages in again and has
    the kernel zero them, a part of every PINN epoch on the book's
    record. This keeps up to :data:`KEPT_HEAP` bytes of freed heap, and
    leaves blocks from :data:`MMAP_ABOVE` bytes up mapped on their own, as
    glibc itself does at most. Only where the memory comes from changes:
    every result stays the same to the last bit.

    The setting holds for the rest of the process (glibc has no way back
    to its automatic thresholds). Where the C library is not glibc it does
    nothing.

    Returns
    -------
    bool
        Whether the allocator is (now) set so.
    """
    if not _KEPT:
        try:
            os.confstr("CS_GNU_LIBC_VERSION")  # raises where the C library is not glibc
            import ctypes

            libc = ctypes.CDLL(None)
            ok = bool(libc.mallopt(_M_MMAP_THRESHOLD, MMAP_ABOVE)) and bool(libc.mallopt(_M_TRIM_THRESHOLD, KEPT_HEAP))
        except (ValueError, OSError, AttributeError):
            ok = False
        _KEPT.append(ok)
    return _KEPT[0]
