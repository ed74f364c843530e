"""Spectral radii and Lyapunov rates of the corner matrices of a bilinear model."""

from __future__ import annotations

import warnings

import numpy as np

from quadtank.core.validate import VOLTAGE_MAX

__all__ = ["spectral_radius"]


def spectral_radius(M) -> float:
    """Largest eigenvalue modulus of a square matrix.

    Parameters
    ----------
    M : array_like, shape (n, n)
        The matrix.

    Returns
    -------
    float
        :math:`\\max_i |\\lambda_i(M)|`.
    """
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(M, dtype=float)))))


def check_box(low: float, high: float) -> None:
    """The input box's bounds: pump voltages with ``0 <= low <= high <= VOLTAGE_MAX``; a ``ValueError`` otherwise."""
    if isinstance(low, bool) or isinstance(high, bool) or not (np.isfinite(low) and np.isfinite(high)
                                                               and 0.0 <= low <= high <= VOLTAGE_MAX):
        raise ValueError(f"low and high must be pump voltages with 0 <= low <= high <= {VOLTAGE_MAX:g} V, "
                         f"got {low!r}, {high!r}")


def lyapunov(corners, rho: float):
    """``(rate, P)`` for a ``P >= I`` with ``M_v' P M_v <= rho^2 P`` at every corner (rate exact), or None."""
    import cvxpy as cp

    n = corners[0].shape[0]
    scale = max(1.0, max(np.abs(M).max() for M in corners))
    P = cp.Variable((n, n), symmetric=True)
    cons = [P >> np.eye(n)]
    for M in corners:
        Ms = M / scale
        block = cp.bmat([[(rho / scale) ** 2 * P, Ms.T @ P], [P @ Ms, P]])
        cons.append((block + block.T) / 2 >> 0)
    problem = cp.Problem(cp.Minimize(cp.trace(P)), cons)
    try:
        with warnings.catch_warnings():  # an inaccurate solve is fine: the rate is recomputed exactly
            warnings.simplefilter("ignore", UserWarning)
            problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:
        return None
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or P.value is None:
        return None
    return proven_rate(P.value, corners)


def quadratic_rate(corners, lo: float, hi: float, tol: float):
    """The smallest proven rate found by bisection over ``[lo, hi]``: ``(rate, P)``, or None when ``hi`` fails."""
    best, cap = None, hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        found = lyapunov(corners, mid)
        if found is not None and found[0] < cap:
            best = found if best is None or found[0] < best[0] else best
            hi = min(mid, found[0])
        else:
            lo = mid
    return best


def proven_rate(P: np.ndarray, corners) -> tuple | None:
    """``(max_v ||P^(1/2) M_v P^(-1/2)||_2, P)`` computed exactly, or None when ``P`` is not positive definite."""
    P = 0.5 * (P + P.T)
    w, V = np.linalg.eigh(P)
    if not np.all(np.isfinite(w)) or w.min() <= 0:
        return None
    half, inv_half = (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T
    rate = max(np.linalg.norm(half @ M @ inv_half, 2) for M in corners)
    return float(rate), P
