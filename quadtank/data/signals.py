"""Excitation and noise signals (Section V-B).

Every draw comes from an explicit ``numpy.random.Generator``; the paper's
Mersenne Twister is ``make_rng(seed)``.
"""

from __future__ import annotations

import numpy as np

from quadtank.core.validate import as_finite_array, non_negative, positive

__all__ = ["make_rng", "random_steps", "add_noise"]


def make_rng(seed: int) -> np.random.Generator:
    """The paper's generator: ``Generator(MT19937(seed))``.

    Parameters
    ----------
    seed : int
        Non-negative seed.

    Returns
    -------
    numpy.random.Generator
        The generator.

    Examples
    --------
    >>> make_rng(100).uniform() == make_rng(100).uniform()
    True
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.Generator(np.random.MT19937(int(seed)))


def random_steps(
    rng: np.random.Generator,
    n_samples: int,
    dt: float,
    hold: float = 50.0,
    low: float = 0.0,
    high: float = 6.0,
    n_channels: int = 2,
) -> np.ndarray:
    """Random step sequence: a level uniform in ``[low, high]`` held for ``hold`` seconds.

    The paper calls it a PRBS; its levels are drawn uniformly, not from two
    values, which excites the square-root nonlinearity over the whole range.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the levels.
    n_samples : int
        Number of samples to return.
    dt : float
        Sampling period [s].
    hold : float
        Switching period [s]; must be a whole number of samples.
    low, high : float
        Range of the levels [V].
    n_channels : int
        Number of independent channels (pumps).

    Returns
    -------
    numpy.ndarray, shape (n_samples, n_channels)

    Examples
    --------
    >>> u = random_steps(make_rng(1), 30, dt=1.0, hold=10.0)
    >>> u.shape, len(np.unique(u[:, 0]))
    ((30, 2), 3)
    """
    positive(dt, "dt")
    positive(hold, "hold")
    if not high > low:
        raise ValueError(f"high must exceed low, got low={low}, high={high}")
    per = hold / dt
    if abs(per - round(per)) > 1e-9:
        raise ValueError(f"hold must be a whole number of samples of dt, got hold={hold}, dt={dt}")
    per = int(round(per))
    if n_samples < 1:
        raise ValueError(f"n_samples must be positive, got {n_samples}")
    n_segments = -(-n_samples // per)
    levels = rng.uniform(low, high, size=(n_segments, n_channels))
    return np.repeat(levels, per, axis=0)[:n_samples]


def add_noise(rng: np.random.Generator, x, sigma: float, low: float | None = None, high: float | None = None) -> np.ndarray:
    """Add white Gaussian noise of standard deviation ``sigma`` and clip to ``[low, high]``.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the noise.
    x : array_like
        Clean signal.
    sigma : float
        Noise standard deviation, non-negative.
    low, high : float, optional
        Clipping range.

    Returns
    -------
    numpy.ndarray
        The noisy signal.

    Examples
    --------
    >>> y = add_noise(make_rng(0), np.zeros(1000), 0.1, low=0.0)
    >>> bool(y.min() == 0.0 and 0.03 < y.mean() < 0.05)
    True
    """
    x = as_finite_array(x, "x")
    non_negative(sigma, "sigma")
    y = x + rng.normal(0.0, sigma, size=x.shape)
    if low is not None or high is not None:
        y = np.clip(y, low, high)
    return y
