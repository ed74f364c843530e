r"""Prediction and tracking error metrics, defined once for the whole book.

For a reference (or true) signal :math:`y` and an estimate :math:`\hat y` over
:math:`n` samples:

.. math::

    \mathrm{RMSE} = \sqrt{\tfrac1n \textstyle\sum_k (y_k - \hat y_k)^2}, \qquad
    \mathrm{MAE} = \tfrac1n \textstyle\sum_k |y_k - \hat y_k|,

    \mathrm{NRMSE} = \frac{\mathrm{RMSE}}{\max y - \min y}, \qquad
    \mathrm{VAF} = \Bigl(1 - \frac{\operatorname{var}(y - \hat y)}{\operatorname{var}(y)}\Bigr)\cdot 100\,\%.

NRMSE normalises by the range of ``y``; this reproduces the arithmetic of the
paper's Table V (0.4403 cm / 6 cm = 0.0734). All functions reduce over
``axis`` (0 by default, one value per column).
"""

from __future__ import annotations

import numpy as np

from quadtank.core.validate import as_finite_array

__all__ = ["rmse", "mae", "nrmse", "vaf"]


def _pair(y, y_hat):
    y = as_finite_array(y, "y")
    y_hat = as_finite_array(y_hat, "y_hat")
    if y.shape != y_hat.shape:
        raise ValueError(f"y_hat must have the shape of y {y.shape}, got {y_hat.shape}")
    if y.size == 0:
        raise ValueError("y must not be empty")
    return y, y_hat


def rmse(y, y_hat, axis=0):
    """Root-mean-square error.

    Parameters
    ----------
    y : array_like
        Reference values.
    y_hat : array_like
        Predictions, same shape.
    axis : int or None
        Axis to average over.

    Returns
    -------
    numpy.ndarray or float
        The RMSE.

    Examples
    --------
    >>> float(rmse([0.0, 0.0, 0.0, 0.0], [1.0, -1.0, 1.0, -1.0]))
    1.0
    """
    y, y_hat = _pair(y, y_hat)
    return np.sqrt(np.mean((y - y_hat) ** 2, axis=axis))


def mae(y, y_hat, axis=0):
    """Mean absolute error.

    Parameters
    ----------
    y : array_like
        Reference values.
    y_hat : array_like
        Predictions, same shape.
    axis : int or None
        Axis to average over.

    Returns
    -------
    numpy.ndarray or float
        The MAE.

    Examples
    --------
    >>> float(mae([1.0, 2.0, 3.0], [2.0, 2.0, 1.0]))
    1.0
    """
    y, y_hat = _pair(y, y_hat)
    return np.mean(np.abs(y - y_hat), axis=axis)


def nrmse(y, y_hat, axis=0):
    """RMSE divided by the range ``max(y) - min(y)``.

    Parameters
    ----------
    y : array_like
        Reference values.
    y_hat : array_like
        Predictions, same shape.
    axis : int or None
        Axis to average over.

    Returns
    -------
    numpy.ndarray or float
        The NRMSE.

    Raises
    ------
    ValueError
        If ``y`` is constant along ``axis`` (the range is zero).

    Examples
    --------
    >>> float(nrmse([10.0, 16.0], [10.0, 16.0]))
    0.0
    """
    y, y_hat = _pair(y, y_hat)
    span = np.ptp(y, axis=axis)
    if np.any(span == 0):
        raise ValueError("y is constant: its range is zero, so NRMSE is undefined")
    return rmse(y, y_hat, axis=axis) / span


def vaf(y, y_hat, axis=0):
    """Variance accounted for, in percent: ``(1 - var(y - y_hat) / var(y)) * 100``.

    A constant offset does not lower VAF; only the variance of the error does.

    Parameters
    ----------
    y : array_like
        Reference values.
    y_hat : array_like
        Predictions, same shape.
    axis : int or None
        Axis to average over.

    Returns
    -------
    numpy.ndarray or float
        The VAF [%].

    Examples
    --------
    >>> float(vaf([1.0, 2.0, 3.0, 4.0], [1.5, 2.5, 3.5, 4.5]))
    100.0
    """
    y, y_hat = _pair(y, y_hat)
    var_y = np.var(y, axis=axis)
    if np.any(var_y == 0):
        raise ValueError("y is constant: its variance is zero, so VAF is undefined")
    return (1.0 - np.var(y - y_hat, axis=axis) / var_y) * 100.0
