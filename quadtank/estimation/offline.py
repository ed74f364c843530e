"""Kalman filtering of a recorded experiment (Section V-C)."""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter
from tqdm.auto import tqdm

from quadtank import plant
from quadtank.core import cache, scales
from quadtank.core.casadi_tools import can_compile, compiled_or_vm
from quadtank.core.validate import as_finite_array, positive, voltages

__all__ = ["PAPER_Q", "PAPER_R", "random_walk_filter", "random_walk_smoother", "PlantEKF", "ekf_filter"]

PAPER_Q = 1e-5  # process noise variance of Section V-C [cm^2]

PAPER_R = 1e-2  # measurement noise variance of Section V-C [cm^2]

#: Level below which the EKF linearises at the floor instead [cm]: the
#: square root has an infinite slope at an empty tank.
JACOBIAN_FLOOR = 1e-3


def random_walk_filter(z, q: float = PAPER_Q, r: float = PAPER_R) -> np.ndarray:
    """The paper's per-channel random-walk Kalman filter, run over a record.

    The channels are independent (``F = H = I`` with diagonal ``Q``, ``R``
    and ``P``), so one filterpy filter over all channels equals one scalar
    filter per channel. It starts at the first measurement with variance
    ``r``.

    Parameters
    ----------
    z : array_like, shape (n, m)
        Measurements, one column per channel.
    q, r : float
        Process and measurement noise variances.

    Returns
    -------
    numpy.ndarray, shape (n, m)
        Filtered estimates, ``x[k]`` using ``z[:k+1]``.

    Examples
    --------
    >>> z = np.full((200, 1), 5.0)
    >>> float(random_walk_filter(z)[-1, 0])
    5.0
    """
    kf, z = _random_walk_kf(z, q, r)
    # filterpy predicts before it updates; the first update then uses z[0].
    means, _, _, _ = kf.batch_filter(z)
    return means[:, :, 0]


def _random_walk_kf(z, q: float, r: float) -> tuple[KalmanFilter, np.ndarray]:
    """Independent random walks per channel, started at the first measurement with variance ``r``.

    Checks the arguments and returns the filter with the measurements shaped
    for ``batch_filter``.
    """
    z = as_finite_array(z, "z")
    if z.ndim != 2 or z.shape[0] < 1:
        raise ValueError(f"z must have shape (n, m), got {z.shape}")
    positive(q, "q")
    positive(r, "r")
    m = z.shape[1]
    kf = KalmanFilter(dim_x=m, dim_z=m)
    kf.x = z[0].reshape(m, 1).copy()
    kf.F = np.eye(m)
    kf.H = np.eye(m)
    kf.P = np.eye(m) * r
    kf.Q = np.eye(m) * q
    kf.R = np.eye(m) * r
    return kf, z.reshape(-1, m, 1)


def random_walk_smoother(z, q: float = PAPER_Q, r: float = PAPER_R) -> np.ndarray:
    """The paper's random-walk filter followed by a Rauch-Tung-Striebel backward pass.

    Same model and covariances as :func:`random_walk_filter`, and just as
    model-free, but each estimate uses the whole record, before and after
    it (filterpy's ``rts_smoother``). The smoother cannot run in a loop,
    but identification is offline: it removes the filter's lag, which is
    where most of the filter's error against the true levels comes from.

    Parameters
    ----------
    z : array_like, shape (n, m)
        Measurements, one column per channel.
    q, r : float
        Process and measurement noise variances.

    Returns
    -------
    numpy.ndarray, shape (n, m)
        Smoothed estimates, ``x[k]`` using all of ``z``.

    Examples
    --------
    A ramp is tracked by the filter with a lag, by the smoother without:

    >>> z = np.linspace(0.0, 10.0, 2001)[:, None]
    >>> lag = z[1000, 0] - random_walk_filter(z)[1000, 0]
    >>> bool(lag > 0.1), bool(abs(z[1000, 0] - random_walk_smoother(z)[1000, 0]) < 1e-6)
    (True, True)
    """
    kf, z = _random_walk_kf(z, q, r)
    means, covs, _, _ = kf.batch_filter(z)
    smoothed, _, _, _ = kf.rts_smoother(means, covs)
    return smoothed[:, :, 0]


@functools.lru_cache(maxsize=16)
def _prediction(params: plant.QuadTankParams, dt: float, substeps: int | None = None) -> ca.Function:
    """CasADi ``(h, v) -> (F(h, v), dF/dh)``: the EKF's model and its Jacobian."""
    h = ca.SX.sym("h", 4)
    v = ca.SX.sym("v", 2)
    x = plant.step_function(params, dt, substeps)(h, v)
    return ca.Function("ekf_prediction", [h, v], [x, ca.jacobian(x, h)])


class PlantEKF(ExtendedKalmanFilter):
    """Extended Kalman filter on the quadruple-tank model (filterpy).

    Parameters
    ----------
    x0 : array_like, shape (4,)
        Initial level estimate [cm], e.g. the first measurement.
    dt : float
        Sampling period [s].
    params : QuadTankParams
        Model of the plant.
    q, r : float
        Process and measurement noise variances (Section V-C by default).
    p0 : float
        Initial estimate variance; ``r`` by default.
    substeps : int, optional
        RK4 substeps of the filter's model over ``dt`` (0.01 s each by default).

    Examples
    --------
    >>> ekf = PlantEKF(plant.P_MINUS.h, dt=0.05)
    >>> x = ekf.step(plant.P_MINUS.h, plant.P_MINUS.v)
    >>> bool(np.allclose(x, plant.P_MINUS.h, atol=1e-3))
    True
    """

    def __init__(self, x0, dt: float, params: plant.QuadTankParams = plant.MINIMUM_PHASE,
                 q: float = PAPER_Q, r: float = PAPER_R, p0: float | None = None, substeps: int | None = None):
        super().__init__(dim_x=4, dim_z=4, dim_u=2)
        x0 = as_finite_array(x0, "x0", last=4).reshape(4)
        positive(q, "q")
        positive(r, "r")
        self.dt = positive(dt, "dt")
        self._predict_fn = _prediction(params, self.dt, substeps)
        self.x = x0.reshape(4, 1).copy()
        self.P = np.eye(4) * (r if p0 is None else positive(p0, "p0"))
        self.Q = np.eye(4) * q
        self.R = np.eye(4) * r

    def predict_x(self, u=0):
        """Propagate the mean through the plant model and set ``F`` to its Jacobian.

        Parameters
        ----------
        u : array_like, shape (2,)
            Voltages held over the last period [V].
        """
        x = self.x[:, 0]
        x_next, jac = self._predict_fn(x, u)
        lin = self._predict_fn(np.maximum(x, JACOBIAN_FLOOR), u)[1] if np.any(x < JACOBIAN_FLOOR) else jac
        self.F = np.array(lin)
        self.x = np.array(x_next).reshape(4, 1)

    def step(self, z, u) -> np.ndarray:
        """Predict with the inputs ``u`` applied over the last period, then update with ``z``.

        Returns the posterior level estimate, shape (4,).

        Parameters
        ----------
        z : array_like, shape (4,)
            Measured levels [cm].
        u : array_like, shape (2,)
            Voltages commanded over the last period [V].

        Returns
        -------
        numpy.ndarray, shape (4,)
            The posterior estimate [cm].
        """
        z = as_finite_array(z, "z", last=4).reshape(4, 1)
        u = input_column(u)
        self.predict(u)
        self.update(z, HJacobian=_identity_jacobian, Hx=_identity)
        return self.x[:, 0].copy()


def _identity(x):
    return x


def _identity_jacobian(x):
    return np.eye(4)


def ekf_filter(z, v, dt: float, params: plant.QuadTankParams = plant.MINIMUM_PHASE,
               q: float = PAPER_Q, r: float = PAPER_R, progress: bool | None = None) -> np.ndarray:
    """Run :class:`PlantEKF` over a record.

    ``v[k]`` is the input held over ``[t_k, t_{k+1})``; the filter starts at
    the first measurement and returns ``x[k]`` using ``z[:k+1]``. The steps
    run as one CasADi function over the record (:func:`ekf_step`, mapped),
    which a test checks against :class:`PlantEKF`, step by step, to 1e-10.

    Parameters
    ----------
    z : array_like, shape (n, 4)
        Measured levels [cm].
    v : array_like, shape (n, 2)
        Inputs the filter believes were applied [V] (the commanded ones).
    dt : float
        Sampling period [s].
    params : QuadTankParams
        The filter's plant model.
    q, r : float
        Process and measurement noise variances.
    progress : bool, optional
        Show a progress bar; by default on, unless fast mode or ``TQDM_DISABLE`` is set.

    Returns
    -------
    numpy.ndarray, shape (n, 4)
        Filtered estimates [cm].
    """
    z = as_finite_array(z, "z", last=4)
    v = voltages(v)
    if z.ndim != 2 or v.shape[0] != z.shape[0]:
        raise ValueError(f"z and v must have shapes (n, 4) and (n, 2), got {z.shape} and {v.shape}")
    dt, q, r = positive(dt, "dt"), positive(q, "q"), positive(r, "r")
    # filterpy's first update, with z[0] from x = z[0] and P = r I: the mean
    # stays, and the Joseph form gives P = (r/2)^2/r + (1/2)^2 r = r/2.
    state = np.concatenate([z[0], (np.eye(4) * (r / 2.0)).ravel(order="F")])
    out = np.empty_like(z)
    out[0] = z[0]
    show = not scales.progress_disabled() if progress is None else progress
    with tqdm(total=z.shape[0] - 1, desc="EKF", unit="sample", disable=not show, mininterval=1.0) as bar:
        for start in range(1, z.shape[0], _EKF_CHUNK):
            stop = min(start + _EKF_CHUNK, z.shape[0])
            run = _ekf_run(params, dt, q, r, stop - start)
            inputs = np.hstack([z[start:stop], v[start - 1: stop - 1]]).T
            states = np.asarray(run(state, inputs))
            out[start:stop] = states[:4].T
            state = states[:, -1]
            bar.update(stop - start)
    return out


#: Samples per call of the whole-record EKF (the progress bar moves once per call).
_EKF_CHUNK = 10_000


@functools.lru_cache(maxsize=16)
def _ekf_run(params: plant.QuadTankParams, dt: float, q: float, r: float, n: int) -> ca.Function:
    """``n`` steps of :func:`ekf_step` in one call: ``(x and vec(P), [z; v] per column) -> states``."""
    step = ekf_step(params, dt, q, r, None)
    s = ca.SX.sym("s", 20)
    zu = ca.SX.sym("zu", 6)
    one = ca.Function("ekf_one", [s, zu], [step(ca.vertcat(s, zu))])
    return _compiled_step(one).mapaccum("ekf_run", n)


def _compiled_step(one: ca.Function) -> ca.Function:
    """The EKF step compiled once into the cache's libraries when a C compiler is here; else CasADi's VM."""
    return compiled_or_vm(one, cache.cache_dir() / "compiled") if can_compile(say=False) else one


# ----- step-by-step estimators for the closed loop ----------------------------
#
# The closed loop calls its estimator 7500 times per run, so the EKF there is
# one CasADi function (predict and update together) instead of filterpy's
# dozen numpy calls. A test checks it against :class:`PlantEKF` to 1e-10.


@functools.lru_cache(maxsize=16)
def ekf_step(params: plant.QuadTankParams, dt: float, q: float, r: float, substeps: int | None,
              q_d: float | None = None) -> ca.Function:
    """The loop EKF's step; with ``q_d`` it also estimates a constant disturbance ``d`` of every level's update."""
    nd = 0 if q_d is None else 4
    n = 4 + nd
    x = ca.SX.sym("x", n)
    P = ca.SX.sym("P", n, n)
    z = ca.SX.sym("z", 4)
    u = ca.SX.sym("u", 2)
    F = plant.step_function(params, dt, substeps)
    y = ca.SX.sym("y", n)
    model = F(y[:4], u) if not nd else ca.vertcat(F(y[:4], u) + y[4:], y[4:])
    xp = ca.substitute(model, y, x)
    jac = ca.Function("ekf_jacobian", [y, u], [ca.jacobian(model, y)])
    Fx = jac(ca.vertcat(ca.fmax(x[:4], JACOBIAN_FLOOR), x[4:]), u)  # the EKF's Jacobian floor, as in PlantEKF
    Qn = ca.diag(ca.DM([q] * 4 + [q_d] * nd)) if nd else q * ca.DM.eye(4)
    Pp = ca.mtimes([Fx, P, Fx.T]) + Qn
    if nd:
        C = ca.horzcat(ca.DM.eye(4), ca.DM.zeros(4, nd))
        S = Pp[:4, :4] + r * ca.DM.eye(4)
        K = ca.mtimes(Pp[:, :4], ca.inv(S))
        I_K = ca.DM.eye(n) - ca.mtimes(K, C)
    else:  # the paper's filter, expression for expression
        S = Pp + r * ca.DM.eye(4)
        K = ca.mtimes(Pp, ca.inv(S))
        I_K = ca.DM.eye(4) - K
    x_new = xp + ca.mtimes(K, z - xp[:4])
    # Joseph form, as filterpy's update
    P_new = ca.mtimes([I_K, Pp, I_K.T]) + r * ca.mtimes(K, K.T)
    return ca.Function("ekf_step", [ca.vertcat(x, ca.vec(P), z, u)], [ca.vertcat(x_new, ca.vec(P_new))])


def input_column(u) -> np.ndarray:
    """Two finite, non-negative voltages, or a ``ValueError`` naming ``u``."""
    u = np.asarray(u, dtype=float)
    if u.shape != (2,) or not np.all(np.isfinite(u)):
        u = as_finite_array(u, "u", last=2).reshape(2)
    if u[0] < 0 or u[1] < 0:
        raise ValueError(f"u: pump voltages cannot be negative, got {u.min():.4g} V")
    return u
