"""Integrators of the plant: the checked sub-step, RK4 in numpy and CasADi, and the reference solver."""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from quadtank.core.validate import levels, positive, positive_int, voltages
from quadtank.plant.ode import MINIMUM_PHASE, balances, casadi_pos, derivatives, is_casadi, is_torch

if TYPE_CHECKING:
    from quadtank.plant.ode import QuadTankParams

__all__ = [
    "MAX_SUBSTEP", "MAX_SUBSTEPS", "STIFF_LEVEL", "check_integrable", "substep_count", "step_function", "rk4",
    "simulate", "simulate_reference",
]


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
    >>> from quadtank.plant import P_MINUS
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


def _clip_at_zero(x):
    if is_casadi(x):
        return casadi_pos(x)
    if is_torch(x):
        return x.clamp(min=0.0)
    return np.maximum(x, 0.0)


def _clip_at(x, top: float):
    if is_casadi(x):
        return x - casadi_pos(x - top)
    if is_torch(x):
        return x.clamp(max=top)
    return np.minimum(x, top)


def rk4(h, v, dt: float, params: QuadTankParams = MINIMUM_PHASE, substeps: int | None = None):
    """One zero-order-hold step of ``dt`` seconds: RK4 substeps of :func:`derivatives`, clipped at zero.

    Works on whatever backend :func:`derivatives` accepts (numpy, CasADi,
    torch); :func:`step_function` is this map as a CasADi function. With a
    ``params.height``, every substep also clips the levels at the rim (the
    water spills over).

    Parameters
    ----------
    h : array_like or casadi.SX or casadi.MX or torch.Tensor, shape (4,) or (n, 4)
        Levels at the start of the step [cm].
    v : array_like or casadi.SX or casadi.MX or torch.Tensor, shape (2,) or (n, 2)
        Pump voltages held over the step [V].
    dt : float
        Step length [s].
    params : QuadTankParams
        The plant.
    substeps : int, optional
        RK4 substeps (by default :func:`substep_count` of ``dt``).

    Returns
    -------
    same type as ``h``
        The levels after the step [cm].
    """
    n = substep_count(dt, substeps)
    s = dt / n
    check_integrable(params, float(s))
    if not (is_casadi(h) or is_casadi(v) or is_torch(h)):
        fast = _rk4_numpy(h, v, s, n, params)
        if np.all(np.isfinite(fast)):
            return fast
        # an overflow on the way: the checked steps below raise where derivatives() meets it
    x = h
    # a stage below an empty tank is one: the rates see the levels only through max(h, 0)
    f = (lambda y: derivatives(y, v, params)) if is_casadi(h) or is_casadi(v) or is_torch(h) else \
        (lambda y: derivatives(np.maximum(y, 0.0), v, params))
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + s / 2 * k1)
        k3 = f(x + s / 2 * k2)
        k4 = f(x + s * k3)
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
    h, v = levels(h, estimate=True), voltages(v)
    pos = lambda y: np.maximum(y, 0.0)  # noqa: E731
    us = tuple(np.moveaxis(v, -1, 0))
    x = tuple(np.moveaxis(h, -1, 0))
    half, sixth = s / 2, s / 6
    for _ in range(n):
        k1 = balances(x, us, params, np.sqrt, pos)
        k2 = balances([a + half * b for a, b in zip(x, k1)], us, params, np.sqrt, pos)
        k3 = balances([a + half * b for a, b in zip(x, k2)], us, params, np.sqrt, pos)
        k4 = balances([a + s * b for a, b in zip(x, k3)], us, params, np.sqrt, pos)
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
    >>> from quadtank.plant import P_MINUS, steady_state
    >>> h = simulate(P_MINUS.h, np.tile(P_MINUS.v, (2000, 1)), dt=1.0)
    >>> h.shape, bool(np.allclose(h[-1], steady_state(P_MINUS.v), atol=1e-3))
    ((2001, 4), True)
    """
    h0 = levels(h0, "h0").reshape(4)
    v = voltages(v)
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

    from quadtank.core import scales

    h0 = levels(h0, "h0").reshape(4)
    v = voltages(v)
    positive(dt, "dt")
    check_integrable(params, MAX_SUBSTEP)  # an explicit method on a plant that stiff would take forever
    show = not scales.progress_disabled() if progress is None else progress

    def rates(t, h, v1, v2):
        # the same balances as derivatives(), on Python floats: the inputs are checked once above, and the
        # integrator calls this some 14 times per sample, where the array path's checks cost ten times the arithmetic
        return np.array(balances(h.tolist(), (v1, v2), params, math.sqrt, _float_pos))

    out = [h0]
    for v_k in tqdm(v.tolist(), desc="reference", disable=not show, mininterval=1.0):
        sol = solve_ivp(rates, (0.0, dt), out[-1], method="DOP853", rtol=rtol, atol=atol, args=tuple(v_k))
        out.append(sol.y[:, -1])
    return np.array(out)


def _float_pos(x: float) -> float:
    """``max(x, 0)`` on a Python float (a NaN stays NaN, unlike ``max``)."""
    return x if x > 0.0 or x != x else 0.0
