"""Steady states, linearisation, zeros, gains and step responses of the plant."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from quadtank.core.validate import as_finite_array, non_negative, positive, positive_int
from quadtank.plant.integrate import simulate
from quadtank.plant.ode import MINIMUM_PHASE, NONMINIMUM_PHASE, P_MINUS, P_PLUS, derivatives, jacobians

if TYPE_CHECKING:
    from quadtank.plant.ode import QuadTankParams

__all__ = [
    "steady_state", "voltages_for_levels", "Linearization", "linearize", "transmission_zeros",
    "zeros_closed_form", "dc_gain", "relative_gain", "is_minimum_phase", "Analysis", "analyse", "step_responses",
]


def steady_state(v, params: QuadTankParams = MINIMUM_PHASE) -> np.ndarray:
    r"""Levels at which constant voltages ``v`` hold the plant at rest [cm].

    Setting :math:`\dot h = 0` gives, tank by tank from the top,
    :math:`a_3\sqrt{2gh_3} = (1-\gamma_2)k_2v_2`,
    :math:`a_4\sqrt{2gh_4} = (1-\gamma_1)k_1v_1`, and for the lower tanks
    :math:`a_1\sqrt{2gh_1} = \gamma_1k_1v_1 + (1-\gamma_2)k_2v_2` and
    :math:`a_2\sqrt{2gh_2} = \gamma_2k_2v_2 + (1-\gamma_1)k_1v_1`.

    Parameters
    ----------
    v : array_like, shape (..., 2)
        Non-negative pump voltages [V].
    params : QuadTankParams
        The plant.

    Examples
    --------
    >>> steady_state([3.0, 3.0]).round(2)
    array([12.26, 12.78,  1.63,  1.41])
    """
    v = as_finite_array(v, "v", last=2)
    if np.any(v < 0):
        raise ValueError("v must be non-negative: a pump cannot run backwards")
    p = params
    v1, v2 = v[..., 0], v[..., 1]
    flows = np.stack(
        [
            p.gamma1 * p.k1 * v1 + (1 - p.gamma2) * p.k2 * v2,
            p.gamma2 * p.k2 * v2 + (1 - p.gamma1) * p.k1 * v1,
            (1 - p.gamma2) * p.k2 * v2,
            (1 - p.gamma1) * p.k1 * v1,
        ],
        axis=-1,
    )
    return (flows / p.a) ** 2 / (2 * p.g)


def voltages_for_levels(h1: float, h2: float, params: QuadTankParams = MINIMUM_PHASE) -> np.ndarray:
    r"""Voltages that hold the lower tanks at ``(h1, h2)`` in steady state [V].

    The steady outflows of the lower tanks are linear in ``v``:

    .. math::

        \begin{bmatrix}\gamma_1k_1 & (1-\gamma_2)k_2\\ (1-\gamma_1)k_1 & \gamma_2k_2\end{bmatrix} v
        = \begin{bmatrix}a_1\sqrt{2gh_1}\\ a_2\sqrt{2gh_2}\end{bmatrix},

    singular when :math:`\gamma_1 + \gamma_2 = 1`.

    Parameters
    ----------
    h1, h2 : float
        Wanted levels of the lower tanks [cm].
    params : QuadTankParams
        The plant.

    Returns
    -------
    numpy.ndarray, shape (2,)
        The voltages [V].

    Raises
    ------
    ValueError
        If a level is negative or not finite, the valves make the system
        singular, or the levels need a negative voltage.

    Examples
    --------
    >>> v = voltages_for_levels(12.0, 14.0)
    >>> np.allclose(steady_state(v)[:2], [12.0, 14.0])
    True
    """
    for name, value in (("h1", h1), ("h2", h2)):
        non_negative(value, name)
    p = params
    M = np.array([[p.gamma1 * p.k1, (1 - p.gamma2) * p.k2], [(1 - p.gamma1) * p.k1, p.gamma2 * p.k2]])
    if abs(np.linalg.det(M)) < 1e-12:
        raise ValueError("gamma1 + gamma2 = 1 makes the steady-state map singular")
    rhs = np.array([p.a1 * np.sqrt(2 * p.g * h1), p.a2 * np.sqrt(2 * p.g * h2)])
    v = np.linalg.solve(M, rhs)
    if np.any(v < -1e-12):
        raise ValueError(f"levels (h1, h2) = ({h1}, {h2}) need a negative voltage {v.round(4)}")
    return np.maximum(v, 0.0)


@dataclass(frozen=True)
class Linearization:
    """First-order model ``d(dh)/dt = A dh + B dv + f0``, ``dy = C dh`` about ``(h0, v0)``.

    ``dh = h - h0`` and ``dv = v - v0``; ``f0 = f(h0, v0)`` is zero at an
    equilibrium and keeps the model exact to first order elsewhere. ``C``
    selects the controlled levels h1 and h2. When ``dt`` is set, ``A``,
    ``B`` and ``d`` are the zero-order-hold discretisation over ``dt``
    seconds: ``dh+ = A dh + B dv + d``.
    """

    A: np.ndarray  # state matrix [1/s], or discrete [-]
    B: np.ndarray  # input matrix [cm/(V s)], or discrete [cm/V]
    C: np.ndarray  # output selection [-]
    h0: np.ndarray  # operating levels [cm]
    v0: np.ndarray  # operating voltages [V]
    f0: np.ndarray  # level rates at the operating point, f(h0, v0) [cm/s]
    dt: float | None = None  # sampling period [s]; None means continuous time
    d: np.ndarray | None = None  # discrete drift over one period [cm]; None in continuous time

    def step(self, h, v) -> np.ndarray:
        """Discrete-time prediction of the next levels from ``h`` and ``v``.

        Only defined for a discretised linearisation.

        Parameters
        ----------
        h : array_like, shape (..., 4)
            Levels [cm].
        v : array_like, shape (..., 2)
            Voltages held over the step [V].

        Returns
        -------
        numpy.ndarray, shape (..., 4)
            The levels one step later [cm].
        """
        if self.dt is None:
            raise ValueError("dt: step() needs a discretised linearisation; pass dt to linearize()")
        h = as_finite_array(h, "h", last=4)
        v = as_finite_array(v, "v", last=2)
        return self.h0 + (h - self.h0) @ self.A.T + (v - self.v0) @ self.B.T + self.d


def linearize(h0=P_MINUS.h, v0=None, params: QuadTankParams = MINIMUM_PHASE, dt: float | None = None) -> Linearization:
    r"""Jacobian linearisation of :func:`derivatives` at an operating point.

    The Jacobians come from CasADi's automatic differentiation of the one
    ODE definition. With ``dt`` the model is discretised exactly under
    zero-order hold, :math:`A_d = e^{A\,dt}`,
    :math:`B_d = \int_0^{dt} e^{A s}\,ds\,B` and
    :math:`d = \int_0^{dt} e^{A s}\,ds\,f_0`. The drift :math:`f_0 = f(h_0, v_0)`
    vanishes at an equilibrium; at any other point (such as Johansson's
    rounded levels) it keeps the prediction exact to first order.

    Parameters
    ----------
    h0 : array_like, shape (4,)
        Operating levels [cm]; all must be positive (the square root is not
        differentiable at an empty tank).
    v0 : array_like, shape (2,), optional
        Operating voltages [V]; by default the ones holding ``h0[:2]``.
    params : QuadTankParams
        The plant.
    dt : float, optional
        Sampling period [s] for the discretisation.

    Examples
    --------
    Johansson's time constants :math:`T_i = (A_i/a_i)\sqrt{2h_i/g}`:

    >>> lin = linearize(P_MINUS.h, P_MINUS.v)
    >>> (-1 / np.diag(lin.A)).round(1)
    array([62.7, 90.3, 23.9, 30. ])
    """
    h0 = as_finite_array(h0, "h0", last=4).reshape(4)
    if np.any(h0 <= 0):
        raise ValueError("h0 must be positive in every tank to linearise")
    v0 = voltages_for_levels(h0[0], h0[1], params) if v0 is None else as_finite_array(v0, "v0", last=2).reshape(2)
    A, B = jacobians(params)(h0, v0)
    f0 = derivatives(h0, v0, params)
    C = np.hstack([np.eye(2), np.zeros((2, 2))])
    if dt is None:
        return Linearization(A, B, C, h0, v0, f0)
    positive(dt, "dt")
    n, m = B.shape
    block = np.zeros((n + m + 1, n + m + 1))
    block[:n, :n], block[:n, n:n + m], block[:n, -1] = A, B, f0
    E = scipy.linalg.expm(block * dt)
    return Linearization(E[:n, :n], E[:n, n:n + m], C, h0, v0, f0, float(dt), E[:n, -1])


def transmission_zeros(lin: Linearization) -> np.ndarray:
    r"""Transmission zeros of ``(A, B, C)`` from v to (h1, h2), continuous time.

    They are the finite generalised eigenvalues of the Rosenbrock pencil
    :math:`\left(\begin{smallmatrix}A & B\\ C & 0\end{smallmatrix}\right) - s
    \left(\begin{smallmatrix}I & 0\\ 0 & 0\end{smallmatrix}\right)`.

    Parameters
    ----------
    lin : Linearization
        A continuous-time linearisation (``dt=None``).

    Returns
    -------
    numpy.ndarray
        The zeros [1/s], sorted by real part.

    Examples
    --------
    >>> z = transmission_zeros(linearize(P_MINUS.h, P_MINUS.v))
    >>> bool(np.all(z.real < 0))
    True
    """
    if lin.dt is not None:
        raise ValueError("lin: transmission_zeros expects a continuous-time linearisation (dt=None)")
    n, m = lin.B.shape
    p = lin.C.shape[0]
    M = np.block([[lin.A, lin.B], [lin.C, np.zeros((p, m))]])
    N = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((p, n + m))]])
    w = scipy.linalg.eigvals(M, N)
    z = w[np.isfinite(w)]
    return z[np.argsort(z.real)]


def zeros_closed_form(h0, params: QuadTankParams = MINIMUM_PHASE) -> np.ndarray:
    r"""Johansson's zeros, the roots of :math:`(1+T_3s)(1+T_4s) = \frac{(1-\gamma_1)(1-\gamma_2)}{\gamma_1\gamma_2}`.

    An independent check on :func:`transmission_zeros` (Johansson 2000, Eq. 4).

    Parameters
    ----------
    h0 : array_like, shape (4,)
        Operating levels [cm].
    params : QuadTankParams
        The plant.

    Returns
    -------
    numpy.ndarray
        The two zeros [1/s], sorted by real part.
    """
    h0 = as_finite_array(h0, "h0", last=4).reshape(4)
    p = params
    T = p.A / p.a * np.sqrt(2 * h0 / p.g)
    eta = (1 - p.gamma1) * (1 - p.gamma2) / (p.gamma1 * p.gamma2)
    z = np.roots([T[2] * T[3], T[2] + T[3], 1 - eta])
    return z[np.argsort(z.real)]


def dc_gain(lin: Linearization) -> np.ndarray:
    r"""Steady-state gain :math:`G(0) = -C A^{-1} B` from v to (h1, h2) [cm/V].

    Parameters
    ----------
    lin : Linearization
        A continuous-time linearisation (``dt=None``).

    Returns
    -------
    numpy.ndarray, shape (2, 2)
        The gain [cm/V].

    Examples
    --------
    >>> op = steady_state(P_MINUS.v)
    >>> dc_gain(linearize(op, P_MINUS.v)).round(2)
    array([[5.19, 2.98],
           [2.83, 5.69]])
    """
    if lin.dt is not None:
        raise ValueError("lin: dc_gain expects a continuous-time linearisation (dt=None)")
    return -lin.C @ np.linalg.solve(lin.A, lin.B)


def relative_gain(params: QuadTankParams = MINIMUM_PHASE) -> float:
    r"""Bristol's relative gain :math:`\lambda = \gamma_1\gamma_2/(\gamma_1+\gamma_2-1)` for the v1-h1 pairing.

    It is the (1, 1) entry of :math:`G(0) \circ G(0)^{-\top}` and depends on
    the valves only (Johansson 2000). Negative means the diagonal pairing
    reverses sign when the other loop closes.

    Parameters
    ----------
    params : QuadTankParams
        The plant.

    Returns
    -------
    float
        :math:`\lambda`.

    Examples
    --------
    >>> round(relative_gain(MINIMUM_PHASE), 3), round(relative_gain(NONMINIMUM_PHASE), 3)
    (1.4, -0.636)
    """
    s = params.gamma1 + params.gamma2 - 1.0
    if s == 0:
        raise ValueError("gamma1 + gamma2 = 1: the relative gain is infinite")
    return params.gamma1 * params.gamma2 / s


def is_minimum_phase(params: QuadTankParams = MINIMUM_PHASE) -> bool:
    """Johansson's test: the plant is minimum phase iff ``gamma1 + gamma2 > 1``.

    At ``gamma1 + gamma2 = 1`` a zero sits at the origin, which is not
    minimum phase either.

    Parameters
    ----------
    params : QuadTankParams
        The plant.

    Returns
    -------
    bool
        Whether both zeros lie in the open left half-plane.

    Examples
    --------
    >>> is_minimum_phase(MINIMUM_PHASE), is_minimum_phase(NONMINIMUM_PHASE)
    (True, False)
    """
    return params.gamma1 + params.gamma2 > 1.0


@dataclass(frozen=True)
class Analysis:
    """What the linearisation at a steady state says about a setting (:func:`analyse`)."""

    h: np.ndarray  # steady levels h1..h4 [cm]
    time_constants: np.ndarray  # -1 / diag(A), per tank [s]
    zeros: np.ndarray  # transmission zeros of the linearisation [rad/s]
    zeros_closed_form: np.ndarray  # Johansson's closed form of the same zeros [rad/s]
    relative_gain: float  # Bristol's relative gain of the v1-h1 pairing [-]
    minimum_phase: bool  # Johansson's test, gamma1 + gamma2 > 1


def analyse(params: QuadTankParams = MINIMUM_PHASE, v=P_MINUS.v) -> Analysis:
    """Steady state, time constants, zeros (computed and closed form) and relative gain at constant voltages.

    Parameters
    ----------
    params : QuadTankParams
        The plant.
    v : array_like, shape (2,)
        Pump voltages held [V].

    Returns
    -------
    Analysis
        The findings.

    Examples
    --------
    >>> a = analyse(NONMINIMUM_PHASE, P_PLUS.v)
    >>> a.minimum_phase, bool(a.zeros.real.max() > 0)
    (False, True)
    """
    hs = steady_state(v, params)
    lin = linearize(hs, v, params)
    return Analysis(h=hs, time_constants=-1.0 / np.diag(lin.A), zeros=transmission_zeros(lin),
                    zeros_closed_form=zeros_closed_form(hs, params), relative_gain=float(relative_gain(params)),
                    minimum_phase=is_minimum_phase(params))


def step_responses(dt: float = 1.0, n: int = 600):
    """Responses to a +0.5 V step of pump 1 from the steady states of both settings, nonlinear and linearised.

    Parameters
    ----------
    dt : float
        Sampling period of the responses [s].
    n : int
        Samples after the step.

    Returns
    -------
    t : numpy.ndarray
        Times [s].
    nonlinear, linearised : dict
        Level deviations from the steady state by setting name, shape ``(n + 1, 4)`` [cm].
    """
    positive(dt, "dt")
    positive_int(n, "n")
    t = np.arange(n + 1) * dt
    nonlinear, linearised = {}, {}
    for label, params, op in (("minimum phase", MINIMUM_PHASE, P_MINUS),
                              ("non-minimum phase", NONMINIMUM_PHASE, P_PLUS)):
        hs = steady_state(op.v, params)
        v = np.tile(np.add(op.v, [0.5, 0.0]), (n, 1))
        dlin = linearize(hs, op.v, params, dt=dt)
        h_lin = [hs]
        for k in range(n):
            h_lin.append(dlin.step(h_lin[-1], v[k]))
        nonlinear[label] = simulate(hs, v, dt=dt, params=params) - hs
        linearised[label] = np.array(h_lin) - hs
    return t, nonlinear, linearised
