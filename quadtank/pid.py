r"""Decentralised PID baseline (DPID): two loops, v1 -> h1 and v2 -> h2.

Pairing
    For Table I the relative gain of the diagonal pairing is
    :math:`\lambda = \gamma_1\gamma_2/(\gamma_1 + \gamma_2 - 1) = 1.4`
    (:func:`quadtank.plant.relative_gain`), so v1 drives h1 and v2 drives h2.

Tuning (IMC/SIMC from the linearisation)
    About the operating point the diagonal of the transfer matrix is first
    order, :math:`G_{ii}(s) = g_i / (1 + s T_i)` with :math:`T_i = -1/A_{ii}`
    and :math:`g_i = B_{ii} T_i`. For a closed-loop time constant
    :math:`\tau_c` the IMC rule gives a PI controller with
    :math:`K_{p,i} = T_i / (g_i \tau_c)` and, following Skogestad's SIMC,
    :math:`T_{I,i} = \min(T_i, 4 \tau_c)`. :func:`imc_tuning` computes it;
    :data:`BOOK_TAU_C` is the book's choice (see the NMPC chapter for the
    sweep that fixed it on a tuning sequence different from the scenarios).

Implementation
    Velocity (incremental) form,
    :math:`u_k = u_{k-1} + K_p[(e_k - e_{k-1}) + \frac{\Delta t}{T_I} e_k]
    + \text{(filtered D)}`, with :math:`u_{k-1}` the input actually applied
    after the bounds and the slew limit. The integral therefore never winds
    up: a saturated loop stops integrating the moment its input is clipped.
    The same bounds and slew limit as the NMPC are applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import plant
from ._checks import as_finite_array, positive

__all__ = ["PIDGains", "DecentralizedPID", "imc_tuning", "BOOK_TAU_C"]

#: Closed-loop time constant of the book's DPID tuning [s].
BOOK_TAU_C = 0.5


@dataclass(frozen=True)
class PIDGains:
    """Gains of the two loops (h1 <- v1, h2 <- v2)."""

    kp: tuple  # proportional gains [V/cm]
    ti: tuple  # integral times [s]
    td: tuple = (0.0, 0.0)  # derivative times [s]
    n_filter: float = 10.0  # derivative filter: the D term's time constant is td / n_filter [-]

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


def imc_tuning(tau_c: float = BOOK_TAU_C, h0=plant.P_MINUS.h, v0=plant.P_MINUS.v,
               params: plant.QuadTankParams = plant.MINIMUM_PHASE) -> PIDGains:
    """IMC/SIMC PI gains for closed-loop time constant ``tau_c`` [s] from the linearisation at ``(h0, v0)``.

    Examples
    --------
    >>> g = imc_tuning(20.0)
    >>> [round(k, 2) for k in g.kp], [round(t, 1) for t in g.ti]
    ([0.6, 0.8], [62.7, 80.0])
    """
    tau_c = positive(tau_c, "tau_c")
    lin = plant.linearize(h0, v0, params)
    T = -1.0 / np.diag(lin.A)[:2]
    g = np.array([lin.B[0, 0], lin.B[1, 1]]) * T
    kp = T / (g * tau_c)
    ti = np.minimum(T, 4 * tau_c)
    return PIDGains(kp=tuple(float(k) for k in kp), ti=tuple(float(t) for t in ti))


class DecentralizedPID:
    """Two velocity-form PID loops with bounds and a slew limit.

    Parameters
    ----------
    gains : PIDGains
    dt : float
        Sampling period [s].
    u_low, u_high, du_max : float
        Input bounds [V] and slew limit per sample [V], as the NMPC's.

    Examples
    --------
    >>> pid = DecentralizedPID(imc_tuning(), dt=0.2)
    >>> pid.reset([12.4, 12.7, 1.8, 1.4], [3.0, 3.0])
    >>> u = pid.step([12.4, 12.7, 1.8, 1.4], [3.0, 3.0], [13.0, 12.7])
    >>> bool(u[0] > 3.0), float(u[1])
    (True, 3.0)
    """

    name = "dpid"

    def __init__(self, gains: PIDGains | None = None, dt: float = 0.2, u_low: float = 0.0, u_high: float = 6.0,
                 du_max: float = 0.5):
        self.gains = imc_tuning() if gains is None else gains
        self.dt = positive(dt, "dt")
        if not (np.isfinite(u_low) and np.isfinite(u_high) and u_low < u_high):
            raise ValueError(f"u_low and u_high must be finite with u_low < u_high, got {u_low!r}, {u_high!r}")
        self.u_low, self.u_high = float(u_low), float(u_high)
        self.du_max = positive(du_max, "du_max")
        self.reset()

    def reset(self, h=None, r=None):
        """Forget the past errors (the next step has no proportional kick from a stale error)."""
        self._e_prev = None
        self._d = np.zeros(2)
        self._y_prev = None

    def step(self, h, u_prev, r) -> np.ndarray:
        """Next input from the level estimate ``h`` (4,), the last input ``u_prev`` (2,) and the set-point ``r`` (2,)."""
        h = as_finite_array(h, "h", last=4).reshape(4)
        u_prev = as_finite_array(u_prev, "u_prev", last=2).reshape(2)
        r = as_finite_array(r, "r").reshape(-1)[:2]
        y = h[:2]
        e = r - y
        if self._e_prev is None:
            self._e_prev = e
            self._y_prev = y
        kp, ti, td = (np.asarray(x, dtype=float) for x in (self.gains.kp, self.gains.ti, self.gains.td))
        du = kp * ((e - self._e_prev) + self.dt / ti * e)
        if np.any(td > 0):
            # derivative on the measurement, first-order filtered: D = -kp td s / (1 + s td / N) y
            tf = td / self.gains.n_filter
            d_new = (tf * self._d - kp * td * (y - self._y_prev)) / (tf + self.dt)
            du = du + (d_new - self._d)
            self._d = d_new
        self._e_prev = e
        self._y_prev = y
        du = np.clip(du, -self.du_max, self.du_max)
        return np.clip(u_prev + du, self.u_low, self.u_high)
