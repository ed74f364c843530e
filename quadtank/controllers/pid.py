r"""Decentralised PID baseline (DPID): two loops, v1 -> h1 and v2 -> h2 (or crossed).

Pairing
    For Table I the relative gain of the diagonal pairing is
    :math:`\lambda = \gamma_1\gamma_2/(\gamma_1 + \gamma_2 - 1) = 1.4`
    (:func:`quadtank.plant.relative_gain`), so v1 drives h1 and v2 drives h2.
    On the non-minimum-phase setting :math:`\lambda = -0.64`: a negative
    relative gain, so the diagonal loops fight each other. The crossed
    pairing (v2 -> h1 through tank 3, v1 -> h2 through tank 4) has relative
    gain :math:`1 - \lambda = 1.64` and is the one to use
    (``pairing="crossed"``, :func:`pairing_for`).

Tuning (IMC/SIMC from the linearisation)
    About the operating point the diagonal of the transfer matrix is first
    order, :math:`G_{ii}(s) = g_i / (1 + s T_i)` with :math:`T_i = -1/A_{ii}`
    and :math:`g_i = B_{ii} T_i`. For a closed-loop time constant
    :math:`\tau_c` the IMC rule gives a PI controller with
    :math:`K_{p,i} = T_i / (g_i \tau_c)` and, following Skogestad's SIMC,
    :math:`T_{I,i} = \min(T_i, 4 \tau_c)`. A crossed loop is second order,
    :math:`g / ((1 + s T_a)(1 + s T_b))` with :math:`T_a` the lower tank's
    and :math:`T_b` the upper tank's time constant; Skogestad's half rule
    makes it first order with time constant :math:`T_a + T_b / 2` and delay
    :math:`\theta = T_b / 2`, and SIMC gives
    :math:`K_p = T / (g (\tau_c + \theta))`,
    :math:`T_I = \min(T, 4 (\tau_c + \theta))`. :func:`imc_tuning` computes it;
    :data:`BOOK_TAU_C` is the book's choice (see the NMPC chapter for the
    sweep that fixed it on a tuning sequence different from the scenarios).

Implementation
    Velocity (incremental) form,
    :math:`u_k = u_{k-1} + K_p[(e_k - e_{k-1}) + \frac{\Delta t}{T_I} e_k]
    + \text{(filtered D)}`, with :math:`u_{k-1}` the input actually applied
    after the bounds and the slew limit. The integral therefore never winds
    up: a saturated loop stops integrating the moment its input is clipped.
    The same bounds and slew limit as the NMPC are applied.

:class:`DecentralizedPID` is a :class:`quadtank.core.roles.Controller` itself,
so :func:`quadtank.loop.simulator.run` drives it directly; its
:meth:`~DecentralizedPID.policy` is the same law as one CasADi function, so
the simulator fuses each of its samples like an NMPC's, and
:func:`tune_dpid` picks :math:`\tau_c` by simulating it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from quadtank import plant
from quadtank.core.casadi_tools import can_compile, compiler
from quadtank.core.roles import Decision, Policy
from quadtank.core.validate import as_finite_array, positive
from quadtank.data import references, setting

__all__ = ["PIDGains", "DecentralizedPID", "imc_tuning", "pairing_for", "book_gains", "BOOK_TAU_C",
           "BOOK_TAU_C_CROSSED", "TUNING_STEPS", "TUNING_STEPS_CROSSED", "PAIRINGS"]

#: The two pairings: which input each loop (h1's, h2's) drives.
PAIRINGS = {"diagonal": (0, 1), "crossed": (1, 0)}

#: The DPID's tuning sequence: steps unlike either scenario's, 800 s.
TUNING_STEPS = references.Steps(levels=((13.0, 14.0), (11.0, 12.0), (15.0, 15.0), (12.0, 13.5)), hold=200.0)

#: Closed-loop time constant of the book's DPID tuning [s] (the minimum-phase setting's).
BOOK_TAU_C = setting.MINIMUM_PHASE.dpid_tau_c
#: Closed-loop time constant of the book's crossed DPID on the non-minimum-phase setting [s].
BOOK_TAU_C_CROSSED = setting.NONMINIMUM_PHASE.dpid_tau_c
#: The crossed DPID's tuning sequence on the non-minimum-phase setting: steps unlike the scenarios', 2400 s.
TUNING_STEPS_CROSSED = references.Steps(levels=((13.0, 14.0), (11.0, 12.0), (15.0, 15.0), (12.0, 13.5)), hold=600.0)


@dataclass(frozen=True)
class PIDGains:
    """Gains of the two loops, h1's and h2's (h1 <- v1, h2 <- v2, or crossed: h1 <- v2, h2 <- v1)."""

    kp: tuple  # proportional gains of h1's and h2's loop [V/cm]
    ti: tuple  # integral times [s]
    td: tuple = (0.0, 0.0)  # derivative times [s]
    n_filter: float = 10.0  # derivative filter: the D term's time constant is td / n_filter [-]
    pairing: str = "diagonal"  # "diagonal" (h1 <- v1, h2 <- v2) or "crossed" (h1 <- v2, h2 <- v1)

    def __post_init__(self):
        kp = as_finite_array(self.kp, "kp")
        ti = as_finite_array(self.ti, "ti")
        td = as_finite_array(self.td, "td")
        for name, arr in (("kp", kp), ("ti", ti), ("td", td)):
            if arr.shape != (2,):
                raise ValueError(f"{name} must have two entries, got shape {arr.shape}")
        if np.any(kp <= 0) or np.any(ti <= 0) or np.any(td < 0):
            raise ValueError("kp and ti must be positive and td non-negative")
        positive(self.n_filter, "n_filter")
        if self.pairing not in PAIRINGS:
            raise ValueError(f"pairing must be one of {tuple(PAIRINGS)}, got {self.pairing!r}")


def book_gains(params: plant.QuadTankParams = plant.MINIMUM_PHASE) -> PIDGains:
    """The book's DPID for the setting ``params`` belongs to.

    The IMC tuning of the setting's time constant, pairing and operating
    point (:func:`quadtank.data.setting.of`), on its nominal plant: the diagonal
    tuning of :data:`BOOK_TAU_C` at P-, or the crossed one of
    :data:`BOOK_TAU_C_CROSSED` at P+.

    Parameters
    ----------
    params : QuadTankParams
        A plant (only its setting matters: the controller knows the data sheet).

    Returns
    -------
    PIDGains
        The gains.
    """
    s = setting.of(params)
    return imc_tuning(s.dpid_tau_c, s.point.h, s.point.v, s.params, s.dpid_pairing)


def pairing_for(params: plant.QuadTankParams = plant.MINIMUM_PHASE) -> str:
    """The pairing with a positive relative gain: diagonal on the minimum-phase setting, crossed otherwise.

    Parameters
    ----------
    params : QuadTankParams
        The plant.

    Returns
    -------
    str
        ``"diagonal"`` or ``"crossed"``.

    Examples
    --------
    >>> pairing_for(plant.MINIMUM_PHASE), pairing_for(plant.NONMINIMUM_PHASE)
    ('diagonal', 'crossed')
    """
    return "diagonal" if plant.relative_gain(params) > 0 else "crossed"


def imc_tuning(tau_c: float = BOOK_TAU_C, h0=plant.P_MINUS.h, v0=plant.P_MINUS.v,
               params: plant.QuadTankParams = plant.MINIMUM_PHASE, pairing: str = "diagonal") -> PIDGains:
    """IMC/SIMC PI gains for closed-loop time constant ``tau_c`` [s] from the linearisation at ``(h0, v0)``.

    Parameters
    ----------
    tau_c : float
        Closed-loop time constant [s].
    h0 : array_like, shape (4,)
        Operating levels [cm].
    v0 : array_like, shape (2,)
        Operating voltages [V].
    params : QuadTankParams
        The plant.
    pairing : {"diagonal", "crossed"}
        Which input each loop drives (see :func:`pairing_for`).

    Returns
    -------
    PIDGains
        Proportional gains and integral times of the two loops.

    Examples
    --------
    >>> g = imc_tuning(20.0)
    >>> [round(k, 2) for k in g.kp], [round(t, 1) for t in g.ti]
    ([0.6, 0.8], [62.7, 80.0])
    """
    tau_c = positive(tau_c, "tau_c")
    if pairing not in PAIRINGS:
        raise ValueError(f"pairing must be one of {tuple(PAIRINGS)}, got {pairing!r}")
    lin = plant.linearize(h0, v0, params)
    Tall = -1.0 / np.diag(lin.A)
    T = Tall[:2]
    if pairing == "diagonal":
        g = np.array([lin.B[0, 0], lin.B[1, 1]]) * T
        kp = T / (g * tau_c)
        ti = np.minimum(T, 4 * tau_c)
    else:  # h1 <- v2 through tank 3, h2 <- v1 through tank 4: second order, by the half rule
        upper = Tall[[2, 3]]
        g = np.array([lin.B[2, 1] * lin.A[0, 2], lin.B[3, 0] * lin.A[1, 3]]) * T * upper
        lag, theta = T + upper / 2, upper / 2
        kp = lag / (g * (tau_c + theta))
        ti = np.minimum(lag, 4 * (tau_c + theta))
    return PIDGains(kp=tuple(float(k) for k in kp), ti=tuple(float(t) for t in ti), pairing=pairing)


class DecentralizedPID:
    """Two velocity-form PID loops with bounds and a slew limit.

    It is a :class:`quadtank.core.roles.Controller`: :meth:`control` is the
    closed loop's step verb, :meth:`step` the bare control law.

    Parameters
    ----------
    gains : PIDGains, optional
        Gains of the two loops (:func:`imc_tuning` by default).
    dt : float
        Sampling period [s].
    u_low, u_high, du_max : float
        Input bounds [V] and slew limit per sample [V], as the NMPC's.
    jit : bool, optional
        Compile its fused loop (``True``: a C compiler is required), run it
        on CasADi's virtual machine (``False``), or compile it when a
        compiler is found (``None``, the default).

    Examples
    --------
    >>> pid = DecentralizedPID(imc_tuning(), dt=0.2)
    >>> pid.reset([12.4, 12.7, 1.8, 1.4], [3.0, 3.0])
    >>> u = pid.step([12.4, 12.7, 1.8, 1.4], [3.0, 3.0], [13.0, 12.7])
    >>> bool(u[0] > 3.0), float(u[1])
    (True, 3.0)
    """

    name = "dpid"
    preview = 0  # reference samples ahead it needs [-]

    def __init__(self, gains: PIDGains | None = None, dt: float = 0.2, u_low: float = 0.0, u_high: float = 6.0,
                 du_max: float = 0.5, jit: bool | None = None):
        self.gains = imc_tuning() if gains is None else gains
        if jit is not None and not isinstance(jit, bool):
            raise ValueError(f"jit must be True, False or None (compile when a C compiler is found), got {jit!r}")
        self.jit = jit
        self.dt = positive(dt, "dt")
        if not (np.isfinite(u_low) and np.isfinite(u_high) and u_low < u_high):
            raise ValueError(f"u_low and u_high must be finite with u_low < u_high, got {u_low!r}, {u_high!r}")
        self.u_low, self.u_high = float(u_low), float(u_high)
        self.du_max = positive(du_max, "du_max")
        self.reset()

    def reset(self, h=None, u=None):
        """Forget the past errors (the next step has no proportional kick from a stale error).

        Parameters
        ----------
        h : array_like, optional
            Initial levels [cm] (unused).
        u : array_like, optional
            Input applied before the start [V] (unused).
        """
        self._e_prev = None
        self._d = np.zeros(2)
        self._y_prev = None

    def control(self, h_est, u_prev, r_window) -> Decision:
        """The closed loop's step: :meth:`step` towards the current set-point ``r_window[0]``, timed.

        Parameters
        ----------
        h_est : array_like, shape (4,)
            Level estimate [cm].
        u_prev : array_like, shape (2,)
            Input applied over the last sample [V].
        r_window : array_like, shape (1, 2)
            The current reference [cm].

        Returns
        -------
        Decision
            The input.
        """
        start = time.perf_counter()
        u = self.step(h_est, u_prev, r_window[0])
        return Decision(u, True, "ok", time.perf_counter() - start, 0)

    #: Status of each code of :meth:`policy`.
    STATUS = ("ok", "non-finite estimate, input or set-point")

    def policy(self, width: int) -> Policy | None:
        """:meth:`step` as one CasADi function, for the simulator's fused loop.

        The same arithmetic in the same order as :meth:`step`; its memory is
        the last error, the last measured levels, the derivative term and
        whether a step was taken, ``[e (2), y (2), d (2), started (1)]``. A
        non-finite estimate, input or set-point holds the last input and
        keeps the memory, as :meth:`step` refusing it does on the general
        path. Compiled, with the estimator and the plant, where a C compiler
        is found.

        Parameters
        ----------
        width : int
            Entries per reference sample (the set-points of h1 and h2 first).

        Returns
        -------
        quadtank.core.roles.Policy or None
            None when a reference sample has fewer than two entries.
        """
        if width < 2:
            return None
        a = ca.SX.sym("a", 6 + width + 7)
        h, u_prev, r, memory = a[:4], a[4:6], a[6:8], a[6 + width:]
        e_last, y_last, d, started = memory[:2], memory[2:4], memory[4:6], memory[6]
        y = h[:2]
        e = r - y
        e_last = ca.if_else(started, e_last, e)
        y_last = ca.if_else(started, y_last, y)
        u, d_new = self._law(e, e_last, y, y_last, d, u_prev, ca.fmin, ca.fmax)
        finite = ca.mmin(ca.fabs(ca.vertcat(h, u_prev, r)) < ca.inf)
        held = ca.vertcat(u_prev, 1, memory)
        taken = ca.vertcat(u, 0, e, y, d_new, 1)
        function = ca.Function("dpid_policy", [a], [ca.if_else(finite, taken, held)])
        started = self._e_prev is not None
        start = np.concatenate([self._e_prev if started else np.zeros(2), self._y_prev if started else np.zeros(2),
                                self._d, [float(started)]])
        if self.jit:
            compiler()  # asked for outright: no compiler is an error, named now
        return Policy(function, start, self.STATUS, self._finish, can_compile() if self.jit is None else self.jit)

    def _finish(self, memory):
        memory = np.asarray(memory, dtype=float).ravel()
        if memory[6]:
            self._e_prev, self._y_prev = memory[:2].copy(), memory[2:4].copy()
        self._d = memory[4:6].copy()

    def step(self, h, u_prev, r) -> np.ndarray:
        """Next input of the two loops.

        Parameters
        ----------
        h : array_like, shape (4,)
            Level estimate [cm].
        u_prev : array_like, shape (2,)
            Input applied over the last sample [V].
        r : array_like, shape (2,)
            Set-points of h1 and h2 [cm].

        Returns
        -------
        numpy.ndarray, shape (2,)
            The input, within the bounds and the slew limit [V].
        """
        h = as_finite_array(h, "h", last=4).reshape(4)
        u_prev = as_finite_array(u_prev, "u_prev", last=2).reshape(2)
        r = as_finite_array(r, "r").reshape(-1)[:2]
        y = h[:2]
        e = r - y
        if self._e_prev is None:
            self._e_prev = e
            self._y_prev = y
        u, self._d = self._law(e, self._e_prev, y, self._y_prev, self._d, u_prev, np.fmin, np.fmax)
        self._e_prev = e
        self._y_prev = y
        return u

    def _law(self, e, e_last, y, y_last, d, u_prev, fmin, fmax):
        """The velocity-form law, on numpy arrays (:meth:`step`) or CasADi symbols (:meth:`policy`).

        Returns the input, within the bounds and the slew limit, and the new derivative term.
        """
        kp, ti, td = (np.asarray(x, dtype=float) for x in (self.gains.kp, self.gains.ti, self.gains.td))
        du = kp * ((e - e_last) + self.dt / ti * e)  # loop i's change, h_i's loop
        if np.any(td > 0):
            # derivative on the measurement, first-order filtered: D = -kp td s / (1 + s td / N) y
            tf = td / self.gains.n_filter
            d_new = (tf * d - kp * td * (y - y_last)) / (tf + self.dt)
            du = du + (d_new - d)
            d = d_new
        du = du[list(PAIRINGS[self.gains.pairing])]  # input j takes the change of the loop that drives it
        du = fmin(fmax(du, -self.du_max), self.du_max)
        return fmin(fmax(u_prev + du, self.u_low), self.u_high), d
