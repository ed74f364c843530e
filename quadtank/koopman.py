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

Observable *families* are small objects with a numpy and a CasADi
evaluation; :class:`Dictionary` concatenates any sequence of them, so a
dictionary can be extended or replaced (see the exercises).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.cluster.vq

from . import dataset
from .models import Model, check_state
from ._checks import as_finite_array, positive

__all__ = [
    "Elementwise",
    "RBF",
    "Dictionary",
    "PAPER_FAMILIES",
    "paper_dictionary",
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
PAPER_SIGMA = 20.0  # RBF bandwidth sigma (Table II) [cm^2]
PAPER_M = 8  # number of RBF centres (Table II) [-]


class Elementwise:
    """An observable family applied to each level: ``fn(h, lib)``.

    ``lib`` is :mod:`numpy` or :mod:`casadi`, so ``fn`` should use functions
    both offer under the same name (``sqrt``, ``fabs``, ``sin``, ``cos``,
    ``exp``, ``tanh``, ...) or plain arithmetic.

    Examples
    --------
    >>> Elementwise("sqrt_abs", lambda h, lib: lib.sqrt(lib.fabs(h))).numpy(np.array([4.0, 9.0]))
    array([2., 3.])
    """

    def __init__(self, name: str, fn):
        self.name = name
        self.fn = fn

    def size(self, n_x: int) -> int:
        """Number of observables for ``n_x`` levels."""
        return n_x

    def numpy(self, h: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.asarray(self.fn(h, np), dtype=float), h.shape)

    def casadi(self, h):
        return self.fn(h, ca) + ca.DM.zeros(h.shape[0], 1)

    def labels(self, n_x: int) -> list[str]:
        return [f"{self.name}(h{i + 1})" for i in range(n_x)]

    def __repr__(self) -> str:
        return f"Elementwise({self.name!r})"


class RBF:
    r"""Gaussian radial basis functions :math:`e^{-\|h - c_j\|^2/\sigma}`, one per centre.

    Parameters
    ----------
    centres : array_like, shape (M, n_x)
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
        if n_x != self.centres.shape[1]:
            raise ValueError(f"centres: have {self.centres.shape[1]} coordinates, the state has {n_x}")
        return self.centres.shape[0]

    def numpy(self, h: np.ndarray) -> np.ndarray:
        d2 = ((h[..., None, :] - self.centres) ** 2).sum(-1)
        return np.exp(-d2 / self.sigma)

    def casadi(self, h):
        return ca.vertcat(*[ca.exp(-ca.sumsqr(h - c) / self.sigma) for c in self.centres])

    def labels(self, n_x: int) -> list[str]:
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


class Dictionary:
    """A lifting :math:`\\psi`: the concatenation of observable families.

    Examples
    --------
    >>> d = Dictionary(PAPER_FAMILIES + (RBF(np.zeros((8, 4))),))
    >>> d.size, d.numpy(np.ones((3, 4))).shape
    (32, (3, 32))
    """

    def __init__(self, families, n_x: int = 4):
        self.families = tuple(families)
        if not self.families:
            raise ValueError("families must not be empty")
        self.n_x = int(n_x)
        self.sizes = [f.size(self.n_x) for f in self.families]

    @property
    def size(self) -> int:
        """Number of observables ``n_obs``."""
        return int(sum(self.sizes))

    @property
    def labels(self) -> list[str]:
        return [lab for f in self.families for lab in f.labels(self.n_x)]

    def numpy(self, h) -> np.ndarray:
        """Lift ``h`` of shape ``(..., n_x)`` to ``(..., n_obs)``."""
        h = check_state(h, "h", self.n_x)
        return np.concatenate([f.numpy(h) for f in self.families], axis=-1)

    def casadi(self, h):
        """Lift a symbolic ``(n_x, 1)`` column."""
        return ca.vertcat(*[f.casadi(h) for f in self.families])

    def __repr__(self) -> str:
        return f"Dictionary({', '.join(map(repr, self.families))}; n_obs={self.size})"


def kmeans_centres(h, m: int = PAPER_M, seed: int = 0) -> np.ndarray:
    """``m`` RBF centres by k-means (k-means++ start) on the training levels.

    Deterministic for a given ``seed``; the centres are sorted by their first
    coordinate so their order does not depend on the clustering's labels.
    """
    h = as_finite_array(h, "h")
    if h.ndim != 2 or h.shape[0] < m:
        raise ValueError(f"h must have shape (n, n_x) with n >= m={m}, got {h.shape}")
    if isinstance(m, bool) or int(m) != m or m < 1:
        raise ValueError(f"m must be a positive integer, got {m!r}")
    centres, _ = scipy.cluster.vq.kmeans2(h, int(m), minit="++", seed=np.random.default_rng(seed))
    return centres[np.lexsort(centres.T[::-1])]


def paper_dictionary(h_train, m: int = PAPER_M, sigma: float = PAPER_SIGMA, seed: int = 0) -> Dictionary:
    """The dictionary of Section IV-A with k-means centres from ``h_train``."""
    return Dictionary(PAPER_FAMILIES + (RBF(kmeans_centres(h_train, m, seed), sigma),))


def ridge(X, Y, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Ridge regression ``W = argmin ||Y - X W||_F^2 + alpha ||W||_F^2`` on RMS-scaled columns.

    Each column of ``X`` is divided by its RMS :math:`s_i` first (all-zero
    columns are left alone); the ridge problem is solved in those units by an
    SVD (stable even when columns repeat, as ``h`` and ``|h|`` do) and the
    weights are mapped back, ``W = W_s / s``.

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
    if not np.isfinite(alpha) or alpha < 0:
        raise ValueError(f"alpha must be non-negative and finite, got {alpha!r}")
    s = np.sqrt(np.mean(X ** 2, axis=0))
    s[s == 0] = 1.0
    U, S, Vt = np.linalg.svd(X / s, full_matrices=False)
    keep = S > S[0] * 1e-13 if alpha == 0 else np.ones_like(S, dtype=bool)
    filt = np.where(keep, S / (S ** 2 + alpha), 0.0)
    Ws = Vt.T @ (filt[:, None] * (U.T @ Y))
    return Ws / s[:, None], S


def spectral_radius(M) -> float:
    """Largest eigenvalue modulus of a square matrix."""
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(M, dtype=float)))))


def worst_spectral_radius(model: "BilinearKoopman", low: float = 0.0, high: float = 6.0, n: int = 25) -> tuple[float, np.ndarray]:
    r"""Largest :math:`\rho(A + \sum_j u_j B_j)` over an ``n x n`` grid of the input box.

    Returns the radius and the input where it occurs.
    """
    grid = np.linspace(low, high, n)
    best, arg = -1.0, None
    for u1 in grid:
        for u2 in grid:
            r = spectral_radius(model.transition(np.array([u1, u2])))
            if r > best:
                best, arg = r, np.array([u1, u2])
    return best, arg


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
        self.C = as_finite_array(C, "C").reshape(4, n)
        self.n_state = n
        self.dt = positive(dt, "dt")
        self.fit_info = _Fit()
        return n

    def lift(self, h):
        return self.dictionary.numpy(h)

    def output(self, z):
        return check_state(z, "z", self.n_state) @ self.C.T

    def casadi_lift(self, h):
        return self.dictionary.casadi(h)

    def casadi_output(self, z):
        return ca.mtimes(self.C, z)


class BilinearKoopman(_Lifted):
    r"""Bilinear Koopman realisation :math:`z^+ = A z + \sum_j (B_j z) u_j + D u`, :math:`\hat h = C z`.

    Parameters
    ----------
    dictionary : Dictionary
    A : (n, n) array
    B : (m, n, n) array, one :math:`B_j` per input
    D : (n, m) array
    C : (4, n) array
    dt : float
        Sampling period of the data it was fitted on [s].
    """

    name = "bilinear_koopman"

    def __init__(self, dictionary: Dictionary, A, B, D, C, dt: float = 0.05):
        n = self._common(dictionary, A, C, dt)
        self.B = as_finite_array(B, "B").reshape(-1, n, n)
        self.D = as_finite_array(D, "D").reshape(n, -1)
        self.n_input = self.B.shape[0]

    def transition(self, u) -> np.ndarray:
        r"""The state matrix :math:`A + \sum_j u_j B_j` the input ``u`` selects."""
        u = check_state(u, "u", self.n_input).reshape(self.n_input)
        return self.A + np.tensordot(u, self.B, axes=1)

    def step(self, z, u):
        z = check_state(z, "z", self.n_state)
        u = check_state(u, "u", self.n_input)
        out = z @ self.A.T + u @ self.D.T
        for j in range(self.n_input):
            out = out + (z @ self.B[j].T) * u[..., j:j + 1]
        return out

    def casadi_step(self, z, u):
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
    r"""Linear Koopman (EDMDc) realisation :math:`z^+ = A z + B u`, :math:`\hat h = C z`."""

    name = "linear_koopman"

    def __init__(self, dictionary: Dictionary, A, B, C, dt: float = 0.05):
        n = self._common(dictionary, A, C, dt)
        self.B = as_finite_array(B, "B").reshape(n, -1)
        self.n_input = self.B.shape[1]

    def step(self, z, u):
        z = check_state(z, "z", self.n_state)
        u = check_state(u, "u", self.n_input)
        return z @ self.A.T + u @ self.B.T

    def casadi_step(self, z, u):
        return ca.mtimes(self.A, z) + ca.mtimes(self.B, u)


def _lifted_pairs(h, u, dictionary: Dictionary, stride: int):
    h = as_finite_array(h, "h", last=dictionary.n_x)
    u = as_finite_array(u, "u")
    if h.ndim != 2 or u.ndim != 2 or u.shape[0] not in (h.shape[0], h.shape[0] - 1):
        raise ValueError(f"h and u must have shapes (n, {dictionary.n_x}) and (n or n-1, m), got {h.shape} and {u.shape}")
    h0, u_bar, h1 = dataset.transitions(h, u, stride)
    if h0.shape[0] < 2:
        raise ValueError("h: the record is too short to fit a model")
    return dictionary.numpy(h0), u_bar, dictionary.numpy(h1), dictionary.numpy(h)


def fit_bilinear(h, u, dictionary: Dictionary, alpha: float = PAPER_ALPHA, alpha_out: float | None = None,
                 dt: float = 0.05, stride: int = 1) -> BilinearKoopman:
    r"""Fit a :class:`BilinearKoopman` to a record of levels ``h`` and inputs ``u``.

    The regressors are :math:`X_k = [z_k,\ z_k u_{1,k},\ \dots,\ z_k u_{m,k},\ u_k]`
    and the targets :math:`z_{k+s}`, over every transition of
    :func:`quadtank.dataset.transitions` with stride :math:`s` (the input is
    the mean over the transition). :math:`W_{dyn} = [A, B_1, \dots, B_m, D]`
    solves the ridge problem of Section IV-A (:func:`ridge`). The output
    matrix solves :math:`\min_C \|H - C Z\|_F^2 + \alpha_2 \|C\|_F^2` over
    the whole record, with ``alpha_out`` (default ``alpha``).

    Parameters
    ----------
    h : array_like, shape (n, 4)
        Levels at the data period ``dt`` [cm] (filtered measurements).
    u : array_like, shape (n, m) or (n - 1, m)
        Inputs [V].
    dictionary : Dictionary
    alpha, alpha_out : float
        Ridge penalties for the dynamics and for ``C``.
    dt : float
        Data period [s]; the model's period is ``stride * dt``.
    stride : int
        Data samples per model step.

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
    z0, uk, z1, Z = _lifted_pairs(h, u, dictionary, stride)
    n, m = z0.shape[1], uk.shape[1]
    X = np.concatenate([z0] + [z0 * uk[:, j:j + 1] for j in range(m)] + [uk], axis=1)
    W, S = ridge(X, z1, alpha)
    Wt = W.T  # (n, n + m n + m)
    A = Wt[:, :n]
    B = np.stack([Wt[:, n * (j + 1): n * (j + 2)] for j in range(m)])
    D = Wt[:, n * (m + 1):]
    C = ridge(Z, np.asarray(h, dtype=float)[:, :4], alpha if alpha_out is None else alpha_out)[0].T
    model = BilinearKoopman(dictionary, A, B, D, C, positive(dt, "dt") * dataset._stride(stride))
    model.fit_info = _Fit(S, float(np.sqrt(np.mean((X @ W - z1) ** 2))))
    return model


def fit_linear(h, u, dictionary: Dictionary, alpha: float = PAPER_ALPHA, alpha_out: float | None = None,
               dt: float = 0.05, stride: int = 1) -> LinearKoopman:
    r"""Fit a :class:`LinearKoopman` (EDMDc): regressors :math:`[z_k, u_k]`, targets :math:`z_{k+s}`.

    The same transitions, ridge regression and output fit as
    :func:`fit_bilinear`, with genuinely linear dynamics: no input-state
    products.
    """
    z0, uk, z1, Z = _lifted_pairs(h, u, dictionary, stride)
    n = z0.shape[1]
    X = np.concatenate([z0, uk], axis=1)
    W, S = ridge(X, z1, alpha)
    C = ridge(Z, np.asarray(h, dtype=float)[:, :4], alpha if alpha_out is None else alpha_out)[0].T
    model = LinearKoopman(dictionary, W.T[:, :n], W.T[:, n:], C, positive(dt, "dt") * dataset._stride(stride))
    model.fit_info = _Fit(S, float(np.sqrt(np.mean((X @ W - z1) ** 2))))
    return model
