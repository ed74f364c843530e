"""Regressors: ridge and the stability-constrained ridge."""

from __future__ import annotations

import itertools
import warnings

import numpy as np

from quadtank.core.validate import as_finite_array, non_negative, positive, positive_int
from quadtank.koopman.spectra import check_box, proven_rate, quadratic_rate, spectral_radius

__all__ = ["PAPER_ALPHA", "MAX_STABLE_OBSERVABLES", "ridge", "Ridge", "StableRidgeError", "StableRidge"]

PAPER_ALPHA = 8.8e-7  # ridge regularisation alpha_1 (Table II) [-]

#: Most observables :class:`StableRidge` fits: its semidefinite programmes grow with the square of the lifted
#: size, and at Table II's 32 one fit takes longer than a quarter of an hour on two cores.
MAX_STABLE_OBSERVABLES = 16


def ridge(X, Y, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Ridge regression ``W = argmin ||Y - X W||_F^2 + alpha ||W||_F^2`` on RMS-scaled columns.

    Each column of ``X`` is divided by its RMS :math:`s_i` first (all-zero
    columns are left alone); the ridge problem is solved in those units by an
    SVD (stable even when columns repeat, as ``h`` and ``|h|`` do) and the
    weights are mapped back, ``W = W_s / s``.

    Parameters
    ----------
    X : array_like, shape (n, p)
        Regressors.
    Y : array_like, shape (n, q)
        Targets.
    alpha : float
        Ridge penalty, non-negative.

    Returns
    -------
    W : numpy.ndarray, shape (p, q)
        Weights in the original units, ``Y ≈ X @ W``.
    singular_values : numpy.ndarray
        Singular values of the scaled regressor matrix.

    Examples
    --------
    >>> X = np.random.default_rng(0).normal(size=(50, 3)); W0 = np.arange(6.0).reshape(3, 2)
    >>> bool(np.allclose(ridge(X, X @ W0, 0.0)[0], W0))
    True
    """
    X = as_finite_array(X, "X")
    Y = as_finite_array(Y, "Y")
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0]:
        raise ValueError(f"X and Y must be 2-D with the same number of rows, got {X.shape} and {Y.shape}")
    s, U, S, Vt, keep = _scaled_svd(X, non_negative(alpha, "alpha"))
    Ws = _ridge_scaled(U, S, Vt, keep, Y, alpha)
    return Ws / s[:, None], S


def _scaled_svd(X: np.ndarray, alpha: float):
    """``(s, U, S, Vt, keep)``: the RMS of each column (1 for an all-zero one), the SVD of ``X / s`` and the kept directions."""
    s = np.sqrt(np.mean(X ** 2, axis=0))
    s[s == 0] = 1.0
    U, S, Vt = np.linalg.svd(X / s, full_matrices=False)
    keep = S > S[0] * 1e-13 if alpha == 0 else np.ones_like(S, dtype=bool)
    return s, U, S, Vt, keep


def _ridge_scaled(U, S, Vt, keep, Y, alpha: float) -> np.ndarray:
    """The ridge weights in the scaled units of :func:`_scaled_svd`."""
    filt = np.where(keep, S / (S ** 2 + alpha), 0.0)
    return Vt.T @ (filt[:, None] * (U.T @ Y))


class Ridge:
    """The regressor of both realisations: :func:`ridge` with a fixed penalty.

    Any object with the same ``fit(X, Y)`` method can take its place in
    :func:`fit_bilinear` and :func:`fit_linear`.

    Parameters
    ----------
    alpha : float
        Ridge penalty, non-negative.

    Examples
    --------
    >>> X = np.eye(3); Ridge(0.0).fit(X, 2 * X)
    array([[2., 0., 0.],
           [0., 2., 0.],
           [0., 0., 2.]])
    """

    def __init__(self, alpha: float = PAPER_ALPHA):
        self.alpha = non_negative(alpha, "alpha")
        self.singular_values = np.zeros(0)

    def fit(self, X, Y) -> np.ndarray:
        """Weights ``W`` with ``Y ≈ X @ W``; the singular values are kept in ``singular_values``.

        Parameters
        ----------
        X : array_like, shape (n, p)
            Regressors.
        Y : array_like, shape (n, q)
            Targets.

        Returns
        -------
        numpy.ndarray, shape (p, q)
            The weights.
        """
        W, self.singular_values = ridge(X, Y, self.alpha)
        return W

    def __repr__(self) -> str:
        return f"Ridge(alpha={self.alpha!r})"


class StableRidgeError(ValueError):
    """:class:`StableRidge` found no solution: the solver failed or left the constraint."""


class StableRidge:
    r"""Ridge regression of the bilinear dynamics constrained to a certified decay over the input box.

    The regressor of :func:`fit_bilinear` for a model that :func:`certify`
    must prove stable. It minimises the same objective as :class:`Ridge`,
    :math:`\|Z^+ - X W\|_F^2 + \alpha \|W_s\|_F^2` on RMS-scaled
    columns, subject to :math:`\|P^{1/2} M_v(W) P^{-1/2}\|_2 \le \rho` at
    every corner :math:`v` of the box, where
    :math:`M_v(W) = A + \sum_j v_j B_j` is linear in :math:`W`. For a fixed
    :math:`P` that is a convex problem (a second-order cone objective and
    linear matrix inequalities); :math:`P` and :math:`W` are improved in
    turn, as in the Lyapunov-constrained regression of pykoop
    (Dahdah and Forbes): with :math:`W` fixed, the bisection of
    :func:`certify` finds the :math:`P` with the smallest rate, which leaves
    room for the next :math:`W` step. Each step keeps the previous
    :math:`W` feasible, so the objective never increases. The first
    :math:`P` is the quadratic-rate matrix of the unconstrained fit (whatever
    its rate, found up to twice its spectral radius), so the first step does
    at least as well as that fit with :math:`A` and the :math:`B_j` scaled
    down into the constraint, rather than starting from zero.

    When the unconstrained fit already has a proven rate of at most
    :math:`\rho`, it is returned as it is: the constraint does not bind.

    Parameters
    ----------
    alpha : float
        Ridge penalty, non-negative.
    n_input : int
        Inputs :math:`m` of the bilinear model; the regressors are
        :math:`[z, z u_1, \dots, z u_m, u]`.
    low, high : float
        Bounds of every input [V].
    rate : float
        The decay per step the model must be proven to have, in (0, 1).
    iterations : int
        Most alternations of the :math:`W` and :math:`P` steps.

    Attributes
    ----------
    singular_values : numpy.ndarray
        Singular values of the scaled regressor matrix.
    binding : bool
        Whether the constraint changed the fit.
    objective : list of float
        The regression objective relative to the unconstrained one: ``1.0``
        first, then after each :math:`W` step (never increasing).
    """

    def __init__(self, alpha: float = PAPER_ALPHA, n_input: int = 2, low: float = 0.0, high: float = 6.0,
                 rate: float = 0.9995, iterations: int = 8):
        self.alpha = non_negative(alpha, "alpha")
        self.n_input = positive_int(n_input, "n_input")
        check_box(low, high)
        self.low, self.high = float(low), float(high)
        if not 0.0 < positive(rate, "rate") < 1.0:
            raise ValueError(f"rate must be in (0, 1), got {rate!r}")
        self.rate = float(rate)
        if not 1 <= positive_int(iterations, "iterations") <= 100:
            raise ValueError(f"iterations must be between 1 and 100, got {iterations!r}")
        self.iterations = int(iterations)
        self.singular_values = np.zeros(0)
        self.binding = False
        self.objective: list[float] = []

    def __repr__(self) -> str:
        return (f"StableRidge(alpha={self.alpha!r}, n_input={self.n_input}, low={self.low!r}, high={self.high!r}, "
                f"rate={self.rate!r})")

    def _observables(self, X, Y) -> int:
        """The number of observables of bilinear regressors ``X`` and targets ``Y``, both checked."""
        m = self.n_input
        nz = (X.shape[1] - m) // (m + 1) if X.ndim == 2 else -1
        if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0] or nz < 1 or X.shape[1] != nz * (m + 1) + m \
                or Y.shape[1] != nz:
            raise ValueError(f"X and Y must be bilinear regressors and targets of {m} inputs, got {X.shape} and {Y.shape}")
        if nz > MAX_STABLE_OBSERVABLES:
            raise ValueError(f"X: StableRidge fits at most {MAX_STABLE_OBSERVABLES} observables, got {nz}")
        return nz

    def _nearest_stable(self, P, selectors, L, Ws_star):
        """The weights nearest the ridge optimum whose corners contract at ``rate`` in the norm of ``P`` (an SDP).

        None when the solver fails or gives no answer it calls optimal.
        """
        import cvxpy as cp

        nz = P.shape[0]
        w, V = np.linalg.eigh(0.5 * (P + P.T))
        half, inv_half = (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T
        Ws = cp.Variable(Ws_star.shape)
        cons = []
        for E in selectors:  # ||P^(1/2) M_v P^(-1/2)||_2 = ||P^(-1/2) M_v^T P^(1/2)||_2 <= rate
            K = inv_half @ (E @ Ws) @ half
            cons.append(cp.bmat([[self.rate * np.eye(nz), K], [K.T, self.rate * np.eye(nz)]]) >> 0)
        problem = cp.Problem(cp.Minimize(cp.sum_squares(L @ (Ws - Ws_star))), cons)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=cp.CLARABEL)
        except cp.error.SolverError:
            return None
        if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or Ws.value is None:
            return None
        return Ws.value

    def fit(self, X, Y) -> np.ndarray:
        r"""Weights ``W`` with ``Y ≈ X @ W`` whose corner matrices share a Lyapunov function of rate ``rate``.

        Parameters
        ----------
        X : array_like, shape (n, n_z (m + 1) + m)
            Regressors :math:`[z, z u_1, \dots, z u_m, u]`.
        Y : array_like, shape (n, n_z)
            Targets :math:`z^+`.

        Returns
        -------
        numpy.ndarray, shape (p, n_z)
            The weights.
        """

        X, Y = as_finite_array(X, "X"), as_finite_array(Y, "Y")
        m, nz = self.n_input, self._observables(X, Y)
        s, U, S, Vt, keep = _scaled_svd(X, self.alpha)  # the same scaled problem as ridge
        self.singular_values = S
        Ws_star = _ridge_scaled(U, S, Vt, keep, Y, self.alpha)
        # ||Y - Xs Ws||^2 + alpha ||Ws||^2 = ||L (Ws - Ws*)||^2 + const, in units of the largest singular value
        L = (np.sqrt(np.where(keep, S ** 2 + self.alpha, 0.0)) / S[0])[:, None] * Vt
        selectors = [np.concatenate([np.eye(nz)] + [v * np.eye(nz) for v in c] + [np.zeros((nz, m))], axis=1) / s
                     for c in itertools.product((self.low, self.high), repeat=m)]

        def corners(Ws):  # M_v = (E_v W)^T at every corner
            return [(E @ Ws).T for E in selectors]

        self.binding, self.objective = False, [1.0]
        start = corners(Ws_star)
        radius = max(spectral_radius(M) for M in start)
        if radius < self.rate and quadratic_rate(start, radius, self.rate, 1e-5) is not None:
            return Ws_star / s[:, None]
        self.binding = True
        # the unconstrained optimum J* of ||Y - Xs Ws||^2 + alpha ||Ws||^2, in the same units as L's form
        J_star = (float(np.sum((Y - (X / s) @ Ws_star) ** 2)) + self.alpha * float(np.sum(Ws_star ** 2))) / S[0] ** 2
        base = max(J_star, 1e-300)
        found = quadratic_rate(start, radius, max(2.0 * radius, 1.0), 1e-4)
        P = found[1] if found is not None else np.eye(nz)
        best = None
        for _ in range(self.iterations):
            value = self._nearest_stable(P, selectors, L, Ws_star)
            if value is None:
                break
            proven = proven_rate(P, corners(value))
            if proven is None or proven[0] > self.rate * (1 + 1e-9):  # an inaccurate solve that left the constraint
                break
            objective = 1.0 + float(np.sum((L @ (value - Ws_star)) ** 2)) / base
            if best is not None and objective >= best[0] * (1 - 1e-4):
                break  # no further progress
            best = (objective, value)
            self.objective.append(objective)
            cs = corners(value)
            found = quadratic_rate(cs, max(spectral_radius(M) for M in cs), self.rate, 1e-5)
            if found is None:
                break
            P = found[1]
        if best is None:
            raise StableRidgeError("StableRidge: the constrained regression failed to solve")
        return best[1] / s[:, None]
