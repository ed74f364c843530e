"""Validators, the atomic writer and the content hash shared by the package.

Every public entry point checks its arguments with these helpers, so a bad
value is rejected the same way everywhere: a :class:`ValueError` that names
the field. The module sits in the bottom layer and imports nothing from the
package.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import signal
import tempfile
import threading

import numpy as np

__all__ = ["as_finite_array", "voltages", "positive", "non_negative", "positive_int", "non_negative_int", "atomic_write",
           "sweep_temporaries", "pending_temporaries", "terminate_on_sigterm", "terminated", "sigterm_deferred",
           "sigterm_allowed",
           "writable_path", "content_hash", "describe", "nearest_index", "THREADS_ENV", "MAX_JOBS", "compute_threads",
           "thread_limit", "check_jobs", "keep_freed_memory"]

#: Mark in the name of every temporary file the package writes (only such files are ever swept).
TEMPORARY_MARK = "quadtank-tmp-"
THREADS_ENV = "QUADTANK_THREADS"  # compute threads of this process (default: the cores it may run on)
MAX_JOBS = 64  # most parallel workers one call may start


def as_finite_array(x, name: str, last: int | None = None) -> np.ndarray:
    """Return ``x`` as a float array, rejecting NaN/inf and wrong trailing sizes.

    Parameters
    ----------
    x : array_like
        Value to check.
    name : str
        Name used in the error message.
    last : int, optional
        Required size of the last axis.

    Returns
    -------
    numpy.ndarray
        ``x`` as a float array.

    Raises
    ------
    ValueError
        If ``x`` is not numeric, holds NaN or inf, or has the wrong last axis.

    Examples
    --------
    >>> as_finite_array([1, 2], "v", last=2)
    array([1., 2.])
    >>> as_finite_array([1, float("nan")], "v")
    Traceback (most recent call last):
    ...
    ValueError: v must be finite (no NaN or inf)
    """
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric") from exc
    if last is not None and (arr.ndim == 0 or arr.shape[-1] != last):
        raise ValueError(f"{name} must have shape (..., {last}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


def voltages(v, name: str = "v") -> np.ndarray:
    """Return ``v`` as a float array of pump voltages ``(..., 2)``: finite and never negative.

    Parameters
    ----------
    v : array_like
        Voltages [V], the last axis being the two pumps.
    name : str
        Argument name used in the error message.

    Returns
    -------
    numpy.ndarray
        The voltages.

    Raises
    ------
    ValueError
        On NaN/inf, a last axis other than 2, or a negative voltage.

    Examples
    --------
    >>> voltages([[3.0, 2.5]]).shape
    (1, 2)
    >>> voltages([3.0, -1.0])
    Traceback (most recent call last):
    ...
    ValueError: v: pump voltages cannot be negative, got -1 V
    """
    v = as_finite_array(v, name, last=2)
    if np.any(v < 0):
        raise ValueError(f"{name}: pump voltages cannot be negative, got {v.min():.4g} V")
    return v


def _real(value, name: str) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc


def positive(value, name: str) -> float:
    """Reject non-positive or non-finite scalars, naming the field.

    Parameters
    ----------
    value : float
        Value to check.
    name : str
        Name used in the error message.

    Returns
    -------
    float
        ``value`` as a float.

    Examples
    --------
    >>> positive(0.2, "dt")
    0.2
    >>> positive(0, "dt")
    Traceback (most recent call last):
    ...
    ValueError: dt must be positive and finite, got 0
    """
    v = _real(value, name)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return v


def non_negative(value, name: str) -> float:
    """Reject negative or non-finite scalars, naming the field.

    Parameters
    ----------
    value : float
        Value to check.
    name : str
        Name used in the error message.

    Returns
    -------
    float
        ``value`` as a float.

    Examples
    --------
    >>> non_negative(0, "sigma_y")
    0.0
    >>> non_negative(float("nan"), "sigma_y")
    Traceback (most recent call last):
    ...
    ValueError: sigma_y must be non-negative and finite, got nan
    """
    v = _real(value, name)
    if not np.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be non-negative and finite, got {value!r}")
    return v


def _integer(value, name: str, low: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer, float, np.floating)):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    if not np.isfinite(value) or int(value) != value or value < low:
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return int(value)


def positive_int(value, name: str) -> int:
    """Reject anything but a positive whole number (``True`` and ``2.5`` included), naming the field.

    Parameters
    ----------
    value : int
        Value to check.
    name : str
        Name used in the error message.

    Returns
    -------
    int
        ``value`` as an int.

    Examples
    --------
    >>> positive_int(4, "stride")
    4
    >>> positive_int(0.5, "stride")
    Traceback (most recent call last):
    ...
    ValueError: stride must be a positive integer, got 0.5
    """
    return _integer(value, name, 1, "a positive integer")


def non_negative_int(value, name: str) -> int:
    """Reject anything but a non-negative whole number, naming the field.

    Parameters
    ----------
    value : int
        Value to check.
    name : str
        Name used in the error message.

    Returns
    -------
    int
        ``value`` as an int.

    Examples
    --------
    >>> non_negative_int(0, "lbfgs_iterations")
    0
    """
    return _integer(value, name, 0, "a non-negative integer")


@contextlib.contextmanager
def atomic_write(path, mode: str = "wb"):
    """Open a hidden temporary file beside ``path`` and move it over ``path`` on success.

    A reader never sees a partial file: the data appear under ``path`` only
    once the block has finished without an exception. On any exception
    (``KeyboardInterrupt`` included, and SIGTERM in the command line, which
    turns it into ``SystemExit``) the temporary file is removed. A process
    killed outright leaves a hidden ``.<name>.<pid>.quadtank-tmp-<random>.tmp``
    behind; :func:`sweep_temporaries` removes it on the next write of the same
    file (or the next batch in its folder), once that process has ended and
    only if this user owns it. The folder is created if needed; the file gets
    the usual permissions of a new file (the umask applies). A symbolic link
    at ``path`` is followed: the file it names is replaced.

    Parameters
    ----------
    path : str or os.PathLike
        Target file.
    mode : {"wb", "w"}
        Binary or text mode of the temporary file.

    Yields
    ------
    file object
        The open temporary file.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "out.txt"
    >>> with atomic_write(target, "w") as fh:
    ...     _ = fh.write("done")
    >>> target.read_text()
    'done'
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
    path = os.path.realpath(writable_path(path, "path"))  # a symbolic link: the file it names is replaced
    folder = os.path.dirname(path)
    os.makedirs(folder, exist_ok=True)
    sweep_temporaries(folder, os.path.basename(path))  # what a killed earlier write of this file left behind
    tmp = None
    try:
        with _uninterrupted():  # a SIGTERM now is raised once the name below is kept, never in between
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{os.path.basename(path)}.{os.getpid()}.{TEMPORARY_MARK}",
                                       suffix=".tmp")
        with os.fdopen(fd, mode, **({"newline": ""} if mode == "w" else {})) as fh:
            yield fh
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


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
    with _uninterrupted():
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
def _uninterrupted():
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


def _temporary_pattern(name: str | None = None):
    """The names :func:`atomic_write` gives its temporaries (of ``name``, or of any file); group 1 is the writer's pid."""
    import re

    target = re.escape(name) if name is not None else ".+"
    return re.compile(rf"\.{target}\.(\d+)\.{re.escape(TEMPORARY_MARK)}[^/]+\.tmp")


def sweep_temporaries(folder, name: str | None = None) -> int:
    """Remove the temporary files :func:`atomic_write` left in ``folder`` for processes that no longer run.

    Only files with the package's own mark (``.<name>.<pid>.quadtank-tmp-*.tmp``),
    owned by this user and left by a process that has ended are removed:
    another program's ``.tmp`` file, or a user's, is never touched.

    Parameters
    ----------
    folder : str or os.PathLike
        Folder to sweep (nothing happens if it does not exist).
    name : str, optional
        Only the temporaries of this target file.

    Returns
    -------
    int
        How many files were removed.
    """
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        return 0
    pattern = _temporary_pattern(name)
    removed = 0
    for entry in os.listdir(folder):
        m = pattern.fullmatch(entry)
        if not m or _alive(int(m.group(1))):
            continue
        full = os.path.join(folder, entry)
        try:
            st = os.lstat(full)
            if st.st_uid != os.getuid() or not os.path.isfile(full) or os.path.islink(full):
                continue
            os.unlink(full)
            removed += 1
        except FileNotFoundError:
            pass
    return removed


def pending_temporaries(folder) -> list:
    """The package's temporary files in ``folder`` (of writes still under way, or of processes not yet swept).

    Parameters
    ----------
    folder : str or os.PathLike
        Folder to look in.

    Returns
    -------
    list of str
        Their names.
    """
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        return []
    pattern = _temporary_pattern()
    return sorted(name for name in os.listdir(folder) if pattern.fullmatch(name))


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def writable_path(path, name: str) -> str:
    """Check, before any long work, that a file can be written at ``path``; ``ValueError`` naming ``name`` if not.

    Only a regular file or a new name will do: a directory, a device, a FIFO
    or a socket at ``path`` is refused (a symbolic link is followed to what it
    names, and that is checked). The folder is probed by creating and removing
    a temporary file in it, so a place that cannot hold files (``/proc``, a
    read-only mount) is refused now, not after the work.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write later.
    name : str
        The option or argument that gave it.

    Returns
    -------
    str
        ``path``.
    """
    import stat

    path = os.fspath(path)
    if not path:
        raise ValueError(f"{name} must be a file name, got an empty string")
    if os.path.isdir(path) or path.endswith(os.sep):
        raise ValueError(f"{name}: {path} is a directory, not a file")
    target = os.path.realpath(path)
    if os.path.lexists(target):
        mode = os.stat(target).st_mode
        if not stat.S_ISREG(mode):
            raise ValueError(f"{name}: {path} is not a regular file (a device, FIFO, socket or directory is never "
                             "replaced)")
    folder = os.path.dirname(target)
    existing = folder
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        raise ValueError(f"{name}: cannot create {folder}: {existing} is a file")
    if not os.access(existing, os.W_OK | os.X_OK) or (os.path.exists(target) and not os.access(target, os.W_OK)):
        raise ValueError(f"{name}: {path} is not writable")
    with _uninterrupted():  # what os.access cannot see: a file system that takes no new files
        try:
            fd, probe = tempfile.mkstemp(dir=existing, prefix=".quadtank-probe-")
        except OSError as exc:
            raise ValueError(f"{name}: cannot write in {existing} ({exc.strerror})") from None
        os.close(fd)
        os.unlink(probe)
    return path


def content_hash(*arrays, **settings) -> str:
    """A short hash of arrays and settings: the key of every cache entry.

    Parameters
    ----------
    *arrays : array_like
        Arrays hashed by shape and float64 content.
    **settings
        Settings hashed as sorted JSON (``str`` for anything JSON lacks).

    Returns
    -------
    str
        The first 16 hex digits of a SHA-256.

    Examples
    --------
    >>> content_hash([1.0, 2.0], kind="x") == content_hash([1.0, 2.0], kind="x")
    True
    >>> content_hash([1.0, 2.0], kind="x") == content_hash([1.0, 2.5], kind="x")
    False
    """
    digest = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        digest.update(str(a.shape).encode())
        digest.update(a.tobytes())
    digest.update(json.dumps(settings, sort_keys=True, default=str).encode())
    return digest.hexdigest()[:16]


def describe(obj, _depth: int = 0):
    """A JSON-ready description of everything an object holds, for :func:`content_hash`.

    Arrays become their shape and a hash of their bytes, dataclasses and
    plain objects their fields (private ``_`` attributes left out: caches),
    functions their name and compiled code. A class may list attributes that
    do not change what it computes (a training history) in ``describe_skip``.
    Two objects that predict alike
    but were built differently may describe differently; two that describe
    alike hold the same numbers.

    Parameters
    ----------
    obj : object
        A model, a settings dataclass, an array, a number...
    _depth : int
        Nesting level reached (internal; deep structures are refused).

    Returns
    -------
    object
        Nested lists, dicts, strings and numbers.

    Examples
    --------
    >>> describe({"a": 1.0, "b": (2, "x")})
    {'a': '1.0', 'b': [2, 'x']}
    """
    import dataclasses
    import types

    if _depth > 12:
        raise ValueError("obj: nested too deeply to describe")
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, float):
        return repr(obj)
    if isinstance(obj, (np.integer, np.floating)):
        return repr(obj.item())
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        return {"array": list(a.shape), "dtype": str(a.dtype), "sha": hashlib.sha256(a.tobytes()).hexdigest()[:16]}
    if isinstance(obj, (list, tuple)):
        return [describe(v, _depth + 1) for v in obj]
    if isinstance(obj, dict):
        return {str(k): describe(v, _depth + 1) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, (types.FunctionType, types.MethodType)):
        code = getattr(obj, "__code__", None)
        return {"function": getattr(obj, "__qualname__", repr(obj)),
                "code": hashlib.sha256(code.co_code + repr(code.co_consts).encode()).hexdigest()[:16] if code else ""}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
        return {"type": type(obj).__qualname__, "fields": describe(fields, _depth + 1)}
    if hasattr(obj, "__dict__"):
        skip = set(getattr(type(obj), "describe_skip", ()))
        state = {k: v for k, v in vars(obj).items() if not k.startswith("_") and k not in skip}
        return {"type": f"{type(obj).__module__}.{type(obj).__qualname__}", "state": describe(state, _depth + 1)}
    return {"type": type(obj).__qualname__, "repr": repr(obj)}


def nearest_index(t, time_s: float) -> int:
    """Index of the sample of the time grid ``t`` nearest to ``time_s``.

    Parameters
    ----------
    t : array_like
        Sample times [s].
    time_s : float
        Time to look up [s].

    Returns
    -------
    int
        The index.

    Examples
    --------
    >>> nearest_index([0.0, 0.2, 0.4], 0.25)
    1
    """
    return int(np.argmin(np.abs(np.asarray(t, dtype=float) - time_s)))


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
KEPT_HEAP = 256 << 20  # freed memory at the top of the heap that is kept, not returned to the system [bytes]
MMAP_ABOVE = 32 << 20  # blocks at least this large are still mapped on their own (glibc's largest automatic value) [bytes]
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
