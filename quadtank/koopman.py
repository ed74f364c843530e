r"""Koopman surrogates: a lifting dictionary, bilinear and linear realisations.

The dictionary of Section IV-A lifts the four levels into

.. math::

    z = \psi(h) = [h,\ \sqrt{|h|},\ \sin h,\ \cos h,\ h^2,\ |h|,\ \phi_1(h), \dots, \phi_M(h)],
    \qquad \phi_j(h) = e^{-\|h - c_j\|^2/\sigma},

32 observables with :math:`M = 8` (Table II). On top of it:

- :class:`BilinearKoopman` (Section II-C):
  :math:`z_{k+1} = A z_k + \sum_j (B_j z_k)\, u_{j,k} + D u_k`;
- :class:`LinearKoopman` (EDMDc): :math:`z_{k+1} = A z_k + B u_k`.

Both are fitted by ridge regression (:func:`fit_bilinear`, :func:`fit_linear`)
and read the levels back through :math:`\hat h = C z`, with :math:`C` from a
second ridge regression. Regressors are divided by their RMS before the fit
(and the weights mapped back afterwards), so the ridge penalty weighs every
observable alike whatever its units; no centring, so no intercept appears.

The pieces compose as in pykoopman (``observables + regressor``):

- *observables*: :class:`Elementwise` and :class:`RBF` families, each with a
  numpy and a CasADi evaluation, added with ``+`` into a :class:`Dictionary`
  (which adds on further families the same way);
- *regressor*: :class:`Ridge` (RMS-scaled ridge regression by SVD), or any
  object with the same ``fit(X, Y) -> W`` method;
- *realisation*: :func:`fit_bilinear` or :func:`fit_linear` turn observables
  and a regressor into a :class:`~quadtank.models.Model`.

Nothing is fixed to the four levels: a dictionary on ``n_x`` states gives a
model with ``n_x`` outputs, so the scalar examples of the theory chapter go
through the same code as the quadruple tank.

Examples
--------
>>> h = np.random.default_rng(0).uniform(5, 15, (50, 4))
>>> d = Elementwise("h", lambda h, lib: h) + Elementwise("sqrt", lambda h, lib: lib.sqrt(h))
>>> (d + RBF(kmeans_centres(h, 3), 20.0)).size
11
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.cluster.vq

from . import dataset
from ._checks import as_finite_array, non_negative, non_negative_int, positive, positive_int, thread_limit
from .models import Model, check_state

__all__ = [
    "lifted_rank",
    "FIT_THREADS",
    "FAMILY_NAMES",
    "dictionary_from",
    "Certificate",
    "certify",
    "Observable",
    "Elementwise",
    "Ridge",
    "StableRidge",
    "StableRidgeError",
    "MAX_STABLE_OBSERVABLES",
    "RBF",
    "Dictionary",
    "PAPER_FAMILIES",
    "paper_dictionary",
    "FAMILY_SETS",
    "family_dictionary",
    "kmeans_centres",
    "ridge",
    "BilinearKoopman",
    "LinearKoopman",
    "fit_bilinear",
    "fit_linear",
    "spectral_radius",
    "worst_spectral_radius",
    "PAPER_ALPHA",
    "PAPER_SIGMA",
    "PAPER_M",
]

PAPER_ALPHA = 8.8e-7  # ridge regularisation alpha_1 (Table II) [-]
#: Most observables :class:`StableRidge` fits: its semidefinite programmes grow with the square of the lifted
#: size, and at Table II's 32 one fit takes longer than a quarter of an hour on two cores.
MAX_STABLE_OBSERVABLES = 16
PAPER_SIGMA = 20.0  # RBF bandwidth sigma (Table II) [cm^2]
#: Most grid points per input of :func:`worst_spectral_radius` (the grid has ``n ** n_input`` points).
MAX_GRID = 201
PAPER_M = 8  # number of RBF centres (Table II) [-]


class Observable:
    """A family of observables: ``size(n_x)`` functions of the state, in numpy and in CasADi.

    Subclasses implement :meth:`size`, :meth:`numpy`, :meth:`casadi` and
    :meth:`labels`. Families add up: ``family + family`` and
    ``dictionary + family`` give a :class:`Dictionary`.
    """

    name = "observable"

    def size(self, n_x: int) -> int:  # pragma: no cover - abstract
        """Number of observables on ``n_x`` states.

        Parameters
        ----------
        n_x : int
            Length of the state.

        Returns
        -------
        int
            The number of observables.
        """
        raise NotImplementedError

    def numpy(self, h: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        """Evaluate on states ``h`` of shape ``(..., n_x)``.

        Parameters
        ----------
        h : numpy.ndarray, shape (..., n_x)
            States.

        Returns
        -------
        numpy.ndarray, shape (..., size)
            The observables.
        """
        raise NotImplementedError

    def casadi(self, h):  # pragma: no cover - abstract
        """Evaluate on a symbolic column.

        Parameters
        ----------
        h : casadi.SX or casadi.MX, shape (n_x, 1)
            State.

        Returns
        -------
        casadi.SX or casadi.MX, shape (size, 1)
            The observables.
        """
        raise NotImplementedError

    def labels(self, n_x: int) -> list[str]:  # pragma: no cover - abstract
        """One label per observable.

        Parameters
        ----------
        n_x : int
            Length of the state.

        Returns
        -------
        list of str
            The labels.
        """
        raise NotImplementedError

    def __add__(self, other) -> Dictionary:
        """This family followed by ``other`` (a family or a :class:`Dictionary`)."""
        if isinstance(other, Dictionary):
            return Dictionary((self,) + other.families, other.n_x)
        if isinstance(other, Observable):
            return Dictionary((self, other), _n_x(self, other))
        return NotImplemented


def _n_x(*families) -> int:
    """The state length an RBF family fixes, or 4 (the levels) when none does."""
    sizes = {f.centres.shape[1] for f in families if isinstance(f, RBF)}
    if len(sizes) > 1:
        raise ValueError(f"families: RBF centres disagree on the state length ({sorted(sizes)})")
    return sizes.pop() if sizes else 4


class Elementwise(Observable):
    """An observable family applied to each state: ``fn(h, lib)``.

    ``lib`` is :mod:`numpy` or :mod:`casadi`, so ``fn`` should use functions
    both offer under the same name (``sqrt``, ``fabs``, ``sin``, ``cos``,
    ``exp``, ``tanh``, ...) or plain arithmetic.

    Parameters
    ----------
    name : str
        Label stem of the family.
    fn : callable
        ``fn(h, lib)``, elementwise in ``h``.

    Examples
    --------
    >>> Elementwise("sqrt_abs", lambda h, lib: lib.sqrt(lib.fabs(h))).numpy(np.array([4.0, 9.0]))
    array([2., 3.])
    """

    def __init__(self, name: str, fn):
        self.name = name
        self.fn = fn

    def size(self, n_x: int) -> int:
        """Number of observables on ``n_x`` states: one per state.

        Parameters
        ----------
        n_x : int
            Length of the state.

        Returns
        -------
        int
            ``n_x``.
        """
        return n_x

    def numpy(self, h: np.ndarray) -> np.ndarray:
        """Evaluate on states ``h`` of shape ``(..., n_x)``.

        Parameters
        ----------
        h : numpy.ndarray, shape (..., n_x)
            States.

        Returns
        -------
        numpy.ndarray, shape (..., n_x)
            ``fn`` of each state.
        """
        return np.broadcast_to(np.asarray(self.fn(h, np), dtype=float), h.shape)

    def casadi(self, h):
        """Evaluate on a symbolic column.

        Parameters
        ----------
        h : casadi.SX or casadi.MX, shape (n_x, 1)
            State.

        Returns
        -------
        casadi.SX or casadi.MX, shape (n_x, 1)
            ``fn`` of each state.
        """
        return self.fn(h, ca) + ca.DM.zeros(h.shape[0], 1)

    def labels(self, n_x: int) -> list[str]:
        """One label per state, e.g. ``sqrt_abs(h1)``.

        Parameters
        ----------
        n_x : int
            Length of the state.

        Returns
        -------
        list of str
            The labels.
        """
        return [f"{self.name}(h{i + 1})" for i in range(n_x)]

    def __repr__(self) -> str:
        return f"Elementwise({self.name!r})"


class RBF(Observable):
    r"""Gaussian radial basis functions :math:`e^{-\|h - c_j\|^2/\sigma}`, one per centre.

    Parameters
    ----------
    centres : array_like, shape (M, n_x)
        The centres :math:`c_j`.
    sigma : float
        Bandwidth [cm^2], positive.
    """

    name = "rbf"

    def __init__(self, centres, sigma: float = PAPER_SIGMA):
        c = as_finite_array(centres, "centres")
        if c.ndim != 2 or c.shape[0] < 1:
            raise ValueError(f"centres must have shape (M, n_x) with M >= 1, got {c.shape}")
        self.centres = c
        self.sigma = positive(sigma, "sigma")

    def size(self, n_x: int) -> int:
        """Number of observables: one per centre.

        Parameters
        ----------
        n_x : int
            Length of the state; must match the centres.

        Returns
        -------
        int
            ``M``.
        """
        if n_x != self.centres.shape[1]:
            raise ValueError(f"centres: have {self.centres.shape[1]} coordinates, the state has {n_x}")
        return self.centres.shape[0]

    def numpy(self, h: np.ndarray) -> np.ndarray:
        """Evaluate on states ``h`` of shape ``(..., n_x)``.

        Parameters
        ----------
        h : numpy.ndarray, shape (..., n_x)
            States.

        Returns
        -------
        numpy.ndarray, shape (..., M)
            One value per centre.
        """
        d2 = ((h[..., None, :] - self.centres) ** 2).sum(-1)
        return np.exp(-d2 / self.sigma)

    def casadi(self, h):
        """Evaluate on a symbolic column.

        Parameters
        ----------
        h : casadi.SX or casadi.MX, shape (n_x, 1)
            State.

        Returns
        -------
        casadi.SX or casadi.MX, shape (M, 1)
            One value per centre.
        """
        return ca.vertcat(*[ca.exp(-ca.sumsqr(h - c) / self.sigma) for c in self.centres])

    def labels(self, n_x: int) -> list[str]:
        """Labels ``rbf1 .. rbfM``.

        Parameters
        ----------
        n_x : int
            Length of the state.

        Returns
        -------
        list of str
            The labels.
        """
        return [f"rbf{j + 1}" for j in range(self.centres.shape[0])]

    def __repr__(self) -> str:
        return f"RBF(M={self.centres.shape[0]}, sigma={self.sigma})"


#: The elementwise families of Section IV-A, in the paper's order.
PAPER_FAMILIES = (
    Elementwise("h", lambda h, lib: h),
    Elementwise("sqrt_abs", lambda h, lib: lib.sqrt(lib.fabs(h))),
    Elementwise("sin", lambda h, lib: lib.sin(h)),
    Elementwise("cos", lambda h, lib: lib.cos(h)),
    Elementwise("square", lambda h, lib: h ** 2),
    Elementwise("abs", lambda h, lib: lib.fabs(h)),
)

#: Named sets of elementwise families a dictionary starts from (RBFs are added on top):
#: ``"paper"`` is Section IV-A's six; ``"torricelli"`` keeps :math:`h` and :math:`\sqrt{|h|}`,
#: the two terms of the tank's mass balance (Torricelli's outflow goes as :math:`\sqrt{h}`).
FAMILY_SETS = {
    "paper": PAPER_FAMILIES,
    "torricelli": PAPER_FAMILIES[:2],
}


class Dictionary:
    """A lifting :math:`\\psi`: the concatenation of observable families.

    Parameters
    ----------
    families : sequence of Observable
        The families, in order.
    n_x : int
        Length of the state they lift (4 levels by default).

    Examples
    --------
    >>> d = Dictionary(PAPER_FAMILIES + (RBF(np.zeros((8, 4))),))
    >>> d.size, d.numpy(np.ones((3, 4))).shape
    (32, (3, 32))
    >>> (d + Elementwise("tanh", lambda h, lib: lib.tanh(h / 10))).size
    36
    """

    def __init__(self, families, n_x: int = 4):
        self.families = tuple(families)
        if not self.families:
            raise ValueError("families must not be empty")
        self.n_x = positive_int(n_x, "n_x")
        self.sizes = [f.size(self.n_x) for f in self.families]

    def __add__(self, other) -> Dictionary:
        """This dictionary followed by a family or by another dictionary on the same states."""
        if isinstance(other, Dictionary):
            if other.n_x != self.n_x:
                raise ValueError(f"other: lifts {other.n_x} states, this dictionary {self.n_x}")
            return Dictionary(self.families + other.families, self.n_x)
        if isinstance(other, Observable):
            return Dictionary(self.families + (other,), self.n_x)
        return NotImplemented

    @property
    def size(self) -> int:
        """Number of observables ``n_obs``."""
        return int(sum(self.sizes))

    @property
    def labels(self) -> list[str]:
        """One label per observable."""
        return [lab for f in self.families for lab in f.labels(self.n_x)]

    def numpy(self, h) -> np.ndarray:
        """Lift states to observables.

        Parameters
        ----------
        h : array_like, shape (..., n_x)
            States.

        Returns
        -------
        numpy.ndarray, shape (..., n_obs)
            The lifted states.
        """
        h = check_state(h, "h", self.n_x)
        return np.concatenate([f.numpy(h) for f in self.families], axis=-1)

    def casadi(self, h):
        """Lift a symbolic column.

        Parameters
        ----------
        h : casadi.SX or casadi.MX, shape (n_x, 1)
            State.

        Returns
        -------
        casadi.SX or casadi.MX, shape (n_obs, 1)
            The lifted state.
        """
        return ca.vertcat(*[f.casadi(h) for f in self.families])

    def __repr__(self) -> str:
        return f"Dictionary({', '.join(map(repr, self.families))}; n_obs={self.size})"


def kmeans_centres(h, m: int = PAPER_M, seed: int = 0) -> np.ndarray:
    """``m`` RBF centres by k-means (k-means++ start) on the training levels.

    Deterministic for a given ``seed``; the centres are sorted by their first
    coordinate so their order does not depend on the clustering's labels.

    Parameters
    ----------
    h : array_like, shape (n, n_x)
        Training states.
    m : int
        Number of centres.
    seed : int
        Seed of the k-means++ start.

    Returns
    -------
    numpy.ndarray, shape (m, n_x)
        The centres.
    """
    h = as_finite_array(h, "h")
    m = positive_int(m, "m")
    if h.ndim != 2 or h.shape[0] < m:
        raise ValueError(f"h must have shape (n, n_x) with n >= m={m}, got {h.shape}")
    centres, _ = scipy.cluster.vq.kmeans2(h, int(m), minit="++", seed=np.random.default_rng(seed))
    return centres[np.lexsort(centres.T[::-1])]


def paper_dictionary(h_train, m: int = PAPER_M, sigma: float = PAPER_SIGMA, seed: int = 0) -> Dictionary:
    """The dictionary of Section IV-A with k-means centres from ``h_train``.

    Parameters
    ----------
    h_train, m, sigma, seed
        As for :func:`family_dictionary`; ``m`` is at least 1 here.

    Returns
    -------
    Dictionary
        The 24 elementwise observables and ``m`` RBFs.
    """
    return family_dictionary("paper", h_train, positive_int(m, "m"), sigma, seed)


def family_dictionary(families: str, h_train, m: int = 0, sigma: float = PAPER_SIGMA, seed: int = 0) -> Dictionary:
    """A named set of elementwise families (:data:`FAMILY_SETS`) plus ``m`` k-means RBFs.

    Parameters
    ----------
    families : str
        A key of :data:`FAMILY_SETS`.
    h_train : array_like, shape (n, 4)
        Training levels [cm] (for the RBF centres).
    m : int
        Number of RBF centres; 0 for none.
    sigma : float
        RBF bandwidth [cm^2].
    seed : int
        Seed of the k-means++ start.

    Returns
    -------
    Dictionary
        The lifting.

    Examples
    --------
    >>> h = np.random.default_rng(0).uniform(5, 15, (50, 4))
    >>> family_dictionary("torricelli", h).labels[4:6]
    ['sqrt_abs(h1)', 'sqrt_abs(h2)']
    >>> family_dictionary("torricelli", h).size, family_dictionary("paper", h, m=8).size
    (8, 32)
    """
    if families not in FAMILY_SETS:
        raise ValueError(f"families must be one of {sorted(FAMILY_SETS)}, got {families!r}")
    m = non_negative_int(m, "m")
    extra = (RBF(kmeans_centres(h_train, m, seed), sigma),) if m else ()
    return Dictionary(FAMILY_SETS[families] + extra)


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


def _check_box(low: float, high: float) -> None:
    """The input box's bounds: finite, ``low <= high``; a ``ValueError`` naming them otherwise."""
    if not (np.isfinite(low) and np.isfinite(high) and low <= high):
        raise ValueError(f"low and high must be finite with low <= high, got {low!r}, {high!r}")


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
    _check_box(low, high)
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
        Bisection tolerance on :math:`\rho`.

    Returns
    -------
    Certificate
        ``certified`` with ``rho < 1`` and ``P``, or ``certified=False``.
    """
    if not isinstance(model, BilinearKoopman):
        raise ValueError(f"model must be a BilinearKoopman, got {type(model).__name__}")
    _check_box(low, high)
    if not 0.0 < positive(tol, "tol") < 0.1:
        raise ValueError(f"tol must be in (0, 0.1), got {tol!r}")
    corners = _corners(model, low, high)
    corner_radius = max(spectral_radius(M) for M in corners)
    none = Certificate(False, float("inf"), None, corner_radius, float(low), float(high))
    if corner_radius >= 1.0:  # a constant input at that corner already grows: no rate below one exists
        return none
    best = _quadratic_rate(corners, corner_radius, 1.0, tol)
    if best is None or best[0] >= 1.0:
        return none
    return Certificate(True, float(best[0]), best[1], corner_radius, float(low), float(high))


def _corners(model: BilinearKoopman, low: float, high: float) -> list:
    """The transition matrices :math:`M_v` at the :math:`2^m` corners of the input box."""
    return [model.transition(np.array(c, dtype=float)) for c in itertools.product((low, high), repeat=model.n_input)]


def _lyapunov(corners, rho: float):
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
    return _proven_rate(P.value, corners)


def _quadratic_rate(corners, lo: float, hi: float, tol: float):
    """The smallest proven rate found by bisection over ``[lo, hi]``: ``(rate, P)``, or None when ``hi`` fails."""
    best, cap = None, hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        found = _lyapunov(corners, mid)
        if found is not None and found[0] < cap:
            best = found if best is None or found[0] < best[0] else best
            hi = min(mid, found[0])
        else:
            lo = mid
    return best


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
        _check_box(low, high)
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
        import cvxpy as cp

        X, Y = as_finite_array(X, "X"), as_finite_array(Y, "Y")
        m = self.n_input
        nz = (X.shape[1] - m) // (m + 1) if X.ndim == 2 else -1
        if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0] or nz < 1 or X.shape[1] != nz * (m + 1) + m \
                or Y.shape[1] != nz:
            raise ValueError(f"X and Y must be bilinear regressors and targets of {m} inputs, got {X.shape} and {Y.shape}")
        if nz > MAX_STABLE_OBSERVABLES:
            raise ValueError(f"X: StableRidge fits at most {MAX_STABLE_OBSERVABLES} observables, got {nz}")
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
        if radius < self.rate and _quadratic_rate(start, radius, self.rate, 1e-5) is not None:
            return Ws_star / s[:, None]
        self.binding = True
        # the unconstrained optimum J* of ||Y - Xs Ws||^2 + alpha ||Ws||^2, in the same units as L's form
        J_star = (float(np.sum((Y - (X / s) @ Ws_star) ** 2)) + self.alpha * float(np.sum(Ws_star ** 2))) / S[0] ** 2
        base = max(J_star, 1e-300)
        found = _quadratic_rate(start, radius, max(2.0 * radius, 1.0), 1e-4)
        P = found[1] if found is not None else np.eye(nz)
        best = None
        for _ in range(self.iterations):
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
                break
            if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or Ws.value is None:
                break
            value = Ws.value
            proven = _proven_rate(P, corners(value))
            if proven is None or proven[0] > self.rate * (1 + 1e-9):  # an inaccurate solve that left the constraint
                break
            objective = 1.0 + float(np.sum((L @ (value - Ws_star)) ** 2)) / base
            if best is not None and objective >= best[0] * (1 - 1e-4):
                break  # no further progress
            best = (objective, value)
            self.objective.append(objective)
            cs = corners(value)
            found = _quadratic_rate(cs, max(spectral_radius(M) for M in cs), self.rate, 1e-5)
            if found is None:
                break
            P = found[1]
        if best is None:
            raise StableRidgeError("StableRidge: the constrained regression failed to solve")
        return best[1] / s[:, None]


def _proven_rate(P: np.ndarray, corners) -> tuple | None:
    """``(max_v ||P^(1/2) M_v P^(-1/2)||_2, P)`` computed exactly, or None when ``P`` is not positive definite."""
    P = 0.5 * (P + P.T)
    w, V = np.linalg.eigh(P)
    if not np.all(np.isfinite(w)) or w.min() <= 0:
        return None
    half, inv_half = (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T
    rate = max(np.linalg.norm(half @ M @ inv_half, 2) for M in corners)
    return float(rate), P


@dataclass
class _Fit:
    singular_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    one_step_residual: float = float("nan")


class _Lifted(Model):
    """Shared lift ``z = psi(h)`` and output ``h = C z`` of the Koopman models."""

    dictionary: Dictionary
    C: np.ndarray
    casadi_graph = "MX"

    def _common(self, dictionary: Dictionary, A, C, dt: float) -> int:
        """Set what both realisations share: the dictionary, A, C and dt; returns the lifted size."""
        self.dictionary = dictionary
        n = dictionary.size
        self.A = as_finite_array(A, "A").reshape(n, n)
        self.C = as_finite_array(C, "C").reshape(-1, n)
        self.n_output = self.C.shape[0]
        self.n_state = n
        self.dt = positive(dt, "dt")
        self.fit_info = _Fit()
        return n

    def lift(self, h):
        """Observables :math:`\\psi(h)` of states ``h`` (shape ``(..., n_x)``)."""
        return self.dictionary.numpy(h)

    def output(self, z):
        """States :math:`C z` read from observables ``z`` (shape ``(..., n_state)``)."""
        return check_state(z, "z", self.n_state) @ self.C.T

    def casadi_lift(self, h):
        """Symbolic :math:`\\psi(h)` of a ``(n_x, 1)`` column."""
        return self.dictionary.casadi(h)

    def casadi_output(self, z):
        """Symbolic :math:`C z` of a ``(n_state, 1)`` column."""
        return ca.mtimes(self.C, z)


class BilinearKoopman(_Lifted):
    r"""Bilinear Koopman realisation :math:`z^+ = A z + \sum_j (B_j z) u_j + D u`, :math:`\hat h = C z`.

    Parameters
    ----------
    dictionary : Dictionary
        The lifting :math:`\\psi`.
    A : array_like, shape (n, n)
        Drift.
    B : array_like, shape (m, n, n)
        One :math:`B_j` per input.
    D : array_like, shape (n, m)
        Direct input matrix.
    C : array_like, shape (n_x, n)
        Output matrix.
    dt : float
        Prediction period [s].
    """

    name = "bilinear_koopman"

    def __init__(self, dictionary: Dictionary, A, B, D, C, dt: float = 0.05):
        n = self._common(dictionary, A, C, dt)
        self.B = as_finite_array(B, "B").reshape(-1, n, n)
        self.D = as_finite_array(D, "D").reshape(n, -1)
        self.n_input = self.B.shape[0]

    def transition(self, u) -> np.ndarray:
        r"""The state matrix :math:`A + \sum_j u_j B_j` the input ``u`` selects.

        Parameters
        ----------
        u : array_like, shape (m,)
            Input [V].

        Returns
        -------
        numpy.ndarray, shape (n, n)
            The matrix.
        """
        u = check_state(u, "u", self.n_input).reshape(self.n_input)
        return self.A + np.tensordot(u, self.B, axes=1)

    def step(self, z, u):
        """Next observables :math:`A z + \\sum_j (B_j z) u_j + D u`."""
        z = check_state(z, "z", self.n_state)
        u = check_state(u, "u", self.n_input)
        out = z @ self.A.T + u @ self.D.T
        for j in range(self.n_input):
            out = out + (z @ self.B[j].T) * u[..., j:j + 1]
        return out

    def casadi_step(self, z, u):
        """Symbolic next observables (one held move of :meth:`casadi_rollout`)."""
        return self.casadi_rollout(z, [(u, 1)])[0]

    def casadi_rollout(self, z0, moves):
        """Held input: form :math:`M(u) = A + \\sum_j u_j B_j` once per move, then ``z+ = M z + D u``."""
        out, z = [], z0
        for u, count in moves:
            M = self.A
            for j in range(self.n_input):
                M = M + u[j] * self.B[j]
            du = ca.mtimes(self.D, u)
            for _ in range(count):
                z = ca.mtimes(M, z) + du
                out.append(z)
        return out


class LinearKoopman(_Lifted):
    r"""Linear Koopman (EDMDc) realisation :math:`z^+ = A z + B u`, :math:`\hat h = C z`.

    Parameters
    ----------
    dictionary : Dictionary
        The lifting :math:`\psi`.
    A : array_like, shape (n, n)
        Drift.
    B : array_like, shape (n, m)
        Input matrix.
    C : array_like, shape (n_x, n)
        Output matrix.
    dt : float
        Prediction period [s].
    """

    name = "linear_koopman"

    def __init__(self, dictionary: Dictionary, A, B, C, dt: float = 0.05):
        n = self._common(dictionary, A, C, dt)
        self.B = as_finite_array(B, "B").reshape(n, -1)
        self.n_input = self.B.shape[1]

    def step(self, z, u):
        """Next observables :math:`A z + B u`."""
        z = check_state(z, "z", self.n_state)
        u = check_state(u, "u", self.n_input)
        return z @ self.A.T + u @ self.B.T

    def casadi_step(self, z, u):
        """Symbolic next observables :math:`A z + B u`."""
        return ca.mtimes(self.A, z) + ca.mtimes(self.B, u)


def _lifted_pairs(h, u, dictionary: Dictionary, stride: int):
    h = as_finite_array(h, "h", last=dictionary.n_x)
    u = as_finite_array(u, "u")
    u = u[:, None] if u.ndim == 1 else u
    if h.ndim != 2 or u.ndim != 2 or u.shape[0] not in (h.shape[0], h.shape[0] - 1):
        raise ValueError(f"h and u must have shapes (n, {dictionary.n_x}) and (n or n-1, m), got {h.shape} and {u.shape}")
    h0, u_bar, h1 = dataset.transitions(h, u, stride)
    if h0.shape[0] < 2:
        raise ValueError("h: the record is too short to fit a model")
    return dictionary.numpy(h0), u_bar, dictionary.numpy(h1), dictionary.numpy(h), h


def _regressors(alpha, alpha_out, regressor, output_regressor):
    """The dynamics and output regressors: given ones, or :class:`Ridge` with ``alpha`` / ``alpha_out``."""
    dyn = Ridge(alpha) if regressor is None else regressor
    out = Ridge(alpha if alpha_out is None else alpha_out) if output_regressor is None else output_regressor
    for name, r in (("regressor", dyn), ("output_regressor", out)):
        if not callable(getattr(r, "fit", None)):
            raise ValueError(f"{name} must have a fit(X, Y) method, got {type(r).__name__}")
    return dyn, out


def _fit_info(regressor, X, W, z1) -> _Fit:
    return _Fit(np.asarray(getattr(regressor, "singular_values", np.zeros(0))),
                float(np.sqrt(np.mean((X @ W - z1) ** 2))))


#: BLAS and LAPACK threads of a fit's regressions, whatever the machine: a threaded SVD of the lifted record
#: rounds differently, so another count would give another model in its last bits (and the same on any core count
#: is what a fixed count buys; the regressions take a fraction of a second).
FIT_THREADS = 1


def fit_bilinear(h, u, dictionary: Dictionary, alpha: float = PAPER_ALPHA, alpha_out: float | None = None,
                 dt: float = 0.05, stride: int = 1, regressor=None, output_regressor=None) -> BilinearKoopman:
    r"""Fit a :class:`BilinearKoopman` to a record of states ``h`` and inputs ``u``.

    The regressors are :math:`X_k = [z_k,\ z_k u_{1,k},\ \dots,\ z_k u_{m,k},\ u_k]`
    and the targets :math:`z_{k+s}`, over every transition of
    :func:`quadtank.dataset.transitions` with stride :math:`s` (the input is
    the mean over the transition). :math:`W_{dyn} = [A, B_1, \dots, B_m, D]`
    solves the ridge problem of Section IV-A (:class:`Ridge`). The output
    matrix solves :math:`\min_C \|H - C Z\|_F^2 + \alpha_2 \|C\|_F^2` over
    the whole record, with ``alpha_out`` (default ``alpha``).

    Parameters
    ----------
    h : array_like, shape (n, n_x)
        States at the data period ``dt``: filtered levels [cm] for the tank.
    u : array_like, shape (n, m) or (n - 1, m)
        Inputs [V]; a 1-D array is one input.
    dictionary : Dictionary
        The observables; its ``n_x`` is the number of outputs.
    alpha : float
        Ridge penalty of the dynamics.
    alpha_out : float, optional
        Ridge penalty of ``C``; ``alpha`` by default.
    dt : float
        Data period [s]; the model's period is ``stride * dt``.
    stride : int
        Data samples per model step.
    regressor, output_regressor : object, optional
        Anything with ``fit(X, Y) -> W`` in place of ``Ridge(alpha)`` and
        ``Ridge(alpha_out)``.

    Returns
    -------
    BilinearKoopman
        The fitted model.

    Examples
    --------
    A bilinear system in its own coordinates is recovered exactly:

    >>> rng = np.random.default_rng(1)
    >>> d = Dictionary([PAPER_FAMILIES[0]])
    >>> A = 0.9 * np.eye(4); B = 0.01 * rng.normal(size=(2, 4, 4)); D = rng.normal(size=(4, 2))
    >>> u = rng.uniform(0, 1, size=(400, 2)); h = np.zeros((401, 4)); h[0] = 1.0
    >>> for k in range(400): h[k + 1] = A @ h[k] + sum(B[j] @ h[k] * u[k, j] for j in range(2)) + D @ u[k]
    >>> m = fit_bilinear(h, u, d, alpha=0.0)
    >>> bool(np.allclose(m.A, A) and np.allclose(m.B, B) and np.allclose(m.D, D))
    True
    """
    dyn, out = _regressors(alpha, alpha_out, regressor, output_regressor)
    z0, uk, z1, Z, h = _lifted_pairs(h, u, dictionary, stride)
    n, m = z0.shape[1], uk.shape[1]
    X = np.concatenate([z0] + [z0 * uk[:, j:j + 1] for j in range(m)] + [uk], axis=1)
    with thread_limit(FIT_THREADS):
        W = dyn.fit(X, z1)
        C = out.fit(Z, h).T
    Wt = W.T  # (n, n + m n + m)
    A = Wt[:, :n]
    B = np.stack([Wt[:, n * (j + 1): n * (j + 2)] for j in range(m)])
    D = Wt[:, n * (m + 1):]
    model = BilinearKoopman(dictionary, A, B, D, C, positive(dt, "dt") * dataset.check_stride(stride))
    model.fit_info = _fit_info(dyn, X, W, z1)
    return model


def fit_linear(h, u, dictionary: Dictionary, alpha: float = PAPER_ALPHA, alpha_out: float | None = None,
               dt: float = 0.05, stride: int = 1, regressor=None, output_regressor=None) -> LinearKoopman:
    r"""Fit a :class:`LinearKoopman` (EDMDc): regressors :math:`[z_k, u_k]`, targets :math:`z_{k+s}`.

    The same transitions, regression and output fit as :func:`fit_bilinear`,
    with genuinely linear dynamics: no input-state products.

    Parameters
    ----------
    h : array_like, shape (n, n_x)
        States at the data period ``dt``.
    u : array_like, shape (n, m) or (n - 1, m)
        Inputs; a 1-D array is one input.
    dictionary : Dictionary
        The observables.
    alpha : float
        Ridge penalty of the dynamics.
    alpha_out : float, optional
        Ridge penalty of ``C``; ``alpha`` by default.
    dt : float
        Data period [s].
    stride : int
        Data samples per model step.
    regressor, output_regressor : object, optional
        Anything with ``fit(X, Y) -> W``.

    Returns
    -------
    LinearKoopman
        The fitted model.
    """
    dyn, out = _regressors(alpha, alpha_out, regressor, output_regressor)
    z0, uk, z1, Z, h = _lifted_pairs(h, u, dictionary, stride)
    n = z0.shape[1]
    X = np.concatenate([z0, uk], axis=1)
    with thread_limit(FIT_THREADS):
        W = dyn.fit(X, z1)
        C = out.fit(Z, h).T
    model = LinearKoopman(dictionary, W.T[:, :n], W.T[:, n:], C, positive(dt, "dt") * dataset.check_stride(stride))
    model.fit_info = _fit_info(dyn, X, W, z1)
    return model


def lifted_rank(dictionary: Dictionary, h) -> int:
    """Numerical rank of the lifted data, each observable scaled to unit RMS.

    Parameters
    ----------
    dictionary : Dictionary
        The lifting.
    h : array_like, shape (n, 4)
        Levels [cm].

    Returns
    -------
    int
        The rank (singular values above ``1e-9 n`` of the largest count).
    """
    Z = dictionary.numpy(h)
    return int(np.linalg.matrix_rank(Z / np.sqrt((Z ** 2).mean(0)), tol=1e-9 * len(Z)))


#: The elementwise families of Section IV-A by name (those of :data:`PAPER_FAMILIES`).
FAMILY_NAMES = tuple(f.name for f in PAPER_FAMILIES)


def dictionary_from(families, rbf: int, sigma: float, h_train, seed: int = 0) -> Dictionary:
    """A dictionary from plain data: family names of :data:`FAMILY_NAMES` and a number of RBF centres.

    Parameters
    ----------
    families : sequence of str
        Elementwise families, each at most once, in the order given.
    rbf : int
        Gaussian RBF centres (k-means of ``h_train``; 0 for none).
    sigma : float
        Their width [cm^2] (the RBF's sigma).
    h_train : array_like, shape (n, 4)
        Training levels [cm] (the centres are taken from them).
    seed : int
        Seed of the k-means start.

    Returns
    -------
    Dictionary
        The dictionary.

    Examples
    --------
    >>> h = np.random.default_rng(0).uniform(5, 15, (50, 4))
    >>> dictionary_from(["h", "sqrt_abs"], 0, 20.0, h).size
    8
    """
    if isinstance(families, str) or not all(isinstance(f, str) for f in families):
        raise ValueError(f"families must be a list of names of {FAMILY_NAMES}, got {families!r}")
    unknown = [f for f in families if f not in FAMILY_NAMES]
    if unknown:
        raise ValueError(f"families: {unknown[0]!r} is not one of {FAMILY_NAMES}")
    if len(set(families)) != len(families):
        raise ValueError("families: a family is listed twice")
    rbf = non_negative_int(rbf, "rbf")
    if not families and not rbf:
        raise ValueError("families: a dictionary needs at least one family or one RBF centre")
    if rbf and not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a positive width, got {sigma!r}")
    chosen = tuple(PAPER_FAMILIES[FAMILY_NAMES.index(f)] for f in families)
    return Dictionary(chosen + ((RBF(kmeans_centres(h_train, rbf, seed), sigma),) if rbf else ()))

