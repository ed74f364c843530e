"""Stability of a bilinear model over the pump box: the worst spectral radius and the certificate."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from quadtank.core.validate import positive, positive_int
from quadtank.koopman.realisation import BilinearKoopman
from quadtank.koopman.spectra import check_box, quadratic_rate, spectral_radius

__all__ = ["worst_spectral_radius", "Certificate", "certify"]

#: Most grid points per input of :func:`worst_spectral_radius` (the grid has ``n ** n_input`` points).
MAX_GRID = 201
#: Most points of the whole grid, whatever the number of inputs.
MAX_GRID_POINTS = MAX_GRID ** 2
#: Tightest bisection tolerance of :func:`certify`: a rate near one has no finer float steps to bisect.
MIN_TOL = 1e-12


def worst_spectral_radius(model: BilinearKoopman, low: float = 0.0, high: float = 6.0, n: int = 25) -> tuple[float, np.ndarray]:
    r"""Largest :math:`\rho(A + \sum_j u_j B_j)` over a grid of the input box.

    Parameters
    ----------
    model : BilinearKoopman
        The model.
    low, high : float
        Bounds of every input [V].
    n : int
        Grid points per input.

    Returns
    -------
    radius : float
        The largest spectral radius on the grid.
    where : numpy.ndarray
        The input where it occurs [V].
    """
    if positive_int(n, "n") > MAX_GRID:
        raise ValueError(f"n must be at most {MAX_GRID} grid points per input, got {n}")
    check_box(low, high)
    if not isinstance(model, BilinearKoopman):
        raise ValueError(f"model must be a BilinearKoopman, got {type(model).__name__}")
    if n ** model.n_input > MAX_GRID_POINTS:
        raise ValueError(f"n: {n} points per input over {model.n_input} inputs is a grid of {n ** model.n_input:.3g} "
                         f"points, over {MAX_GRID_POINTS}")
    grid = np.linspace(low, high, n)
    best, arg = -1.0, None
    for u in itertools.product(grid, repeat=model.n_input):
        r = spectral_radius(model.transition(np.array(u)))
        if r > best:
            best, arg = r, np.array(u)
    return best, arg


@dataclass(frozen=True)
class Certificate:
    """What :func:`certify` proved about a bilinear model over an input box."""

    certified: bool  # a quadratic Lyapunov function proves a decay rate below one for every input sequence
    rho: float  # the proven decay rate per step (inf when there is no certificate) [-]
    P: np.ndarray | None  # the Lyapunov matrix: ||z_{k+1}||_P <= rho ||z_k||_P (None without a certificate)
    corner_radius: float  # the largest spectral radius at the box's corners, a lower bound of any rate [-]
    low: float  # input box [V]
    high: float  # [V]

    def describe(self) -> str:
        """One line: the proven rate, or why there is none."""
        if self.certified:
            return (f"certified: ||z||_P decays by at least {self.rho:.6f} per step for every input sequence in "
                    f"[{self.low:g}, {self.high:g}] V")
        return (f"no certificate: no quadratic Lyapunov function proves a rate below 1 (corner spectral radius "
                f"{self.corner_radius:.6f})")


def certify(model: BilinearKoopman, low: float = 0.0, high: float = 6.0, tol: float = 1e-6) -> Certificate:
    r"""A proof of stability over the input box for *any* input sequence, or the word that none was found.

    The lifted state evolves as :math:`z^+ = M(u) z + D u` with
    :math:`M(u) = A + \sum_j u_j B_j`, affine in :math:`u`, so over the box
    :math:`M(u)` ranges over the convex hull of the :math:`2^m` corner
    matrices :math:`M_v`. One :math:`P \succ 0` with
    :math:`M_v^\top P M_v \preceq \rho^2 P` at every corner gives
    :math:`\|M(u)\|_P \le \rho` for every :math:`u` in the box (the
    induced norm is convex in :math:`M`), hence
    :math:`\|z_{k+1}\|_P \le \rho \|z_k\|_P` for every input sequence: a
    decay, not just a stable matrix at each frozen input, which is all that
    :func:`worst_spectral_radius` checks. The smallest such :math:`\rho` is
    found by bisection over the linear matrix inequalities
    :math:`\begin{bmatrix}\rho^2 P & M_v^\top P\\ P M_v & P\end{bmatrix}\succeq 0`,
    :math:`P \succeq I` (CVXPY with Clarabel). The rate returned is not the
    solver's: it is recomputed exactly from the :math:`P` found,
    :math:`\rho = \max_v \|P^{1/2} M_v P^{-1/2}\|_2`.

    Parameters
    ----------
    model : BilinearKoopman
        The model.
    low, high : float
        Bounds of every input [V].
    tol : float
        Bisection tolerance on :math:`\rho`, at least :data:`MIN_TOL`.

    Returns
    -------
    Certificate
        ``certified`` with ``rho < 1`` and ``P``, or ``certified=False``.
    """
    if not isinstance(model, BilinearKoopman):
        raise ValueError(f"model must be a BilinearKoopman, got {type(model).__name__}")
    check_box(low, high)
    if not MIN_TOL <= positive(tol, "tol") < 0.1:
        raise ValueError(f"tol must be in [{MIN_TOL:g}, 0.1), got {tol!r}")
    if 2 ** model.n_input > MAX_GRID_POINTS:
        raise ValueError(f"model: {model.n_input} inputs give {2 ** model.n_input} corners, over {MAX_GRID_POINTS}")
    corners = corner_matrices(model, low, high)
    corner_radius = max(spectral_radius(M) for M in corners)
    none = Certificate(False, float("inf"), None, corner_radius, float(low), float(high))
    if corner_radius >= 1.0:  # a constant input at that corner already grows: no rate below one exists
        return none
    best = quadratic_rate(corners, corner_radius, 1.0, tol)
    if best is None or best[0] >= 1.0:
        return none
    return Certificate(True, float(best[0]), best[1], corner_radius, float(low), float(high))


def corner_matrices(model: BilinearKoopman, low: float, high: float) -> list:
    """The transition matrices :math:`M_v` at the :math:`2^m` corners of the input box."""
    return [model.transition(np.array(c, dtype=float)) for c in itertools.product((low, high), repeat=model.n_input)]
