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
import tempfile

import numpy as np

__all__ = ["as_finite_array", "positive", "non_negative", "positive_int", "non_negative_int", "atomic_write",
           "content_hash", "nearest_index"]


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
    (``KeyboardInterrupt`` included) the temporary file is removed. The
    folder is created if needed; the file gets the usual permissions of a
    new file (the umask applies).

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
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{os.path.basename(path)}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **({"newline": ""} if mode == "w" else {})) as fh:
            yield fh
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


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
