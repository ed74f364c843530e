"""Realisations: the bilinear and linear Koopman models and their fits."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from quadtank.core.threads import thread_limit
from quadtank.core.validate import as_finite_array, positive
from quadtank.data import dataset
from quadtank.koopman.regression import PAPER_ALPHA, Ridge
from quadtank.models.base import Model, check_state

if TYPE_CHECKING:
    from quadtank.koopman.observables import Dictionary

__all__ = ["BilinearKoopman", "LinearKoopman", "FIT_THREADS", "fit_bilinear", "fit_linear"]


@dataclass
class _Fit:
    """A fit's diagnostics: the regression's singular values, its one-step residual, and its numerical rank."""

    singular_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    one_step_residual: float = float("nan")

    @property
    def rank(self) -> int:
        """Singular values above the float noise of the largest (``numpy.linalg.matrix_rank``'s tolerance)."""
        s = np.asarray(self.singular_values, dtype=float)
        if s.size == 0:
            return 0
        return int(np.count_nonzero(s > s.max() * s.size * np.finfo(float).eps))

    @property
    def rank_deficient(self) -> bool:
        """Whether the regressors are not independent on the record (a constant record, say): the fit rests on
        the ridge penalty, not on the data, in the directions they leave out."""
        return bool(self.singular_values.size) and self.rank < self.singular_values.size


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


def _regressors(alpha, regressor, output_regressor):
    """The dynamics and output regressors: given ones, or :class:`Ridge` with ``alpha``."""
    dyn = Ridge(alpha) if regressor is None else regressor
    out = Ridge(alpha) if output_regressor is None else output_regressor
    for name, r in (("regressor", dyn), ("output_regressor", out)):
        if not callable(getattr(r, "fit", None)):
            raise ValueError(f"{name} must have a fit(X, Y) method, got {type(r).__name__}")
    return dyn, out


def _enough_transitions(X: np.ndarray) -> None:
    """Refuse regressors a fit cannot rest on: fewer transitions than unknowns, or values whose squares overflow."""
    if X.shape[0] < X.shape[1]:
        raise ValueError(f"h: {X.shape[0]} transitions cannot determine {X.shape[1]} unknowns per observable "
                         "(the lifted regressors): give a longer record, or fewer observables")
    top = float(np.abs(X).max()) if X.size else 0.0
    if not np.isfinite(top) or top > REGRESSOR_MAX:
        raise ValueError(f"h: the lifted record reaches {top:.3g}, beyond {REGRESSOR_MAX:g}: its squares overflow "
                         "in the regression (scale the record, or choose other observables)")


#: Largest lifted regressor a fit takes: the square of any larger one overflows a float's range.
REGRESSOR_MAX = 1e150


def _fit_info(regressor, X, W, z1) -> _Fit:
    return _Fit(np.asarray(getattr(regressor, "singular_values", np.zeros(0))),
                float(np.sqrt(np.mean((X @ W - z1) ** 2))))


#: BLAS and LAPACK threads of a fit's regressions, whatever the machine: a threaded SVD of the lifted record
#: rounds differently, so another count would give another model in its last bits (and the same on any core count
#: is what a fixed count buys; the regressions take a fraction of a second).
FIT_THREADS = 1


def fit_bilinear(h, u, dictionary: Dictionary, alpha: float = PAPER_ALPHA, dt: float = 0.05, stride: int = 1,
                 regressor=None, output_regressor=None) -> BilinearKoopman:
    r"""Fit a :class:`BilinearKoopman` to a record of states ``h`` and inputs ``u``.

    The regressors are :math:`X_k = [z_k,\ z_k u_{1,k},\ \dots,\ z_k u_{m,k},\ u_k]`
    and the targets :math:`z_{k+s}`, over every transition of
    :func:`quadtank.data.dataset.transitions` with stride :math:`s` (the input is
    the mean over the transition). :math:`W_{dyn} = [A, B_1, \dots, B_m, D]`
    solves the ridge problem of Section IV-A (:class:`Ridge`). The output
    matrix solves :math:`\min_C \|H - C Z\|_F^2 + \alpha_2 \|C\|_F^2` over
    the whole record, by ``Ridge(alpha)`` too unless ``output_regressor`` is given
    (``Ridge(alpha_2)`` for another penalty).

    Parameters
    ----------
    h : array_like, shape (n, n_x)
        States at the data period ``dt``: filtered levels [cm] for the tank.
    u : array_like, shape (n, m) or (n - 1, m)
        Inputs [V]; a 1-D array is one input.
    dictionary : Dictionary
        The observables; its ``n_x`` is the number of outputs.
    alpha : float
        Ridge penalty of the dynamics, and of ``C`` unless ``output_regressor`` is given.
    dt : float
        Data period [s]; the model's period is ``stride * dt``.
    stride : int
        Data samples per model step.
    regressor, output_regressor : object, optional
        Anything with ``fit(X, Y) -> W`` in place of ``Ridge(alpha)``.

    Returns
    -------
    BilinearKoopman
        The fitted model.

    Examples
    --------
    A bilinear system in its own coordinates is recovered exactly:

    >>> from quadtank.koopman import PAPER_FAMILIES, Dictionary
    >>> rng = np.random.default_rng(1)
    >>> d = Dictionary([PAPER_FAMILIES[0]])
    >>> A = 0.9 * np.eye(4); B = 0.01 * rng.normal(size=(2, 4, 4)); D = rng.normal(size=(4, 2))
    >>> u = rng.uniform(0, 1, size=(400, 2)); h = np.zeros((401, 4)); h[0] = 1.0
    >>> for k in range(400): h[k + 1] = A @ h[k] + sum(B[j] @ h[k] * u[k, j] for j in range(2)) + D @ u[k]
    >>> m = fit_bilinear(h, u, d, alpha=0.0)
    >>> bool(np.allclose(m.A, A) and np.allclose(m.B, B) and np.allclose(m.D, D))
    True
    """
    dyn, out = _regressors(alpha, regressor, output_regressor)
    z0, uk, z1, Z, h = _lifted_pairs(h, u, dictionary, stride)
    n, m = z0.shape[1], uk.shape[1]
    X = np.concatenate([z0] + [z0 * uk[:, j:j + 1] for j in range(m)] + [uk], axis=1)
    _enough_transitions(X)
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


def fit_linear(h, u, dictionary: Dictionary, alpha: float = PAPER_ALPHA, dt: float = 0.05, stride: int = 1,
               regressor=None, output_regressor=None) -> LinearKoopman:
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
        Ridge penalty of the dynamics, and of ``C`` unless ``output_regressor`` is given.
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
    dyn, out = _regressors(alpha, regressor, output_regressor)
    z0, uk, z1, Z, h = _lifted_pairs(h, u, dictionary, stride)
    n = z0.shape[1]
    X = np.concatenate([z0, uk], axis=1)
    _enough_transitions(X)
    with thread_limit(FIT_THREADS):
        W = dyn.fit(X, z1)
        C = out.fit(Z, h).T
    model = LinearKoopman(dictionary, W.T[:, :n], W.T[:, n:], C, positive(dt, "dt") * dataset.check_stride(stride))
    model.fit_info = _fit_info(dyn, X, W, z1)
    return model
