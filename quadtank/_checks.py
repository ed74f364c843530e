"""Input validation shared by the package (private)."""

from __future__ import annotations

import numpy as np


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


def positive(value: float, name: str) -> float:
    """Reject non-positive or non-finite scalars, naming the field."""
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return float(value)
