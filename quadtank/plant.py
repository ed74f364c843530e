r"""The quadruple-tank process (Section III-A, Table I).

The four mass balances are written **once**, in :func:`_balances`, with the
arithmetic left to the caller's backend. :func:`derivatives` evaluates them
on numpy arrays, CasADi symbols or torch tensors:

.. math::

    \dot h_1 &= -\tfrac{a_1}{A_1}\sqrt{2 g h_1} + \tfrac{a_3}{A_1}\sqrt{2 g h_3}
               + \tfrac{\gamma_1 k_1}{A_1} v_1, \\
    \dot h_2 &= -\tfrac{a_2}{A_2}\sqrt{2 g h_2} + \tfrac{a_4}{A_2}\sqrt{2 g h_4}
               + \tfrac{\gamma_2 k_2}{A_2} v_2, \\
    \dot h_3 &= -\tfrac{a_3}{A_3}\sqrt{2 g h_3} + \tfrac{(1-\gamma_2) k_2}{A_3} v_2, \\
    \dot h_4 &= -\tfrac{a_4}{A_4}\sqrt{2 g h_4} + \tfrac{(1-\gamma_1) k_1}{A_4} v_1.

Everything else in this module (steady states, linearisation, zeros and the
simulator) is derived from that one definition.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from ._checks import as_finite_array, non_negative, positive, positive_int, voltages

__all__ = [
    "QuadTankParams",
    "MINIMUM_PHASE",
    "NON_MINIMUM_PHASE",
    "RIG_HEIGHT",
    "OperatingPoint",
    "P_MINUS",
    "P_PLUS",
    "derivatives",
    "steady_state",
    "voltages_for_levels",
    "Linearization",
    "linearize",
    "transmission_zeros",
    "zeros_closed_form",
    "is_minimum_phase",
    "dc_gain",
    "relative_gain",
    "Analysis",
    "analyse",
    "step_responses",
    "MAX_SUBSTEP",
    "MAX_SUBSTEPS",
    "STIFF_LEVEL",
    "check_integrable",
    "substep_count",
    "step_function",
    "simulate",
    "simulate_reference",
]


@dataclass(frozen=True)
class QuadTankParams:
    """Physical parameters of the quadruple-tank process (Table I).

    The defaults are Table I of the paper, which are Johansson's
    minimum-phase setting :math:`P_-`. ``height`` is off by default, as in
    the paper's model; :data:`RIG_HEIGHT` is the height of Johansson's
    tanks. With a height, :func:`rk4` (and so the simulator) lets a tank
    spill over at its rim: its level never exceeds the height.

    Raises
    ------
    ValueError
        If an area, flow constant or ``g`` is not positive and finite, or a
        valve ratio lies outside [0, 1]. The message names the field.

    Examples
    --------
    >>> p = QuadTankParams()
    >>> p.A1, p.a2, p.gamma1, p.gamma2
    (28.0, 0.057, 0.7, 0.6)
    >>> QuadTankParams(gamma1=1.2)
    Traceback (most recent call last):
    ...
    ValueError: gamma1 must lie in [0, 1], got 1.2
    """

    A1: float = 28.0  # cross-section of tank 1 [cm^2]
    A2: float = 32.0  # cross-section of tank 2 [cm^2]
    A3: float = 28.0  # cross-section of tank 3 [cm^2]
    A4: float = 32.0  # cross-section of tank 4 [cm^2]
    a1: float = 0.071  # outlet area of tank 1 [cm^2]
    a2: float = 0.057  # outlet area of tank 2 [cm^2]
    a3: float = 0.071  # outlet area of tank 3 [cm^2]
    a4: float = 0.057  # outlet area of tank 4 [cm^2]
    k1: float = 3.33  # flow constant of pump 1 [cm^3/(V s)]
    k2: float = 3.35  # flow constant of pump 2 [cm^3/(V s)]
    gamma1: float = 0.70  # share of pump 1 sent to tank 1 [-]
    gamma2: float = 0.60  # share of pump 2 sent to tank 2 [-]
    g: float = 981.0  # gravitational acceleration [cm/s^2]
    height: float | None = None  # tank height [cm]: a level above it spills over; None: no rim (the paper's model)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "height" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ValueError(f"{f.name} must be a real number, got {value!r}")
            if f.name.startswith("gamma"):
                if not np.isfinite(value) or not 0.0 <= value <= 1.0:
                    raise ValueError(f"{f.name} must lie in [0, 1], got {value!r}")
            else:
                positive(value, f.name)
            object.__setattr__(self, f.name, float(value))

    @property
    def A(self) -> np.ndarray:
        """Tank cross-sections ``[A1, A2, A3, A4]`` [cm^2]."""
        return np.array([self.A1, self.A2, self.A3, self.A4])

    @property
    def a(self) -> np.ndarray:
        """Outlet areas ``[a1, a2, a3, a4]`` [cm^2]."""
        return np.array([self.a1, self.a2, self.a3, self.a4])

    def input_matrix(self) -> np.ndarray:
        r"""Map from pump voltages to level rates, :math:`\partial\dot h/\partial v` [cm/(V s)].

        The model is affine in ``v``; this matrix is its constant input gain.

        Examples
        --------
        >>> QuadTankParams().input_matrix().round(4)
        array([[0.0832, 0.    ],
               [0.    , 0.0628],
               [0.    , 0.0479],
               [0.0312, 0.    ]])
        """
        return _jacobians(self)(np.ones(4), np.zeros(2))[1]


#: Table I of the paper: Johansson's minimum-phase setting P-.
MINIMUM_PHASE = QuadTankParams()

#: Johansson's non-minimum-phase setting P+ (Johansson 2000, Table II).
NON_MINIMUM_PHASE = QuadTankParams(k1=3.14, k2=3.29, gamma1=0.43, gamma2=0.34)
#: Height of the tanks of Johansson's rig [cm] (the plant drawing's 20 cm): ``QuadTankParams(height=RIG_HEIGHT)``.
RIG_HEIGHT = 20.0


@dataclass(frozen=True)
class OperatingPoint:
    """A steady operating point: levels ``h`` [cm] held by voltages ``v`` [V]."""

    h: tuple  # levels h1..h4 [cm]
    v: tuple  # pump voltages v1, v2 [V]


#: Johansson's operating point for P-; its levels are the paper's h0.
P_MINUS = OperatingPoint(h=(12.4, 12.7, 1.8, 1.4), v=(3.00, 3.00))
#: Johansson's operating point for P+.
P_PLUS = OperatingPoint(h=(12.6, 13.0, 4.8, 4.9), v=(3.15, 3.15))

#: Level below which the outflow is taken linear in the level [cm] (see :func:`_balances`).
LEVEL_FLOOR = 1e-4


def _balances(h, v, p: QuadTankParams, sqrt, pos):
    r"""The four mass balances, backend-agnostic. The only place the ODE is typed.

    ``h`` and ``v`` are sequences of four and two components; ``sqrt`` and
    ``pos`` (``max(x, 0)``) come from the backend. Levels below zero count as
    empty tanks through ``pos``.

    Torricelli's root is taken as :math:`\sqrt{h} \to h / \sqrt{\max(h, h_f)}`
    with :math:`h_f` = :data:`LEVEL_FLOOR` = 1 micrometre of water: exactly
    :math:`\sqrt{h}` above it, zero at an empty tank, and linear in between.
    The true root has an infinite slope at :math:`h = 0`: automatic
    differentiation (NMPC, EKF, PINN) then returns NaN, and the sensitivities
    of an explicit RK4 step blow up near an empty tank. With the floor the
    slope of an outflow is at most :math:`(a_i/A_i)\sqrt{2g}/\sqrt{h_f}
    \approx 11\ \mathrm{s^{-1}}`, stable for RK4 steps up to 0.25 s. The
    change to the flow is below :math:`a_i\sqrt{2g h_f} \approx 0.03` cm^3/s and
    acts only in the last micrometre.
    """
    h1, h2, h3, h4 = h
    v1, v2 = v

    def root(x):
        return x / sqrt(pos(x - LEVEL_FLOOR) + LEVEL_FLOOR)

    s2g = (2.0 * p.g) ** 0.5
    q1 = p.a1 * s2g * root(pos(h1))  # outflows [cm^3/s]
    q2 = p.a2 * s2g * root(pos(h2))
    q3 = p.a3 * s2g * root(pos(h3))
    q4 = p.a4 * s2g * root(pos(h4))
    return (
        (-q1 + q3 + p.gamma1 * p.k1 * v1) / p.A1,
        (-q2 + q4 + p.gamma2 * p.k2 * v2) / p.A2,
        (-q3 + (1.0 - p.gamma2) * p.k2 * v2) / p.A3,
        (-q4 + (1.0 - p.gamma1) * p.k1 * v1) / p.A4,
    )


def _is_casadi(x) -> bool:
    return isinstance(x, (ca.SX, ca.MX, ca.DM))


def _is_torch(x) -> bool:
    return type(x).__module__.startswith("torch")


def derivatives(h, v, params: QuadTankParams = MINIMUM_PHASE):
    r"""Level rates :math:`\dot h = f(h, v)` of Section III-A [cm/s].

    One definition serves three backends, chosen from the type of ``h``:

    - numpy (default): ``h`` is ``(..., 4)`` and ``v`` is ``(..., 2)``; the
      leading axes broadcast. NaN or inf input raises ``ValueError``.
    - CasADi: ``h`` is a 4x1 ``SX``/``MX``/``DM`` and ``v`` 2x1; returns a
      4x1 expression, for NMPC and automatic differentiation.
    - torch: ``h`` is a tensor ``(..., 4)`` and ``v`` ``(..., 2)``; returns a
      differentiable tensor, for the PINN physics loss.

    Levels below 0 count as empty tanks (no outflow). A NaN level or
    voltage gives NaN rates in every backend: it never turns into a number.

    Parameters
    ----------
    h : array_like, casadi.SX/MX/DM or torch.Tensor
        Levels h1..h4 [cm].
    v : array_like, casadi.SX/MX/DM or torch.Tensor
        Pump voltages v1, v2 [V].
    params : QuadTankParams
        Plant parameters; Table I by default.

    Returns
    -------
    same type as ``h``
        The four level rates [cm/s].

    Examples
    --------
    Johansson's (rounded) operating point is nearly, not exactly, at rest:

    >>> derivatives(P_MINUS.h, P_MINUS.v).round(4)
    array([ 0.0049,  0.0006, -0.0071,  0.0003])
    >>> derivatives(np.zeros((5, 3, 4)), np.ones(2)).shape
    (5, 3, 4)
    >>> derivatives([1.0, 1.0, 1.0], [1.0, 1.0])
    Traceback (most recent call last):
    ...
    ValueError: h must have shape (..., 4), got (3,)
    """
    if _is_casadi(h) or _is_casadi(v):
        h = h if _is_casadi(h) else ca.DM(as_finite_array(h, "h", last=4).reshape(-1, 1))
        v = v if _is_casadi(v) else ca.DM(as_finite_array(v, "v", last=2).reshape(-1, 1))
        if h.shape != (4, 1) or v.shape != (2, 1):
            raise ValueError(f"h must be 4x1 and v 2x1, got {h.shape} and {v.shape}")
        rates = _balances([h[i] for i in range(4)], [v[i] for i in range(2)], params, ca.sqrt, _casadi_pos)
        return ca.vertcat(*rates)
    if _is_torch(h):
        import torch

        v = torch.as_tensor(v, dtype=h.dtype, device=h.device)
        if h.shape[-1] != 4 or v.shape[-1] != 2:
            raise ValueError(f"h must be (..., 4) and v (..., 2), got {tuple(h.shape)} and {tuple(v.shape)}")
        rates = _balances(h.unbind(-1), v.unbind(-1), params, torch.sqrt, lambda x: torch.clamp(x, min=0.0))
        return torch.stack(torch.broadcast_tensors(*rates), dim=-1)
    h = as_finite_array(h, "h", last=4)
    v = voltages(v)
    rates = _balances(np.moveaxis(h, -1, 0), np.moveaxis(v, -1, 0), params, np.sqrt, lambda x: np.maximum(x, 0.0))
    return np.stack(np.broadcast_arrays(*rates), axis=-1)


@functools.lru_cache(maxsize=32)
def _jacobians(params: QuadTankParams) -> ca.Function:
    """CasADi function ``(h, v) -> (df/dh, df/dv)`` from the single ODE."""
    h = ca.SX.sym("h", 4)
    v = ca.SX.sym("v", 2)
    f = derivatives(h, v, params)
    return _NumpyFunction(ca.Function("plant_jacobians", [h, v], [ca.jacobian(f, h), ca.jacobian(f, v)]))


class _NumpyFunction:
    """Wrap a CasADi function so that it returns numpy arrays."""

    def __init__(self, fun: ca.Function):
        self.fun = fun

    def __call__(self, *args):
        out = self.fun(*args)
        if isinstance(out, (list, tuple)):
            return tuple(np.array(o) for o in out)
        return np.array(out)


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
    A, B = _jacobians(params)(h0, v0)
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
    >>> round(relative_gain(MINIMUM_PHASE), 3), round(relative_gain(NON_MINIMUM_PHASE), 3)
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
    >>> is_minimum_phase(MINIMUM_PHASE), is_minimum_phase(NON_MINIMUM_PHASE)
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
    >>> a = analyse(NON_MINIMUM_PHASE, P_PLUS.v)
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
                              ("non-minimum phase", NON_MINIMUM_PHASE, P_PLUS)):
        hs = steady_state(op.v, params)
        v = np.tile(np.add(op.v, [0.5, 0.0]), (n, 1))
        dlin = linearize(hs, op.v, params, dt=dt)
        h_lin = [hs]
        for k in range(n):
            h_lin.append(dlin.step(h_lin[-1], v[k]))
        nonlinear[label] = simulate(hs, v, dt=dt, params=params) - hs
        linearised[label] = np.array(h_lin) - hs
    return t, nonlinear, linearised


#: Largest RK4 substep the simulator takes by default [s].
MAX_SUBSTEP = 0.01
#: Most RK4 substeps one step may take (each is part of one CasADi graph): 10 s at the default substep.
MAX_SUBSTEPS = 1000


#: Level at which :func:`check_integrable` takes each tank's time constant [cm].
STIFF_LEVEL = 1.0


@functools.lru_cache(maxsize=64)
def check_integrable(params: QuadTankParams, substep: float) -> None:
    r"""Refuse a plant too fast for fixed RK4 substeps of ``substep`` seconds, naming the tank.

    A tank drains with the time constant
    :math:`T_i(h) = (A_i / a_i)\sqrt{2 h / g}` of Torricelli's law, shorter
    the emptier it is. When :math:`T_i` at :data:`STIFF_LEVEL` is under two
    substeps, RK4 would overshoot and the clip at zero would hide it (a
    level pinned at 0 cm, a wrong result), so the plant is refused instead.
    The book's plants are three orders of magnitude away from that.

    Parameters
    ----------
    params : QuadTankParams
        The plant.
    substep : float
        RK4 substep [s].

    Raises
    ------
    ValueError
        Naming ``params`` and the fastest tank.

    Examples
    --------
    >>> check_integrable(MINIMUM_PHASE, 0.01) is None
    True
    """
    areas = np.array([params.A1, params.A2, params.A3, params.A4])
    outlets = np.array([params.a1, params.a2, params.a3, params.a4])
    T = areas / outlets * np.sqrt(2.0 * STIFF_LEVEL / params.g)
    i = int(np.argmin(T))
    if T[i] < 2.0 * substep:
        raise ValueError(f"params: tank {i + 1} drains with a time constant of {T[i]:.3g} s at {STIFF_LEVEL:g} cm "
                         f"(A{i + 1} / a{i + 1} = {areas[i] / outlets[i]:.3g}), under two RK4 substeps of "
                         f"{substep:g} s: fixed-step integration would be wrong; use more substeps or another plant")


def substep_count(dt: float, count: int | None = None) -> int:
    """RK4 substeps over ``dt``: ``count`` checked, or enough to keep each at most :data:`MAX_SUBSTEP`.

    Parameters
    ----------
    dt : float
        Integration period [s].
    count : int, optional
        Substeps asked for; a positive integer.

    Returns
    -------
    int
        The number of substeps.

    Examples
    --------
    >>> substep_count(0.2), substep_count(0.2, 4)
    (20, 4)
    """
    n = max(1, int(np.ceil(positive(dt, "dt") / MAX_SUBSTEP - 1e-9))) if count is None else positive_int(count, "substeps")
    if n > MAX_SUBSTEPS:
        raise ValueError(f"dt: a step of {dt:g} s would take {n} RK4 substeps; at most {MAX_SUBSTEPS} "
                         f"(dt at most {MAX_SUBSTEPS * MAX_SUBSTEP:g} s, or fewer substeps)")
    return n


def step_function(params: QuadTankParams = MINIMUM_PHASE, dt: float = 0.05, substeps: int | None = None) -> ca.Function:
    """CasADi function ``(h, v) -> h_next`` over ``dt`` seconds with ``v`` held (ZOH).

    Classical Runge-Kutta 4 with ``substeps`` equal steps (by default enough
    to keep each at most :data:`MAX_SUBSTEP` = 0.01 s); after each
    substep the levels are clipped at zero, so a draining tank never goes
    negative. The result is an exact CasADi graph of :func:`derivatives`, so
    it can be differentiated, mapped (``.mapaccum``) or used inside an NMPC.

    Parameters
    ----------
    params : QuadTankParams
        The plant.
    dt : float
        Step length [s].
    substeps : int, optional
        RK4 substeps per step.

    Returns
    -------
    casadi.Function
        ``(h, v) -> h_next``.

    Examples
    --------
    >>> F = step_function(dt=0.2)
    >>> float(F(P_MINUS.h, P_MINUS.v)[0]) - 12.4 < 1e-3
    True
    """
    positive(dt, "dt")
    return _step_function(params, float(dt), substep_count(dt, substeps))


@functools.lru_cache(maxsize=32)
def _step_function(params: QuadTankParams, dt: float, substeps: int) -> ca.Function:
    h = ca.SX.sym("h", 4)
    v = ca.SX.sym("v", 2)
    return ca.Function("plant_step", [h, v], [rk4(h, v, dt, params, substeps)], ["h", "v"], ["h_next"])


def _casadi_pos(x):
    """``max(x, 0)`` that keeps NaN a NaN (``fmax(NaN, 0)`` is 0); the same values and derivatives elsewhere."""
    return x - ca.fmin(x, 0)


def _clip_at_zero(x):
    if _is_casadi(x):
        return _casadi_pos(x)
    if _is_torch(x):
        return x.clamp(min=0.0)
    return np.maximum(x, 0.0)


def _clip_at(x, top: float):
    if _is_casadi(x):
        return x - _casadi_pos(x - top)
    if _is_torch(x):
        return x.clamp(max=top)
    return np.minimum(x, top)


def rk4(h, v, dt: float, params: QuadTankParams = MINIMUM_PHASE, substeps: int | None = None):
    """One zero-order-hold step of ``dt`` seconds: RK4 substeps of :func:`derivatives`, clipped at zero.

    Works on whatever backend :func:`derivatives` accepts (numpy, CasADi,
    torch); :func:`step_function` is this map as a CasADi function. With a
    ``params.height``, every substep also clips the levels at the rim (the
    water spills over).
    """
    n = substep_count(dt, substeps)
    s = dt / n
    check_integrable(params, float(s))
    if not (_is_casadi(h) or _is_casadi(v) or _is_torch(h)):
        fast = _rk4_numpy(h, v, s, n, params)
        if np.all(np.isfinite(fast)):
            return fast
        # an overflow on the way: the checked steps below raise where derivatives() meets it
    x = h
    for _ in range(n):
        k1 = derivatives(x, v, params)
        k2 = derivatives(x + s / 2 * k1, v, params)
        k3 = derivatives(x + s / 2 * k2, v, params)
        k4 = derivatives(x + s * k3, v, params)
        x = _clip_at_zero(x + s / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        if params.height is not None:  # the tank spills over its rim
            x = _clip_at(x, params.height)
    return x


def _rk4_numpy(h, v, s: float, n: int, params: QuadTankParams) -> np.ndarray:
    """:func:`rk4`'s numpy steps on the four levels as separate arrays, the arguments checked once.

    The operations and their order are those of the checked steps, element by element, so the result
    is the same to the last bit; only the checks of every intermediate :func:`derivatives` call and
    the stacking between them are left out.
    """
    h, v = as_finite_array(h, "h", last=4), voltages(v)
    pos = lambda y: np.maximum(y, 0.0)  # noqa: E731
    us = tuple(np.moveaxis(v, -1, 0))
    x = tuple(np.moveaxis(h, -1, 0))
    half, sixth = s / 2, s / 6
    for _ in range(n):
        k1 = _balances(x, us, params, np.sqrt, pos)
        k2 = _balances([a + half * b for a, b in zip(x, k1)], us, params, np.sqrt, pos)
        k3 = _balances([a + half * b for a, b in zip(x, k2)], us, params, np.sqrt, pos)
        k4 = _balances([a + s * b for a, b in zip(x, k3)], us, params, np.sqrt, pos)
        x = [np.maximum(a + sixth * (b1 + 2 * b2 + 2 * b3 + b4), 0.0) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
        if params.height is not None:  # the tank spills over its rim
            x = [np.minimum(a, params.height) for a in x]
    return np.stack(np.broadcast_arrays(*x), axis=-1)


@functools.lru_cache(maxsize=8)
def _trajectory_function(params: QuadTankParams, dt: float, substeps: int, n: int) -> ca.Function:
    return _step_function(params, dt, substeps).mapaccum("plant_traj", n)


def simulate(h0, v, dt: float = 0.05, params: QuadTankParams = MINIMUM_PHASE, substeps: int | None = None) -> np.ndarray:
    """Simulate the plant under zero-order-hold inputs.

    Parameters
    ----------
    h0 : array_like, shape (4,)
        Initial levels [cm], non-negative.
    v : array_like, shape (N, 2)
        Voltages [V]; ``v[k]`` is held over ``[k dt, (k+1) dt)``.
    dt : float
        Sampling period [s].
    params : QuadTankParams
        The plant.
    substeps : int, optional
        RK4 substeps per sample (see :func:`step_function`). The default
        (0.01 s substeps) keeps the 5000 s excitation within 1e-7 cm of an
        adaptive reference with ``rtol=1e-10``.

    Returns
    -------
    numpy.ndarray, shape (N + 1, 4)
        Levels at ``t = 0, dt, ..., N dt`` [cm]; never negative.

    Examples
    --------
    >>> h = simulate(P_MINUS.h, np.tile(P_MINUS.v, (2000, 1)), dt=1.0)
    >>> h.shape, bool(np.allclose(h[-1], steady_state(P_MINUS.v), atol=1e-3))
    ((2001, 4), True)
    """
    h0 = as_finite_array(h0, "h0", last=4).reshape(4)
    if np.any(h0 < 0):
        raise ValueError("h0 must be non-negative")
    v = as_finite_array(v, "v", last=2)
    if v.ndim != 2:
        raise ValueError(f"v must have shape (N, 2), got {v.shape}")
    positive(dt, "dt")
    n = v.shape[0]
    out = np.empty((n + 1, 4))
    out[0] = h0
    if n:
        traj = _trajectory_function(params, float(dt), substep_count(dt, substeps), n)
        out[1:] = np.array(traj(h0, v.T)).T
    return out


def simulate_reference(h0, v, dt: float = 0.05, params: QuadTankParams = MINIMUM_PHASE, rtol: float = 1e-10,
                       atol: float = 1e-12, progress: bool | None = None) -> np.ndarray:
    """The same simulation as :func:`simulate` with scipy's adaptive DOP853: the reference to check it against.

    Each held input is integrated over its sample with :func:`scipy.integrate.solve_ivp`
    at tight tolerances. It is far slower than :func:`simulate` and
    exists to measure the fixed-step simulator's error.

    Parameters
    ----------
    h0 : array_like, shape (4,)
        Initial levels [cm].
    v : array_like, shape (n, 2)
        Voltages held over each sample [V].
    dt : float
        Sampling period [s].
    params : QuadTankParams
        The plant.
    rtol, atol : float
        Tolerances of the integrator.
    progress : bool, optional
        Progress bar (off in fast mode or with ``TQDM_DISABLE``).

    Returns
    -------
    numpy.ndarray, shape (n + 1, 4)
        Levels at every sample [cm].
    """
    from scipy.integrate import solve_ivp
    from tqdm.auto import tqdm

    from . import settings

    h0 = as_finite_array(h0, "h0", last=4).reshape(4)
    v = voltages(v)
    positive(dt, "dt")
    check_integrable(params, MAX_SUBSTEP)  # an explicit method on a plant that stiff would take forever
    show = not settings.progress_disabled() if progress is None else progress

    def rates(t, h, v1, v2):
        # the same balances as derivatives(), on Python floats: the inputs are checked once above, and the
        # integrator calls this some 14 times per sample, where the array path's checks cost ten times the arithmetic
        return np.array(_balances(h.tolist(), (v1, v2), params, math.sqrt, _float_pos))

    out = [h0]
    for v_k in tqdm(v.tolist(), desc="reference", disable=not show, mininterval=1.0):
        sol = solve_ivp(rates, (0.0, dt), out[-1], method="DOP853", rtol=rtol, atol=atol, args=tuple(v_k))
        out.append(sol.y[:, -1])
    return np.array(out)


def _float_pos(x: float) -> float:
    """``max(x, 0)`` on a Python float (a NaN stays NaN, unlike ``max``)."""
    return x if x > 0.0 or x != x else 0.0
