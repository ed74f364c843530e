r"""Nonlinear MPC on any model of :mod:`quadtank.models` (Sections II-A, IV-C, Table IV).

At every sample the controller solves

.. math::

    \min_{u_0, \dots, u_{N_c - 1}} \sum_{i=0}^{N_p - 1}
        \|\hat h_{k+i+1} - r_{k+i+1}\|_Q^2 + \|u_i\|_R^2 + \|\Delta u_i\|_{R_d}^2

subject to :math:`z_{i+1} = F(z_i, u_i)`, :math:`z_0 = \mathrm{lift}(\hat h_k)`,
:math:`\hat h_i = \mathrm{output}(z_i)`, :math:`u_{\min} \le u_i \le u_{\max}` and
:math:`|u_i - u_{i-1}| \le \Delta u_{\max}` with :math:`u_{-1}` the input
applied last. Move blocking holds the last free move to the end of the
horizon: :math:`u_i = u_{N_c - 1}` for :math:`i \ge N_c`, so
:math:`\Delta u_i = 0` there and the effort term counts the held move once
per step.

The states are eliminated (single shooting): the decision vector is the
:math:`2 N_c` free moves, the model's CasADi step is rolled over the horizon
with ``mapaccum``, and the problem goes to CasADi's ``sqpmethod`` with
qpOASES. The first slew constraint involves only known data, so it is
folded into the bounds of :math:`u_0`; the others are linear constraints.

The cost is a sum of squares, :math:`J = \|e(u)\|^2`, and the SQP takes the
Gauss-Newton Hessian :math:`2 J_e^\top J_e` by default: positive
semidefinite, so every QP is convex, and cheap (first derivatives only).
The objective, its gradient and the constraints are the exact nonlinear
ones, so a converged solve is a KKT point of the true problem; only the
path to it uses the approximation. ``hessian="exact"`` uses the exact
Hessian of the Lagrangian instead (CasADi regularises it if indefinite).

Two iteration modes:

- ``"rti"`` (real-time iteration): one SQP iteration per sample from the
  shifted previous plan. The plan then improves from sample to sample.
  This is what the book uses.
- ``"converged"``: SQP iterations until CasADi's tolerances are met.

A solve that fails (QP failure, non-finite result, or a converged-mode solve
that stops short) never reaches the plant: :meth:`NMPC.step` falls back to
the previous plan shifted by one sample, projected onto the bounds, and
counts the failure.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ._checks import as_finite_array, non_negative, positive, positive_int
from .casadi_tools import jit_options, scratch_directory, silenced_stdout
from .models import Model

__all__ = ["NMPCConfig", "NMPC", "Solution", "MODES", "HESSIANS", "MAX_HORIZON"]

MODES = ("rti", "converged")
BOUND_TOL = 1e-8  # bound violation a returned plan may have before it is rejected [V]
MAX_HORIZON = 600  # longest prediction horizon the NMPC builds (2 min at 0.2 s) [steps]
HESSIANS = ("gauss-newton", "exact")


@dataclass(frozen=True)
class NMPCConfig:
    """NMPC settings; the defaults are Table IV."""

    horizon: int = 25  # prediction horizon N_p [steps]
    control_horizon: int = 1  # control horizon N_c (free moves) [steps]
    q: tuple = (500.0, 500.0, 0.0, 0.0)  # tracking weights on h1..h4 [1/cm^2]
    r: float = 0.01  # control effort weight R = r I [1/V^2]
    rd: float = 1.0  # slew weight R_d = rd I [1/V^2]
    u_low: float = 0.0  # lower input bound [V]
    u_high: float = 6.0  # upper input bound [V]
    du_max: float = 0.5  # slew limit per sample [V]
    mode: str = "rti"  # "rti" (one SQP iteration per sample) or "converged"
    max_iter: int = 50  # SQP iteration cap in "converged" mode [-]
    tol: float = 1e-8  # primal and dual tolerances in "converged" mode [-]
    hessian: str = "gauss-newton"  # "gauss-newton" or "exact"
    graph: str | None = None  # "SX", "MX", or None for the model's own hint
    jit: bool = False  # compile the derivative functions with the system C compiler (CasADi JIT)

    def __post_init__(self):
        for name in ("horizon", "control_horizon", "max_iter"):
            positive_int(getattr(self, name), name)
        if self.horizon > MAX_HORIZON:
            raise ValueError(f"horizon must be at most {MAX_HORIZON} steps (the problem is built symbolically), "
                             f"got {self.horizon}")
        if self.control_horizon > self.horizon:
            raise ValueError(f"control_horizon must not exceed horizon ({self.horizon}), got {self.control_horizon}")
        q = np.asarray(self.q, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or np.any(q < 0):
            raise ValueError(f"q must be four non-negative finite weights, got {self.q!r}")
        if not np.any(q > 0):
            raise ValueError("q must weight at least one tank")
        for name in ("r", "rd"):
            non_negative(getattr(self, name), name)
        if not (np.isfinite(self.u_low) and np.isfinite(self.u_high) and self.u_low < self.u_high):
            raise ValueError(f"u_low and u_high must be finite with u_low < u_high, got {self.u_low!r}, {self.u_high!r}")
        positive(self.du_max, "du_max")
        positive(self.tol, "tol")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.hessian not in HESSIANS:
            raise ValueError(f"hessian must be one of {HESSIANS}, got {self.hessian!r}")
        if self.graph not in (None, "SX", "MX"):
            raise ValueError(f"graph must be 'SX', 'MX' or None, got {self.graph!r}")

    @property
    def tracked(self) -> tuple:
        """Indices of the tanks with a non-zero tracking weight."""
        return tuple(int(i) for i in np.flatnonzero(np.asarray(self.q) > 0))


@dataclass
class Solution:
    """One NMPC solve."""

    u: np.ndarray  # input to apply now [V]
    plan: np.ndarray  # free moves, shape (N_c, 2) [V]
    success: bool  # the solve gave a usable plan
    status: str  # CasADi's return status, or the reason of a fallback
    iterations: int  # SQP iterations [-]
    solve_time: float  # wall-clock time of the solver call [s]
    cost: float  # objective at the returned plan (NaN after a fallback) [-]


class NMPC:
    """NMPC over a :class:`~quadtank.models.Model` with CasADi ``sqpmethod`` and qpOASES.

    Parameters
    ----------
    model : Model
        Any model with the shared CasADi step; its ``dt`` is the sampling
        period.
    config : NMPCConfig
        Horizons, weights, bounds and solver settings.

    Examples
    --------
    >>> from quadtank import models
    >>> mpc = NMPC(models.PlantModel(dt=0.2))
    >>> sol = mpc.solve([12.4, 12.7, 1.8, 1.4], u_prev=[3.0, 3.0], reference=np.full((25, 2), 13.0))
    >>> sol.success, bool(np.all(np.abs(sol.u - 3.0) <= 0.5 + 1e-9))
    (True, True)
    """

    def __init__(self, model: Model, config: NMPCConfig = NMPCConfig()):
        if not isinstance(model, Model):
            raise ValueError(f"model must be a quadtank.models.Model, got {type(model).__name__}")
        self.model = model
        self.config = config
        self.dt = float(model.dt)
        self._tracked = list(config.tracked)
        with silenced_stdout(), scratch_directory(config.jit):
            self._build()
        self._first = True
        self.reset()

    # ----- problem -------------------------------------------------------
    def _build(self):
        c, m = self.config, self.model
        nu, Np, Nc = m.n_input, c.horizon, c.control_horizon
        nt = len(self._tracked)
        T = ca.MX if c.graph == "MX" or (c.graph is None and m.casadi_graph == "MX") else ca.SX
        self.graph = T.__name__
        # [nlp-start]
        U = T.sym("U", nu, Nc)
        h0 = T.sym("h0", 4)
        z0 = m.casadi_lift(h0)  # lifted inside the graph: cheaper than a numpy lift per sample
        u_prev = T.sym("u_prev", nu)
        R = T.sym("r", nt, Np)
        # move blocking: moves 0..Nc-2 once each, the last one held to the end
        moves = [(U[:, i], 1) for i in range(Nc - 1)] + [(U[:, Nc - 1], Np - Nc + 1)]
        Z = m.casadi_rollout(z0, moves)  # z_1 .. z_Np
        H = ca.horzcat(*[m.casadi_output(z) for z in Z])  # (4, Np)
        w = np.sqrt(np.asarray(c.q, dtype=float)[self._tracked]).reshape(-1, 1)
        e_track = ca.vec(ca.repmat(w, 1, Np) * (H[self._tracked, :] - R))
        # effort: the held last move counts once per remaining step
        counts = np.array([1.0] * (Nc - 1) + [float(Np - Nc + 1)])
        e_effort = ca.vec(U * np.tile(np.sqrt(c.r * counts), (nu, 1)))
        steps = ca.horzcat(u_prev, U)
        e_slew = np.sqrt(c.rd) * ca.vec(steps[:, 1:] - steps[:, :-1])
        e = ca.vertcat(e_track, e_effort, e_slew)
        x = ca.vec(U)
        p = ca.vertcat(h0, u_prev, ca.vec(R))
        g = ca.vec(U[:, 1:] - U[:, :-1]) if Nc > 1 else T(0, 1)
        nlp = {"x": x, "p": p, "f": ca.sumsqr(e), "g": g}
        # [nlp-end]
        opts = {
            "qpsol": "qpoases",
            "qpsol_options": {"printLevel": "none", "error_on_fail": False, "sparse": False},
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
            "max_iter": 1 if c.mode == "rti" else int(c.max_iter),
            "tol_pr": c.tol,
            "tol_du": c.tol,
            "min_step_size": 1e-14,
        }
        if c.mode == "rti":
            opts["max_iter_ls"] = 0  # the full step, as real-time iterations take it
        # The residual Jacobian J_e has two columns per free move: forward mode
        # gives it cheaply, and with it the exact gradient 2 J_e' e.
        J = ca.jacobian(e, x)
        f = ca.sumsqr(e)
        fopts = jit_options(self.model.name) if c.jit else {}
        opts["jac_fg"] = ca.Function("nlp_jac_fg", [x, p], [f, 2 * ca.mtimes(J.T, e), g, ca.jacobian(g, x)],
                                     ["x", "p"], ["f", "grad_f_x", "g", "jac_g_x"], fopts)
        if c.hessian == "gauss-newton":
            lam_f = T.sym("lam_f")
            lam_g = T.sym("lam_g", g.shape[0])
            hess = 2 * lam_f * ca.mtimes(J.T, J)
            opts["hess_lag"] = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [hess],
                                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"], fopts)
        self._solver = ca.nlpsol("nmpc", "sqpmethod", nlp, opts)
        nx, npar, ng = x.shape[0], p.shape[0], g.shape[0]
        self._ng = ng
        # One packed input and one packed output: each numpy <-> DM conversion
        # costs about 10 us, so the solver is called through this wrapper.
        a = ca.MX.sym("a", 4 * nx + npar + ng)
        parts = ca.vertsplit(a, np.cumsum([0, nx, npar, nx, nx, nx, ng]).tolist())
        r = self._solver(x0=parts[0], p=parts[1], lbx=parts[2], ubx=parts[3], lam_x0=parts[4], lam_g0=parts[5],
                         lbg=-c.du_max * np.ones(ng), ubg=c.du_max * np.ones(ng))
        self._packed = ca.Function("nmpc_packed", [a], [ca.vertcat(r["x"], r["f"], r["lam_x"], r["lam_g"])])
        self._zeros_x = np.zeros(nx)
        self._zeros_g = np.zeros(ng)
        self._cost = ca.Function("cost", [x, p], [ca.sumsqr(e)])
        self._predict = ca.Function("predict", [x, p], [H])

    def reset(self, u_prev=None):
        """Forget the previous plan (and its multipliers).

        Parameters
        ----------
        u_prev : array_like, shape (2,), optional
            Input to start the plan from [V].
        """
        self._plan = None if u_prev is None else np.tile(self._clip(as_finite_array(u_prev, "u_prev", last=2)),
                                                          (self.config.control_horizon, 1))
        self._lam_x = None
        self._lam_g = None

    # ----- helpers -------------------------------------------------------
    def _clip(self, u):
        return np.clip(u, self.config.u_low, self.config.u_high)

    def _bounds(self, u_prev):
        """Bounds of the stacked moves: the first slew constraint is folded into u_0's."""
        c, Nc = self.config, self.config.control_horizon
        lo = np.full((Nc, 2), c.u_low)
        hi = np.full((Nc, 2), c.u_high)
        lo[0] = np.maximum(lo[0], u_prev - c.du_max)
        hi[0] = np.minimum(hi[0], u_prev + c.du_max)
        return lo, hi

    def _fallback(self, u_prev, lo, hi):
        """The previous plan shifted by one sample, projected onto this sample's bounds."""
        if self._plan is None:
            plan = np.tile(u_prev, (self.config.control_horizon, 1))
        else:
            plan = np.vstack([self._plan[1:], self._plan[-1:]])
        plan[0] = np.clip(plan[0], lo[0], hi[0])
        for i in range(1, plan.shape[0]):
            plan[i] = np.clip(plan[i], np.maximum(self.config.u_low, plan[i - 1] - self.config.du_max),
                              np.minimum(self.config.u_high, plan[i - 1] + self.config.du_max))
        return plan

    def _parameters(self, h, u_prev, reference):
        ref = np.asarray(reference, dtype=float)
        Np = self.config.horizon
        if ref.ndim != 2 or ref.shape[0] != Np or ref.shape[1] not in (2, 4):
            raise ValueError(f"reference must have shape ({Np}, 2) or ({Np}, 4), got {ref.shape}")
        if max(self._tracked) >= ref.shape[1]:
            raise ValueError(f"reference must give h3 and h4 when q weights them (q = {self.config.q})")
        p = np.concatenate([h, u_prev, ref[:, self._tracked].ravel()])  # r is (nt, Np), column-major
        if not np.isfinite(p).all():
            for name, value in (("h", h), ("u_prev", u_prev), ("reference", ref)):
                as_finite_array(value, name)
        return p

    # ----- public --------------------------------------------------------
    def solve(self, h, u_prev, reference) -> Solution:
        """One NMPC solve from the level estimate ``h``.

        Parameters
        ----------
        h : array_like, shape (4,)
            Current level estimate [cm].
        u_prev : array_like, shape (2,)
            Input applied over the last sample [V].
        reference : array_like, shape (N_p, 2) or (N_p, 4)
            ``reference[i]`` is :math:`r_{k+i+1}` [cm].

        Returns
        -------
        Solution
            ``u`` is always within the bounds and the slew limit of
            ``u_prev``; after a failed solve it is the fallback.
        """
        h = np.asarray(h, dtype=float)
        u_prev = np.asarray(u_prev, dtype=float)
        if h.shape != (4,) or u_prev.shape != (2,):
            h = as_finite_array(h, "h", last=4).reshape(4)
            u_prev = as_finite_array(u_prev, "u_prev", last=2).reshape(2)
        if not np.isfinite(u_prev).all():
            as_finite_array(u_prev, "u_prev")
        u_prev = self._clip(u_prev)
        p = self._parameters(h, u_prev, reference)
        lo, hi = self._bounds(u_prev)
        guess = self._fallback(u_prev, lo, hi)
        lam_x = self._lam_x if self._lam_x is not None else self._zeros_x
        lam_g = self._lam_g if self._lam_g is not None else self._zeros_g
        packed = np.concatenate([guess.ravel(), p, lo.ravel(), hi.ravel(), lam_x, lam_g])
        start = time.perf_counter()
        try:
            if self._first:
                self._first = False
                with silenced_stdout():
                    out = np.asarray(self._packed.call([packed])[0]).ravel()
            else:
                out = np.asarray(self._packed.call([packed])[0]).ravel()
            stats = self._packed.stats()
            nx = lam_x.size
            res = {"x": out[:nx], "f": out[nx], "lam_x": out[nx + 1: 2 * nx + 1], "lam_g": out[2 * nx + 1:]}
            error = None
        except RuntimeError as exc:  # a solver that raises despite error_on_fail=False
            res, stats, error = None, {}, str(exc).splitlines()[0][:200]
        elapsed = time.perf_counter() - start
        status = error or str(stats.get("return_status", "unknown"))
        iterations = int(stats.get("iter_count", 0))
        ok = res is not None
        if ok:
            plan = res["x"].reshape(self.config.control_horizon, 2)
            ok = bool(np.all(np.isfinite(plan)))
            if not ok:
                status = "non-finite plan"
        if ok:
            ok = self._accepted(stats, status)
        if ok:
            # qpOASES meets bounds to rounding; anything more is a failure
            ok = bool(np.all(plan >= lo - BOUND_TOL) and np.all(plan <= hi + BOUND_TOL))
            if ok:
                plan = np.clip(plan, lo, hi)
            else:
                status = "plan violates bounds"
        if ok:
            self._plan = plan
            self._lam_x = res["lam_x"]
            self._lam_g = res["lam_g"]
            cost = float(res["f"])
        else:
            plan = guess
            self._plan = plan
            self._lam_x = self._lam_g = None
            cost = float("nan")
        return Solution(plan[0].copy(), plan.copy(), ok, status, iterations, elapsed, cost)

    def _accepted(self, stats, status) -> bool:
        if self.config.mode == "rti":
            # one iteration is the design: hitting the cap is normal, a QP failure is not
            return status in ("Solve_Succeeded", "Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small")
        return bool(stats.get("success", False)) or status in ("Solve_Succeeded", "Search_Direction_Becomes_Too_Small")

    def predict(self, h, plan, u_prev, reference=None) -> np.ndarray:
        """Levels ``(N_p, 4)`` the model predicts for the moves ``plan`` ``(N_c, 2)``.

        Parameters
        ----------
        h : array_like, shape (4,)
            Level estimate [cm].
        plan : array_like, shape (N_c, 2)
            Free moves [V].
        u_prev : array_like, shape (2,)
            Input applied last [V].
        reference : array_like, optional
            Ignored by the prediction; zeros by default.

        Returns
        -------
        numpy.ndarray, shape (N_p, 4)
            Predicted levels [cm].
        """
        plan = as_finite_array(plan, "plan", last=2).reshape(self.config.control_horizon, 2)
        ref = np.zeros((self.config.horizon, 4)) if reference is None else reference
        p = self._parameters(as_finite_array(h, "h", last=4).reshape(4), np.asarray(u_prev, float).reshape(2), ref)
        return np.asarray(self._predict(plan.ravel(), p)).T

    def cost(self, h, plan, u_prev, reference) -> float:
        """Objective :math:`J` of the moves ``plan`` (for tests and the chapter).

        Parameters
        ----------
        h : array_like, shape (4,)
            Level estimate [cm].
        plan : array_like, shape (N_c, 2)
            Free moves [V].
        u_prev : array_like, shape (2,)
            Input applied last [V].
        reference : array_like, shape (N_p, 2)
            References [cm].

        Returns
        -------
        float
            :math:`J`.
        """
        plan = as_finite_array(plan, "plan", last=2).reshape(self.config.control_horizon, 2)
        p = self._parameters(as_finite_array(h, "h", last=4).reshape(4), np.asarray(u_prev, float).reshape(2), reference)
        return float(self._cost(plan.ravel(), p))
