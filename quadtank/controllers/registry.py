"""The book's controllers by name: one registry, the closed-loop adapters and :func:`make_controller`.

:data:`REGISTRY` gives every name of :data:`quadtank.core.names.NAMES` (the
one list of model and controller names) its builder. Each :class:`Entry`
carries the labels and the line style every table and figure uses, whether
it needs an identified model, and the builder that turns models into a
controller. The command line, :mod:`quadtank.studies.batch`, the plots
and the chapters all read it.

:class:`NMPCController` adapts :class:`quadtank.nmpc.NMPC` to the
:class:`quadtank.core.roles.Controller` protocol that
:func:`quadtank.loop.simulator.run` drives; :class:`quadtank.controllers.pid.DecentralizedPID`
implements it itself. A student's own controller needs only that
protocol's members, no adapter.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from quadtank import nmpc
from quadtank.controllers import pid
from quadtank.core.names import CONTROLLER_NAMES, MODEL_NAMES, NAMES, Name, label, short_label, style
from quadtank.core.roles import Decision, Policy

__all__ = ["Entry", "REGISTRY", "MODEL_NAMES", "CONTROLLER_NAMES", "NMPCController",
           "make_controller", "label", "short_label", "style"]


class NMPCController:
    r"""An :class:`~quadtank.nmpc.NMPC` as a closed-loop controller.

    An offset-free NMPC (``offset_free=True`` in its settings) carries a
    disturbance observer (:class:`quadtank.nmpc.DisturbanceObserver`, which
    holds its state) on its own model: with :math:`G` the model's
    one-step map in level coordinates,

    .. math::

        \hat d_k = \hat d_{k-1} + L\,\bigl(\hat h_k - G(\hat h_{k-1}, u_{k-1}) - \hat d_{k-1}\bigr),

    an integrating disturbance estimated from the one-step prediction error,
    with ``L = disturbance_gain``. At a steady state the error vanishes, so
    the prediction :math:`G(\hat h, u) + \hat d` from the estimate stays
    where the plant is, and the only rest point of the loop is on the
    set-point whenever it is reachable.

    Parameters
    ----------
    mpc : NMPC
        The optimal-control problem.
    name : str, optional
        Name in results; the model's by default.
    """

    def __init__(self, mpc: nmpc.NMPC, name: str | None = None):
        self.mpc = mpc
        self.name = name or mpc.model.name
        self.dt = mpc.dt
        self.preview = mpc.config.horizon
        self.du_max = mpc.config.du_max
        self.observer = nmpc.DisturbanceObserver(mpc)  # used by an offset-free NMPC only

    @property
    def disturbance(self) -> np.ndarray:
        """The observer's disturbance estimate [cm per sample] (zeros unless the NMPC is offset-free)."""
        return self.observer.estimate

    @property
    def formulation(self) -> str:
        """``"offset_free"`` or ``"paper"``: the NMPC's formulation, recorded with every run."""
        return "offset_free" if self.mpc.config.offset_free else "paper"

    def reset(self, h, u):
        """Start a new run from input ``u`` (the NMPC's warm start).

        Parameters
        ----------
        h : numpy.ndarray, shape (4,)
            Initial levels [cm] (unused).
        u : numpy.ndarray, shape (2,)
            Input applied before the start [V].
        """
        self.mpc.reset(u)
        self.observer.reset()

    def control(self, h_est, u_prev, r_window) -> Decision:
        """One NMPC solve; the reference window's first row is the current sample's.

        Parameters
        ----------
        h_est : numpy.ndarray, shape (4,)
            Level estimate [cm].
        u_prev : numpy.ndarray, shape (2,)
            Input applied over the last sample [V].
        r_window : numpy.ndarray, shape (N_p + 1, 2)
            References :math:`r_k .. r_{k+N_p}` [cm].

        Returns
        -------
        Decision
            The input, or the counted fallback.
        """
        ahead = r_window[1:] if self.mpc.config.preview else np.repeat(np.asarray(r_window)[:1], self.preview, axis=0)
        if not self.mpc.config.offset_free:
            sol = self.mpc.solve(h_est, u_prev, ahead)
        else:
            h_est = np.asarray(h_est, dtype=float)
            sol = self.mpc.solve(h_est, u_prev, ahead, self.observer.update(h_est, u_prev))
        return Decision(sol.u, sol.success, sol.status, sol.solve_time, sol.iterations)

    def policy(self, width: int) -> Policy | None:
        """The fused real-time iteration as a :class:`~quadtank.core.roles.Policy`, for a fused closed loop.

        Parameters
        ----------
        width : int
            Columns of the reference window (2, or 4 with h3 and h4).

        Returns
        -------
        Policy or None
            ``None`` when the NMPC runs ``sqpmethod`` (converged mode, the
            exact Hessian or ``rti="sqpmethod"``), or when ``width`` lacks a
            tracked tank.
        """
        fused = self.mpc.fused_function()
        tracked = self.mpc.config.tracked
        if fused is None or max(tracked) >= width:
            return None
        Np, Nc = self.preview, self.mpc.config.control_horizon
        c = self.mpc.config
        n_window = (Np + 1) * width
        # memory: the plan, and offset-free also the last estimate, the disturbance and a started flag
        n_memory = 2 * Nc + (nmpc.DisturbanceObserver.MEMORY if c.offset_free else 0)
        a = ca.MX.sym("a", 6 + n_window + n_memory)
        window, memory = a[6:6 + n_window], a[6 + n_window:]
        # the NMPC's r is (n_tracked, N_p) column-major: r_{k+1} .. r_{k+N_p}, tracked tanks only
        rows = range(1, Np + 1) if c.preview else [0] * Np  # without preview the current set-point is held
        r = ca.vertcat(*[window[i * width + j] for i in rows for j in tracked])
        previous = memory[:2 * Nc]
        if c.offset_free:
            x = a[:4]
            h_prev, d, started = memory[2 * Nc:2 * Nc + 4], memory[2 * Nc + 4:2 * Nc + 8], memory[-1]
            d = ca.if_else(started, self.mpc.observer_function()(h_prev, a[4:6], d, x), d)
            out = fused(ca.vertcat(a[:6], r, d, previous))
            rest = ca.vertcat(x, d, 1)
        else:
            out = fused(ca.vertcat(a[:6], r, previous))
            rest = ca.MX(0, 1)
        plan = out[:2 * Nc]
        function = ca.Function(f"{self.name}_policy", [a], [ca.vertcat(plan[:2], out[2 * Nc], plan, rest)])
        start = self.mpc.plan
        if start is None:  # no plan to warm-start from before reset(h, u)
            return None
        if c.offset_free:
            start = np.concatenate([start.ravel(), self.observer.memory()])
        return Policy(function, start.ravel(), nmpc.STATUS, self._finish, self.mpc.compiles)

    def _finish(self, memory):
        memory = np.asarray(memory, dtype=float).ravel()
        n = 2 * self.mpc.config.control_horizon
        self.mpc.plan = memory[:n].reshape(-1, 2)
        if self.mpc.config.offset_free:
            self.observer.restore(memory[n:])


def _build_nmpc(name: str, models: dict | None, config: nmpc.NMPCConfig, dt: float, gains):
    if not models or name not in models:
        raise ValueError(f"models must hold a {name!r} model for that controller")
    model = models[name]
    if not np.isclose(model.dt, dt):
        raise ValueError(f"models[{name!r}].dt ({model.dt}) must equal the sampling period ({dt})")
    return NMPCController(nmpc.NMPC(model, config), name)


def _build_dpid(name: str, models: dict | None, config: nmpc.NMPCConfig, dt: float, gains):
    ctrl = pid.DecentralizedPID(gains or pid.imc_tuning(), dt, config.u_low, config.u_high, config.du_max, config.jit)
    ctrl.name = name
    return ctrl


@dataclass(frozen=True)
class Entry(Name):
    """One model or controller name of the book (:class:`quadtank.core.names.Name`), with its builder."""

    build: object = None  # builder (name, models, config, dt, gains) -> controller


#: Every model and controller name, in the order the book lists them, with its builder.
REGISTRY = {name: Entry(**asdict(n), build=_build_nmpc if n.needs_model else _build_dpid) for name, n in NAMES.items()}


def make_controller(name: str, models: dict | None = None, config: nmpc.NMPCConfig = nmpc.NMPCConfig(),
                    dt: float = 0.2, gains: pid.PIDGains | None = None):
    """A controller of :data:`REGISTRY` by name.

    Parameters
    ----------
    name : str
        A name of :data:`CONTROLLER_NAMES`.
    models : dict, optional
        Models by name (see :func:`quadtank.studies.book_models.control_models`); every
        NMPC needs its own, ``"dpid"`` none.
    config : NMPCConfig
        NMPC settings; the DPID takes its bounds and slew limit from it.
    dt : float
        Sampling period [s]; a model's must match.
    gains : PIDGains, optional
        DPID gains (the IMC tuning of :data:`quadtank.controllers.pid.BOOK_TAU_C` by default).

    Returns
    -------
    NMPCController or DecentralizedPID
        The controller.
    """
    if name not in REGISTRY:
        raise ValueError(f"controller must be one of {CONTROLLER_NAMES}, got {name!r}")
    return REGISTRY[name].build(name, models, config, dt, gains)
