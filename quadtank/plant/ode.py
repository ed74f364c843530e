"""The plant's parameters and its ODE (Section III-A, Table I), written once for numpy, CasADi and torch."""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from quadtank.core.validate import VOLTAGE_MAX, as_finite_array, levels, positive, voltages

__all__ = [
    "QuadTankParams", "MINIMUM_PHASE", "NONMINIMUM_PHASE", "RIG_HEIGHT", "OperatingPoint", "P_MINUS", "P_PLUS",
    "derivatives",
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
        return jacobians(self)(np.ones(4), np.zeros(2))[1]


#: Table I of the paper: Johansson's minimum-phase setting P-.
MINIMUM_PHASE = QuadTankParams()

#: Johansson's non-minimum-phase setting P+ (Johansson 2000, Table II).
NONMINIMUM_PHASE = QuadTankParams(k1=3.14, k2=3.29, gamma1=0.43, gamma2=0.34)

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

#: Level below which the outflow is taken linear in the level [cm] (see :func:`balances`).
LEVEL_FLOOR = 1e-4


def balances(h, v, p: QuadTankParams, sqrt, pos):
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


def is_casadi(x) -> bool:
    return isinstance(x, (ca.SX, ca.MX, ca.DM))


def is_torch(x) -> bool:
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

    On numpy arrays the levels must lie in ``[-ESTIMATE_SLACK, LEVEL_MAX]``
    cm (a level estimate may dip below an empty tank by its noise) and the
    voltages in ``[0, VOLTAGE_MAX]`` V (``ValueError`` otherwise; booleans
    are refused); the torch path checks the voltages too. Levels below 0
    count as empty tanks (no outflow). A NaN level or voltage gives NaN
    rates in the symbolic backends: it never turns into a number.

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
    if not isinstance(params, QuadTankParams):
        raise ValueError(f"params must be a quadtank.plant.QuadTankParams, got {type(params).__name__}")
    if is_casadi(h) or is_casadi(v):
        h = h if is_casadi(h) else ca.DM(as_finite_array(h, "h", last=4).reshape(-1, 1))
        v = v if is_casadi(v) else ca.DM(as_finite_array(v, "v", last=2).reshape(-1, 1))
        if h.shape != (4, 1) or v.shape != (2, 1):
            raise ValueError(f"h must be 4x1 and v 2x1, got {h.shape} and {v.shape}")
        rates = balances([h[i] for i in range(4)], [v[i] for i in range(2)], params, ca.sqrt, casadi_pos)
        return ca.vertcat(*rates)
    if is_torch(h):
        import torch

        v = torch.as_tensor(v, dtype=h.dtype, device=h.device)
        if h.shape[-1] != 4 or v.shape[-1] != 2:
            raise ValueError(f"h must be (..., 4) and v (..., 2), got {tuple(h.shape)} and {tuple(v.shape)}")
        if bool(torch.any(v < 0)) or bool(torch.any(v > VOLTAGE_MAX)):  # the numpy path's domain (NaN passes on)
            raise ValueError(f"v: pump voltages lie in [0, {VOLTAGE_MAX:g}] V")
        rates = balances(h.unbind(-1), v.unbind(-1), params, torch.sqrt, lambda x: torch.clamp(x, min=0.0))
        return torch.stack(torch.broadcast_tensors(*rates), dim=-1)
    h = levels(h, estimate=True)
    v = voltages(v)
    try:
        np.broadcast_shapes(h.shape[:-1], v.shape[:-1])
    except ValueError:
        raise ValueError(f"h and v must broadcast: levels of shape {h.shape} and voltages of shape {v.shape}") from None
    rates = balances(np.moveaxis(h, -1, 0), np.moveaxis(v, -1, 0), params, np.sqrt, lambda x: np.maximum(x, 0.0))
    return np.stack(np.broadcast_arrays(*rates), axis=-1)


@functools.lru_cache(maxsize=32)
def jacobians(params: QuadTankParams) -> ca.Function:
    """CasADi function ``(h, v) -> (df/dh, df/dv)`` from the single ODE."""
    h = ca.SX.sym("h", 4)
    v = ca.SX.sym("v", 2)
    f = derivatives(h, v, params)
    return NumpyFunction(ca.Function("plant_jacobians", [h, v], [ca.jacobian(f, h), ca.jacobian(f, v)]))


class NumpyFunction:
    """Wrap a CasADi function so that it returns numpy arrays."""

    def __init__(self, fun: ca.Function):
        self.fun = fun

    def __call__(self, *args):
        out = self.fun(*args)
        if isinstance(out, (list, tuple)):
            return tuple(np.array(o) for o in out)
        return np.array(out)


def casadi_pos(x):
    """``max(x, 0)`` that keeps NaN a NaN (``fmax(NaN, 0)`` is 0); the same values and derivatives elsewhere."""
    return x - ca.fmin(x, 0)
