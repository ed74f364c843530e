"""The closed loop's estimators, one sample at a time."""

from __future__ import annotations

import casadi as ca
import numpy as np

from quadtank import plant
from quadtank.core.validate import as_finite_array, positive
from quadtank.estimation.offline import PAPER_Q, PAPER_R, ekf_step, input_column

__all__ = ["LoopEKF", "LoopRandomWalk", "LoopRaw", "DISTURBANCE_Q", "ESTIMATORS", "make_estimator"]


class LoopEKF:
    r"""The plant EKF of :class:`PlantEKF` as one CasADi step, for the closed loop.

    ``substeps`` sets the RK4 substeps of the filter's model over ``dt``
    (by default 0.05 s each: the model error is then below 1e-8 cm per
    sample, far below the filter's process noise).

    Parameters
    ----------
    x0 : array_like, shape (4,)
        Initial estimate [cm], e.g. the first measurement.
    dt : float
        Sampling period [s].
    params : QuadTankParams
        The filter's plant model.
    q, r : float
        Process and measurement noise variances.
    p0 : float, optional
        Initial variance; ``r`` by default.
    substeps : int, optional
        RK4 substeps of the filter's model.
    q_d : float, optional
        With a value, the filter is augmented with four integrating
        disturbance states, one per level: :math:`x_{k+1} = F(x_k, v_k) + d_k`,
        :math:`d_{k+1} = d_k + w^d_k` with :math:`\operatorname{var} w^d = q_d`
        [cm^2]. All four levels are measured, so the augmented system is
        detectable, and at a steady state the innovation averages to zero: a
        filter on wrong plant parameters no longer carries a bias. ``None``
        (the default) is the paper's filter.

    Examples
    --------
    >>> est = LoopEKF(plant.P_MINUS.h, dt=0.2)
    >>> bool(np.allclose(est.step(plant.P_MINUS.h, plant.P_MINUS.v), plant.P_MINUS.h, atol=1e-3))
    True
    """

    name = "ekf"

    def __init__(self, x0, dt: float, params: plant.QuadTankParams = plant.MINIMUM_PHASE,
                 q: float = PAPER_Q, r: float = PAPER_R, p0: float | None = None, substeps: int | None = None,
                 q_d: float | None = None):
        x0 = as_finite_array(x0, "x0", last=4).reshape(4)
        dt = positive(dt, "dt")
        substeps = max(1, int(np.ceil(dt / 0.05 - 1e-9))) if substeps is None else substeps
        self.substeps = plant.substep_count(dt, substeps)
        self.q_d = None if q_d is None else positive(q_d, "q_d")
        self._fn = ekf_step(params, dt, positive(q, "q"), positive(r, "r"), self.substeps, self.q_d)
        nd = 0 if q_d is None else 4
        self._state = np.concatenate([x0, np.zeros(nd)])
        p0 = r if p0 is None else positive(p0, "p0")
        self.P = np.diag([p0] * 4 + [self.q_d * 100.0] * nd) if nd else np.eye(4) * p0

    @property
    def x(self) -> np.ndarray:
        """The level estimate [cm], shape (4,)."""
        return self._state[:4]

    @property
    def d(self) -> np.ndarray:
        """The disturbance estimate [cm per sample], shape (4,); zeros without ``q_d``."""
        return self._state[4:] if self.q_d is not None else np.zeros(4)

    def step(self, z, u) -> np.ndarray:
        """Predict with ``u`` (held over the last period), update with ``z``; returns the estimate.

        Parameters
        ----------
        z : array_like, shape (4,)
            Measured levels [cm].
        u : array_like, shape (2,)
            Voltages commanded over the last period [V].

        Returns
        -------
        numpy.ndarray, shape (4,)
            The estimate [cm].
        """
        n = self._state.size
        packed = np.concatenate([self._state, self.P.ravel(order="F"), _measurement(z), input_column(u)])
        out = np.asarray(self._fn.call([packed])[0]).ravel()
        self._state = out[:n]
        self.P = out[n:].reshape(n, n, order="F")
        return self.x.copy()

    def casadi_update(self) -> tuple:
        """The step as a CasADi function, for a closed loop fused in one graph.

        Returns
        -------
        tuple
            ``(function, state)``: ``function(state, z, u) -> (state, x)``
            with the state ``[x (4), P (16, column-major)]`` (with ``q_d``:
            ``[x (4), d (4), P (64)]``), and the current state. The same
            arithmetic as :meth:`step`.
        """
        n = self._state.size
        state, z, u = ca.SX.sym("state", n + n * n), ca.SX.sym("z", 4), ca.SX.sym("u", 2)
        out = self._fn(ca.vertcat(state, z, u))
        fun = ca.Function("ekf_update", [state, z, u], [out, out[:4]])
        return fun, np.concatenate([self._state, self.P.ravel(order="F")])


class LoopRandomWalk:
    """The paper's per-channel random-walk Kalman filter, step by step (as :func:`random_walk_filter`).

    Parameters
    ----------
    x0 : array_like, shape (4,)
        First measurement [cm].
    dt : float, optional
        Sampling period [s] (unused: the filter has no model).
    params : QuadTankParams, optional
        Unused, for a common signature.
    q, r : float
        Process and measurement noise variances.
    """

    name = "random_walk"

    def __init__(self, x0, dt: float | None = None, params=None, q: float = PAPER_Q, r: float = PAPER_R):
        self.x = as_finite_array(x0, "x0", last=4).reshape(4).copy()
        self.q, self.r = positive(q, "q"), positive(r, "r")
        self.P = np.full(4, self.r)
        self.step(self.x)  # as random_walk_filter: start at x0 with variance r, then update with x0

    def step(self, z, u=None) -> np.ndarray:
        """Update with the measurement ``z`` (the input is not used).

        Parameters
        ----------
        z : array_like, shape (4,)
            Measured levels [cm].
        u : array_like, optional
            Input over the last period (unused).

        Returns
        -------
        numpy.ndarray, shape (4,)
            The estimate [cm].
        """
        z = _measurement(z)
        P = self.P + self.q
        K = P / (P + self.r)
        self.x = self.x + K * (z - self.x)
        self.P = (1 - K) * P
        return self.x.copy()

    def casadi_update(self) -> tuple:
        """The step as a CasADi function, for a closed loop fused in one graph.

        Returns
        -------
        tuple
            ``(function, state)``: ``function(state, z, u) -> (state, x)``
            with the state ``[x (4), P (4)]``, and the current state. The
            same arithmetic as :meth:`step`.
        """
        state, z, u = ca.SX.sym("state", 8), ca.SX.sym("z", 4), ca.SX.sym("u", 2)
        x, P = state[:4], state[4:] + self.q
        K = P / (P + self.r)
        x = x + K * (z - x)
        fun = ca.Function("random_walk_update", [state, z, u], [ca.vertcat(x, (1 - K) * P), x])
        return fun, np.concatenate([self.x, self.P])


class LoopRaw:
    """No filter: the controller sees the raw measurements.

    Parameters
    ----------
    x0 : array_like, shape (4,)
        First measurement [cm].
    dt : float, optional
        Unused, for a common signature.
    params : QuadTankParams, optional
        Unused, for a common signature.
    """

    name = "none"

    def __init__(self, x0, dt: float | None = None, params=None):
        self.x = as_finite_array(x0, "x0", last=4).reshape(4).copy()

    def step(self, z, u=None) -> np.ndarray:
        """The measurement itself.

        Parameters
        ----------
        z : array_like, shape (4,)
            Measured levels [cm].
        u : array_like, optional
            Input over the last period (unused).

        Returns
        -------
        numpy.ndarray, shape (4,)
            ``z``.
        """
        self.x = _measurement(z).copy()
        return self.x.copy()

    def casadi_update(self) -> tuple:
        """The step as a CasADi function, for a closed loop fused in one graph.

        Returns
        -------
        tuple
            ``(function, state)``: ``function(state, z, u) -> (state, x)``
            with the state the last reading, and the current state.
        """
        state, z, u = ca.SX.sym("state", 4), ca.SX.sym("z", 4), ca.SX.sym("u", 2)
        return ca.Function("raw_update", [state, z, u], [z, z]), self.x.copy()


def _measurement(z) -> np.ndarray:
    """Four finite levels, or a ``ValueError`` naming ``z``: a NaN reading never becomes an estimate."""
    z = np.asarray(z, dtype=float)
    if z.shape != (4,) or not np.all(np.isfinite(z)):
        z = as_finite_array(z, "z", last=4).reshape(4)
    return z


#: Disturbance variance of the augmented loop EKF ("ekf_disturbance") [cm^2 per sample^2]: small enough that the
#: sensor noise barely reaches the estimate, large enough that a 10 % pump-gain step is absorbed in about 20 s.
DISTURBANCE_Q = 1e-8


def _ekf_disturbance(x0, dt: float, params: plant.QuadTankParams = plant.MINIMUM_PHASE) -> LoopEKF:
    est = LoopEKF(x0, dt, params, q_d=DISTURBANCE_Q)
    est.name = "ekf_disturbance"
    return est


ESTIMATORS = {"ekf": LoopEKF, "ekf_disturbance": _ekf_disturbance, "random_walk": LoopRandomWalk, "none": LoopRaw}


def make_estimator(name: str, x0, dt: float, params: plant.QuadTankParams = plant.MINIMUM_PHASE):
    """A closed-loop estimator by name: ``"ekf"``, ``"ekf_disturbance"``, ``"random_walk"`` or ``"none"``.

    ``"ekf_disturbance"`` is the plant EKF augmented with four integrating
    disturbance states (:class:`LoopEKF` with ``q_d =`` :data:`DISTURBANCE_Q`),
    the estimator of the offset-free NMPC.

    Parameters
    ----------
    name : {"ekf", "ekf_disturbance", "random_walk", "none"}
        The estimator.
    x0 : array_like, shape (4,)
        First measurement [cm].
    dt : float
        Sampling period [s].
    params : QuadTankParams
        The EKF's plant model.

    Returns
    -------
    LoopEKF, LoopRandomWalk or LoopRaw
        The estimator.
    """
    if name not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {tuple(ESTIMATORS)}, got {name!r}")
    return ESTIMATORS[name](x0, dt, params)
