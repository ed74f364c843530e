"""Validators shared by every layer: each names the field it rejects, in one ``ValueError``."""

from __future__ import annotations

import numpy as np

__all__ = [
    "as_finite_array", "voltages", "positive", "non_negative", "positive_int", "non_negative_int",
    "nearest_index", "VOLTAGE_MAX", "LEVEL_MAX", "ESTIMATE_SLACK", "levels",
]

#: Highest level any quantity of the package may hold [cm]: ten metres, far above any laboratory tank.
LEVEL_MAX = 1000.0

#: How far below an empty tank a level estimate may go (a filter's estimate of a noisy empty tank) [cm].
ESTIMATE_SLACK = 1.0

#: Most voltage a pump takes [V]: the 0-10 V analogue range of a pump drive (the paper's limits are 0-6 V).
VOLTAGE_MAX = 10.0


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
        If ``x`` is not real numbers (booleans and complex numbers are
        refused), holds NaN or inf, or has the wrong last axis.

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
        raw = np.asarray(x)
        if raw.dtype.kind in "bc":  # a boolean is not a quantity, and a complex one loses its imaginary part
            raise ValueError(f"{name} must hold real numbers, got {'booleans' if raw.dtype.kind == 'b' else 'complex'}")
        arr = np.asarray(raw, dtype=float)
    except (TypeError, ValueError) as exc:
        if str(exc).startswith(name):
            raise
        raise ValueError(f"{name} must be numeric") from None
    if last is not None and (arr.ndim == 0 or arr.shape[-1] != last):
        raise ValueError(f"{name} must have shape (..., {last}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


def voltages(v, name: str = "v") -> np.ndarray:
    """Return ``v`` as a float array of pump voltages ``(..., 2)``: finite, in ``[0, VOLTAGE_MAX]``.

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
        On NaN/inf, a last axis other than 2, a negative voltage or one above
        :data:`VOLTAGE_MAX`.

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
    if np.any(v > VOLTAGE_MAX):
        raise ValueError(f"{name}: pump voltages are at most {VOLTAGE_MAX:g} V, got {v.max():.4g} V")
    return v


def levels(h, name: str = "h", estimate: bool = False) -> np.ndarray:
    """Return ``h`` as a float array of tank levels ``(..., 4)``: finite, in ``[0, LEVEL_MAX]``.

    Parameters
    ----------
    h : array_like
        Levels [cm], the last axis being the four tanks.
    name : str
        Argument name used in the error message.
    estimate : bool
        The levels may be estimates, which dip below an empty tank by their
        noise: down to ``-ESTIMATE_SLACK`` is taken (as an empty tank by the
        plant's equations).

    Returns
    -------
    numpy.ndarray
        The levels.

    Examples
    --------
    >>> levels([12.4, 12.7, 1.8, 1.4]).shape
    (4,)
    >>> levels([12.4, -5.0, 1.8, 1.4])
    Traceback (most recent call last):
    ...
    ValueError: h: levels lie in [0, 1000] cm, got -5 cm
    """
    h = as_finite_array(h, name, last=4)
    low = -ESTIMATE_SLACK if estimate else 0.0
    if np.any(h < low) or np.any(h > LEVEL_MAX):
        worst = h.min() if np.any(h < low) else h.max()
        raise ValueError(f"{name}: levels lie in [{low:g}, {LEVEL_MAX:g}] cm, got {worst:.4g} cm")
    return h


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
