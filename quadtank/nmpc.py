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
per step. With ``move_block = b > 1`` every free move but the last is held
for :math:`b` samples, so :math:`N_c` moves span a longer horizon; the slew
limit then applies between blocks, and the warm start keeps the previous
plan as it is instead of shifting it by one sample.

The offset-free formulation (``offset_free=True``) predicts in level
coordinates with an estimated disturbance,
:math:`\hat h_{i+1} = G(\hat h_i, u_i) + \hat d` with :math:`G` the model's
one-step map (lift, step, output), and penalises
:math:`\|u_i - u_{-1}\|_R^2` instead of :math:`\|u_i\|_R^2`. The
disturbance observer and its state are :class:`DisturbanceObserver`; the
estimator to pair it with is the plant EKF augmented with integrating
disturbances (``"ekf_disturbance"``). At a steady state the observer's
prediction error vanishes, so the loop can rest only on the set-point,
whatever the model's error, as long as the set-point is reachable within
the input bounds.

With ``steady_weight`` the cost also weighs the tracking error at the
levels the held last move would settle at (found by Newton's method on the
model's one-step map inside the problem): the long run a short horizon
cannot see. On the non-minimum-phase plant, where a 5 s horizon sees only
the direct paths and pushes the inputs the wrong way, it turns the loop
around.

With ``level_max`` the NMPC keeps every predicted level below a soft
limit: the excess :math:`\max(\hat h - h_{\max}, 0)` of each level at each
step joins the residuals with the weight ``level_weight``, a quadratic
slack penalty. It costs nothing while the prediction stays below the limit,
and the limit gives way (rather than the problem becoming infeasible) when
a set-point or a disturbance leaves no input that respects it.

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

Two implementations of the real-time iteration (``NMPCConfig.rti``):

- ``"fused"`` (the default), built like acados's SQP-RTI: the whole
  iteration is **one** :class:`casadi.Function` called through
  :meth:`casadi.Function.buffer`, with no per-call argument conversion. In
  one graph it clips the last input, folds the first slew limit into the
  bounds, shifts and projects the previous plan (the warm start), rolls the
  model out, carries the tangents forward (forward mode, two directions per
  free move), forms the condensed Gauss-Newton QP
  :math:`H = 2 J_e^\top J_e`, :math:`g = 2 J_e^\top e`, solves it and
  checks the result. With :math:`N_c = 1` the QP has two variables and box
  bounds, and is solved exactly in closed form (the unconstrained minimiser
  when it is feasible, else the best of the four edge minimisers); with
  :math:`N_c > 1` qpOASES is called inside the graph, and its answer is
  accepted only when it meets the QP's optimality conditions.
- ``"sqpmethod"``: the same iteration through CasADi's ``sqpmethod`` (one
  iteration, full step). It is the reference the fused step is tested
  against, to 1e-9 on recorded closed-loop states.

``mode="converged"`` and ``hessian="exact"`` always use ``sqpmethod``.

A solve that fails (QP failure, non-finite result, or a converged-mode solve
that stops short) never reaches the plant: :meth:`NMPC.solve` falls back to
the previous plan shifted by one sample, projected onto the bounds, and
counts the failure. The fused step makes the same choice inside its graph,
so a closed loop fused around it (:func:`quadtank.simulator.run`) keeps the
guarantee.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import cache, plant
from ._checks import as_finite_array, non_negative, positive, positive_int
from .casadi_tools import can_compile, compiled, compiler, jit_options, scratch_directory, silenced_stdout
from .models import Model

__all__ = ["NMPCConfig", "NMPC", "Solution", "DisturbanceObserver", "objective", "effort_offset", "MODES", "HESSIANS",
           "RTI_SOLVERS", "MAX_HORIZON", "STATUS"]

MODES = ("rti", "converged")
RTI_SOLVERS = ("fused", "sqpmethod")
#: Status of a fused step by its code (the step returns the code; 0 is success).
STATUS = ("rti_step", "non-finite plan", "QP failed", "plan violates bounds", "evaluation failed")
KKT_TOL = 1e-7  # relative optimality residual a fused qpOASES answer may have before it is rejected [-]
BOUND_TOL = 1e-8  # bound violation a returned plan may have before it is rejected [V]
MAX_HORIZON = 600  # longest prediction horizon the NMPC builds (2 min at 0.2 s) [steps]
MAX_STEADY_ITERATIONS = 50  # most Newton iterations of the steady-state term, unrolled in the graph [-]
HESSIANS = ("gauss-newton", "exact")


@dataclass(frozen=True)
class NMPCConfig:
    """NMPC settings; the defaults are Table IV."""

    horizon: int = 25  # prediction horizon N_p [steps]
    control_horizon: int = 1  # control horizon N_c (free moves) [steps]
    move_block: int = 1  # samples each free move but the last is held (move blocking) [steps]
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
    jit: bool | None = None  # compile with the system C compiler: None does so for the fused RTI when one is found
    rti: str = "fused"  # RTI implementation: "fused" (one CasADi call per sample) or "sqpmethod" (the reference)
    preview: bool = True  # see the reference N_p samples ahead; False holds the current set-point over the horizon
    offset_free: bool = False  # predict with an estimated level disturbance d, penalise u - u_prev instead of u
    steady_weight: float = 0.0  # weight of the tracking error at the held last move's steady state [1/cm^2]; 0: off
    steady_iterations: int = 8  # Newton iterations that find that steady state inside the problem [-]
    level_max: float | None = None  # soft upper limit on every predicted level [cm]; None: no limit (the paper's)
    level_weight: float = 1e5  # weight of the squared excess over level_max, 200 times the tracking weight [1/cm^2]
    disturbance_gain: float = 0.02  # gain L of the disturbance observer of the offset-free NMPC, in (0, 1] [-]

    def __post_init__(self):
        for name in ("horizon", "control_horizon", "move_block", "max_iter"):
            positive_int(getattr(self, name), name)
        if self.horizon > MAX_HORIZON:
            raise ValueError(f"horizon must be at most {MAX_HORIZON} steps (the problem is built symbolically), "
                             f"got {self.horizon}")
        if self.control_horizon > self.horizon:
            raise ValueError(f"control_horizon must not exceed horizon ({self.horizon}), got {self.control_horizon}")
        if (self.control_horizon - 1) * self.move_block >= self.horizon:
            raise ValueError(f"move_block: {self.control_horizon - 1} blocks of {self.move_block} samples leave no "
                             f"sample of the {self.horizon}-step horizon to the last move")
        q = np.asarray(self.q, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or np.any(q < 0):
            raise ValueError(f"q must be four non-negative finite weights, got {self.q!r}")
        if not np.any(q > 0):
            raise ValueError("q must weight at least one tank")
        for name in ("r", "rd"):
            non_negative(getattr(self, name), name)
        if not (np.isfinite(self.u_low) and np.isfinite(self.u_high) and self.u_low < self.u_high):
            raise ValueError(f"u_low and u_high must be finite with u_low < u_high, got {self.u_low!r}, {self.u_high!r}")
        if self.u_low < 0:
            raise ValueError(f"u_low: pump voltages cannot be negative, got {self.u_low!r}")
        positive(self.du_max, "du_max")
        positive(self.tol, "tol")
        non_negative(self.steady_weight, "steady_weight")
        positive_int(self.steady_iterations, "steady_iterations")
        if self.steady_iterations > MAX_STEADY_ITERATIONS:
            raise ValueError(f"steady_iterations must be at most {MAX_STEADY_ITERATIONS} (each is unrolled in the "
                             f"problem's graph), got {self.steady_iterations}")
        if self.level_max is not None:
            positive(self.level_max, "level_max")
        positive(self.level_weight, "level_weight")
        for name in ("offset_free", "preview"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.jit is not None and not isinstance(self.jit, bool):
            raise ValueError(f"jit must be True, False or None (compile when a C compiler is found), got {self.jit!r}")
        if not 0.0 < positive(self.disturbance_gain, "disturbance_gain") <= 1.0:
            raise ValueError(f"disturbance_gain must be in (0, 1], got {self.disturbance_gain!r}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.rti not in RTI_SOLVERS:
            raise ValueError(f"rti must be one of {RTI_SOLVERS}, got {self.rti!r}")
        if self.hessian not in HESSIANS:
            raise ValueError(f"hessian must be one of {HESSIANS}, got {self.hessian!r}")
        if self.graph not in (None, "SX", "MX"):
            raise ValueError(f"graph must be 'SX', 'MX' or None, got {self.graph!r}")

    @property
    def compiles(self) -> bool:
        """True when the NMPC is compiled: ``jit=True``, or ``jit=None`` with a fused RTI and a C compiler here.

        ``jit=None`` compiles the fused RTI of one free move (its QP in
        closed form); with several moves, qpOASES inside the graph cannot be
        compiled, and the virtual machine runs it. Without a compiler,
        ``jit=None`` says so once, in one line, and runs on CasADi's virtual
        machine (the same arithmetic, to rounding).
        """
        if self.jit is None:
            return self.fused and self.control_horizon == 1 and can_compile()
        return self.jit

    @property
    def fused(self) -> bool:
        """True when the real-time iteration runs as one fused CasADi call (Gauss-Newton RTI only)."""
        return self.mode == "rti" and self.rti == "fused" and self.hessian == "gauss-newton"

    @property
    def tracked(self) -> tuple:
        """Indices of the tanks with a non-zero tracking weight."""
        return tuple(int(i) for i in np.flatnonzero(np.asarray(self.q) > 0))


@dataclass
class Solution:
    """One NMPC solve.

    ``cost`` is the objective at the returned plan (NaN after a fallback).
    The fused step does not need it, so it is computed on first access (one
    more rollout) and kept.
    """

    u: np.ndarray  # input to apply now [V]
    plan: np.ndarray  # free moves, shape (N_c, 2) [V]
    success: bool  # the solve gave a usable plan
    status: str  # CasADi's return status, or the reason of a fallback
    iterations: int  # SQP iterations [-]
    solve_time: float  # wall-clock time of the solver call [s]
    objective: object = field(default=float("nan"), repr=False)  # the cost, or a function computing it [-]

    @property
    def cost(self) -> float:
        """Objective :math:`J` at the returned plan (NaN after a fallback)."""
        if callable(self.objective):
            self.objective = float(self.objective())
        return float(self.objective)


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
        if config.jit:
            compiler()  # a missing compiler is named before anything is built
        self.compiles = config.compiles
        self.dt = float(model.dt)
        self._tracked = list(config.tracked)
        with silenced_stdout(), scratch_directory(self.compiles):
            self._build()
        self._first = True
        self.reset()

    # ----- problem -------------------------------------------------------
    def _build(self):
        c, m = self.config, self.model
        nu, Np, Nc = m.n_input, c.horizon, c.control_horizon
        nt = len(self._tracked)
        hint = (m.compiled_graph or m.casadi_graph) if self.compiles else m.casadi_graph
        T = ca.MX if c.graph == "MX" or (c.graph is None and hint == "MX") else ca.SX
        self.graph = T.__name__
        # [nlp-start]
        U = T.sym("U", nu, Nc)
        h0 = T.sym("h0", 4)
        z0 = m.casadi_lift(h0)  # lifted inside the graph: cheaper than a numpy lift per sample
        u_prev = T.sym("u_prev", nu)
        R = T.sym("r", nt, Np)
        # move blocking: moves 0..Nc-2 held move_block samples each, the last one held to the end
        nb = c.move_block
        moves = [(U[:, i], nb) for i in range(Nc - 1)] + [(U[:, Nc - 1], Np - (Nc - 1) * nb)]
        dist = T.sym("d", 4 if c.offset_free else 0)
        hs, us = T.sym("h", 4), T.sym("u", nu)
        # one step in level coordinates: lift, step, output (the model's own step when it lifts nothing). The
        # horizon and the steady-state term inline it: a call node per step would make each derivative its own call
        level_step = lambda h, u: m.casadi_output(m.casadi_step(m.casadi_lift(h), u))  # noqa: E731
        self._one_step = ca.Function("one_step", [hs, us], [level_step(hs, us)])
        # the offset-free NMPC's disturbance observer: d + L (h - G(h_prev, u_prev) - d), u_prev clipped to the bounds
        ho, do = T.sym("h", 4), T.sym("d", 4)
        error = ho - self._one_step(hs, ca.fmin(ca.fmax(us, c.u_low), c.u_high)) - do
        self._observe = ca.Function("observe", [hs, us, do, ho], [do + c.disturbance_gain * error])
        if c.offset_free:
            # h_{i+1} = G(h_i, u_i) + d: the estimated disturbance acts on every predicted step
            levels, hk = [], h0
            for u_i, count in moves:
                for _ in range(count):
                    hk = level_step(hk, u_i) + dist
                    levels.append(hk)
            H = ca.horzcat(*levels)
        else:
            Z = m.casadi_rollout(z0, moves)  # z_1 .. z_Np
            H = ca.horzcat(*[m.casadi_output(z) for z in Z])  # (4, Np)
        w = np.sqrt(np.asarray(c.q, dtype=float)[self._tracked]).reshape(-1, 1)
        e_track = ca.vec(ca.repmat(w, 1, Np) * (H[self._tracked, :] - R))
        # effort: the held last move counts once per remaining step; offset-free, it is the departure from u_prev
        counts = np.array([float(count) for _, count in moves])
        effort = U - ca.repmat(u_prev, 1, Nc) if c.offset_free else U
        e_effort = ca.vec(effort * np.tile(np.sqrt(c.r * counts), (nu, 1)))
        steps = ca.horzcat(u_prev, U)
        e_slew = np.sqrt(c.rd) * ca.vec(steps[:, 1:] - steps[:, :-1])
        e = ca.vertcat(e_track, e_effort, e_slew)
        if c.level_max is not None:
            # soft upper-level limits: the excess over the limit is a residual (a quadratic slack penalty)
            excess = H - c.level_max
            e = ca.vertcat(e, np.sqrt(c.level_weight) * ca.vec(excess - ca.fmin(excess, 0)))
        x = ca.vec(U)
        p = ca.vertcat(h0, u_prev, ca.vec(R), dist)
        self._n_ref = nt * Np
        g = ca.vec(U[:, 1:] - U[:, :-1]) if Nc > 1 else T(0, 1)
        # [nlp-end]
        # The residual Jacobian J_e has two columns per free move: forward mode
        # gives it cheaply, and with it the exact gradient 2 J_e' e.
        J = ca.jacobian(e, x)
        if c.steady_weight > 0:
            e_steady, J_steady = self._steady_term(T, level_step, h0, U[:, Nc - 1], dist, R[:, -1])
            # the held last move is the last nu entries of x = vec(U)
            e = ca.vertcat(e, e_steady)
            J = ca.vertcat(J, ca.horzcat(T(nt, nu * (Nc - 1)), J_steady))
        self._n_par = p.shape[0]
        self._cost = ca.Function("cost", [x, p], [ca.sumsqr(e)])
        self._predict = ca.Function("predict", [x, p], [H])
        self._fused = self._packed = None
        if c.fused:
            self._build_fused(T, ca.Function("residual", [x, p], [e, J]))
        else:
            self._build_sqp(T, x, p, e, J, g)

    def _steady_term(self, T, level_step, h0, u, dist, r):
        r"""The steady-state term's residual and its Jacobian in the held last move ``u``.

        The levels the held move would settle at, :math:`G(h_s, u) + d = h_s`,
        come from ``steady_iterations`` Newton steps from ``h0``, unrolled in
        the graph; their error weighs the long run a short horizon cannot
        see. The Jacobian is the implicit function's at that point,
        :math:`\partial h_s / \partial u = -(G_h - I)^{-1} G_u`, instead of
        forward mode through every Newton step (which would carry second
        derivatives of the model through the unrolled iteration). Where the
        iteration has converged the two agree; a level held at the 1e-3 cm
        floor has no sensitivity.
        """
        c, nu = self.config, u.shape[0]
        hn, un, dn = T.sym("h", 4), T.sym("u", nu), T.sym("d", dist.shape[0])
        step = level_step(hn, un)
        resid = step - hn + (dn if c.offset_free else 0)
        newton = ca.Function("newton", [hn, un, dn], [ca.fmax(hn - ca.solve(ca.jacobian(resid, hn), resid), 1e-3)])
        hs = h0
        for _ in range(c.steady_iterations):
            hs = newton(hs, u, dist)
        self._steady = ca.Function("steady", [h0, u, dist], [hs])
        jac = ca.Function("steady_jacobian", [hn, un], [ca.jacobian(step, hn) - ca.DM.eye(4), ca.jacobian(step, un)])
        resid_h, G_u = jac(hs, u)  # G_h - I and G_u at the rest point
        free = ca.repmat(ca.if_else(hs > 1e-3, 1.0, 0.0), 1, nu)  # the floor's rows have no sensitivity
        sensitivity = -free * ca.solve(resid_h, G_u)
        weight = np.sqrt(c.steady_weight)
        return weight * (hs[self._tracked] - r), weight * sensitivity[self._tracked, :]

    def _build_sqp(self, T, x, p, e, J, g):
        """The reference back-end (:func:`_sqp_backend`) and the arrays its calls reuse."""
        self._packed = _sqp_backend(self.config, self.model.name, T, x, p, e, J, g)
        self._ng = g.shape[0]
        self._zeros_x = np.zeros(x.shape[0])
        self._zeros_g = np.zeros(self._ng)

    def _build_fused(self, T, residual: ca.Function):
        """The fused back-end (:func:`_fused_backend`), compiled with ``jit``, called through a buffer."""
        c = self.config
        self._fused = _fused_backend(c, self.model.name, T, residual, self._n_par, self._n_ref)
        if self.compiles:  # compiled once per content, then loaded from the cache
            self._fused = compiled(self._fused, cache.cache_dir() / "compiled")
        self._fused_in = np.zeros(self._n_par + 2 * c.control_horizon)
        self._fused_out = np.zeros(2 * c.control_horizon + 1)
        # the buffer and its evaluator must live as long as the arrays they point to: keep all four
        self._buffer, self._evaluate = self._fused.buffer()
        self._buffer.set_arg(0, memoryview(self._fused_in))
        self._buffer.set_res(0, memoryview(self._fused_out))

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
        elif self.config.move_block > 1:  # blocks of several samples: the plan is kept (see _build_fused)
            plan = self._plan.copy()
        else:
            plan = np.vstack([self._plan[1:], self._plan[-1:]])
        plan[0] = np.clip(plan[0], lo[0], hi[0])
        for i in range(1, plan.shape[0]):
            plan[i] = np.clip(plan[i], np.maximum(self.config.u_low, plan[i - 1] - self.config.du_max),
                              np.minimum(self.config.u_high, plan[i - 1] + self.config.du_max))
        return plan

    def _disturbance(self, disturbance) -> np.ndarray:
        """The disturbance parameter: four values for an offset-free NMPC (zeros by default), none otherwise."""
        if not self.config.offset_free:
            if disturbance is not None:
                raise ValueError("disturbance: only an offset-free NMPC (offset_free=True) takes one")
            return np.zeros(0)
        d = np.zeros(4) if disturbance is None else np.asarray(disturbance, dtype=float)
        return d if d.shape == (4,) else as_finite_array(d, "disturbance", last=4).reshape(4)

    def _parameters(self, h, u_prev, reference, disturbance=None):
        ref = np.asarray(reference, dtype=float)
        Np = self.config.horizon
        if ref.ndim != 2 or ref.shape[0] != Np or ref.shape[1] not in (2, 4):
            raise ValueError(f"reference must have shape ({Np}, 2) or ({Np}, 4), got {ref.shape}")
        if max(self._tracked) >= ref.shape[1]:
            raise ValueError(f"reference must give h3 and h4 when q weights them (q = {self.config.q})")
        d = self._disturbance(disturbance)
        p = np.concatenate([h, u_prev, ref[:, self._tracked].ravel(), d])  # r is (nt, Np), column-major
        if not np.isfinite(p).all():
            for name, value in (("h", h), ("u_prev", u_prev), ("reference", ref), ("disturbance", d)):
                as_finite_array(value, name)
        return p

    # ----- public --------------------------------------------------------
    def solve(self, h, u_prev, reference, disturbance=None) -> Solution:
        """One NMPC solve from the level estimate ``h``.

        Parameters
        ----------
        h : array_like, shape (4,)
            Current level estimate [cm].
        u_prev : array_like, shape (2,)
            Input applied over the last sample [V].
        reference : array_like, shape (N_p, 2) or (N_p, 4)
            ``reference[i]`` is :math:`r_{k+i+1}` [cm].
        disturbance : array_like, shape (4,), optional
            The level disturbance :math:`d` per sample [cm] of an offset-free
            NMPC (zeros by default); refused by the paper's NMPC.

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
        p = self._parameters(h, u_prev, reference, disturbance)
        if self._fused is not None:
            return self._solve_fused(p)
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

    def _solve_fused(self, p) -> Solution:
        """One fused real-time iteration through the function buffer (no argument conversion)."""
        Nc = self.config.control_horizon
        n = self._n_par
        self._fused_in[:n] = p
        self._fused_in[n:] = self._plan.ravel() if self._plan is not None else np.tile(p[4:6], Nc)
        start = time.perf_counter()
        try:
            if self._first:  # qpOASES prints its banner on its first solve
                self._first = False
                with silenced_stdout():
                    self._evaluate()
            else:
                self._evaluate()
            failed = self._buffer.ret() != 0
        except RuntimeError:
            failed = True
        elapsed = time.perf_counter() - start
        if not failed:
            plan = self._fused_out[:2 * Nc].reshape(Nc, 2).copy()
            code = int(self._fused_out[-1])
        else:  # the output is not to be trusted: the shifted plan, computed here
            plan, code = self._fallback(p[4:6], *self._bounds(p[4:6])), STATUS.index("evaluation failed")
        self._plan = plan
        ok = code == 0
        objective = (lambda: self._cost(plan.ravel(), p)) if ok else float("nan")
        return Solution(plan[0].copy(), plan.copy(), ok, STATUS[code], 1, elapsed, objective)

    @property
    def plan(self):
        """The plan of the last solve (``None`` before the first or after :meth:`reset` without an input)."""
        return None if self._plan is None else self._plan.copy()

    @plan.setter
    def plan(self, value):
        value = as_finite_array(value, "plan", last=2).reshape(self.config.control_horizon, 2)
        self._plan = self._clip(value)
        self._lam_x = self._lam_g = None

    def fused_function(self) -> ca.Function | None:
        """The fused real-time iteration as a CasADi function, for fusing into a larger graph.

        Returns
        -------
        casadi.Function or None
            ``[h (4), u_prev (2), r (n_tracked N_p, column-major), d (4, offset-free
            only), previous plan (2 N_c)] -> [plan (2 N_c), status code]`` packed into one
            input and one output, the code indexing :data:`STATUS`; ``None``
            when the configuration uses ``sqpmethod``.
        """
        return self._fused

    def _accepted(self, stats, status) -> bool:
        if self.config.mode == "rti":
            # one iteration is the design: hitting the cap is normal, a QP failure is not
            return status in ("Solve_Succeeded", "Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small")
        return bool(stats.get("success", False)) or status in ("Solve_Succeeded", "Search_Direction_Becomes_Too_Small")

    def predict(self, h, plan, u_prev, reference=None, disturbance=None) -> np.ndarray:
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
        disturbance : array_like, shape (4,), optional
            Level disturbance of an offset-free NMPC [cm per sample].

        Returns
        -------
        numpy.ndarray, shape (N_p, 4)
            Predicted levels [cm].
        """
        plan = as_finite_array(plan, "plan", last=2).reshape(self.config.control_horizon, 2)
        ref = np.zeros((self.config.horizon, 4)) if reference is None else reference
        p = self._parameters(as_finite_array(h, "h", last=4).reshape(4), np.asarray(u_prev, float).reshape(2), ref,
                             disturbance)
        return np.asarray(self._predict(plan.ravel(), p)).T

    def one_step(self, h, u) -> np.ndarray:
        """The model's one-step map in level coordinates, :math:`G(h, u)` = output(step(lift(h), u)).

        Parameters
        ----------
        h : array_like, shape (4,)
            Levels [cm].
        u : array_like, shape (2,)
            Input held over the sample [V].

        Returns
        -------
        numpy.ndarray, shape (4,)
            Levels one sample later [cm].
        """
        h = as_finite_array(h, "h", last=4).reshape(4)
        return np.asarray(self._one_step(h, as_finite_array(u, "u", last=2).reshape(2))).ravel()

    def rest_point(self, h, u, disturbance=None) -> np.ndarray:
        """The levels the model settles at under the constant input ``u``, as the steady-state term finds them.

        ``steady_iterations`` Newton iterations on :math:`G(h_s, u) + d = h_s`
        from ``h``, the computation inside the problem when
        ``steady_weight > 0``.

        Parameters
        ----------
        h : array_like, shape (4,)
            Start of the iteration [cm].
        u : array_like, shape (2,)
            The held input [V].
        disturbance : array_like, shape (4,), optional
            Level disturbance of an offset-free NMPC [cm per sample].

        Returns
        -------
        numpy.ndarray, shape (4,)
            The rest point [cm].
        """
        if self.config.steady_weight <= 0:
            raise ValueError("steady_weight: the NMPC has no steady-state term (steady_weight = 0)")
        h = as_finite_array(h, "h", last=4).reshape(4)
        u = as_finite_array(u, "u", last=2).reshape(2)
        d = self._disturbance(disturbance)
        if not np.isfinite(d).all():
            as_finite_array(d, "disturbance")
        return np.asarray(self._steady(h, u, d)).ravel()

    def observer_function(self) -> ca.Function:
        r"""The offset-free NMPC's disturbance observer, ``(h_prev, u_prev, d, h) -> d_new``.

        :math:`d + L\,(h - G(h_{prev}, u_{prev}) - d)` with :math:`L` =
        ``disturbance_gain`` and ``u_prev`` clipped to the input bounds; the
        general and the fused loop both call it, so they agree bit for bit.

        Returns
        -------
        casadi.Function
            The observer step.
        """
        return self._observe

    def one_step_function(self) -> ca.Function:
        """:meth:`one_step` as a CasADi function ``(h, u) -> G(h, u)``, for a fused closed loop.

        Returns
        -------
        casadi.Function
            The map.
        """
        return self._one_step

    def cost(self, h, plan, u_prev, reference, disturbance=None) -> float:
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
        disturbance : array_like, shape (4,), optional
            Level disturbance of an offset-free NMPC [cm per sample].

        Returns
        -------
        float
            :math:`J`.
        """
        plan = as_finite_array(plan, "plan", last=2).reshape(self.config.control_horizon, 2)
        p = self._parameters(as_finite_array(h, "h", last=4).reshape(4), np.asarray(u_prev, float).reshape(2), reference,
                             disturbance)
        return float(self._cost(plan.ravel(), p))


class DisturbanceObserver:
    r"""The offset-free NMPC's disturbance observer: its state, and one update per sample.

    With :math:`G` the model's one-step map in level coordinates,
    :math:`\hat d_k = \hat d_{k-1} + L\,(\hat h_k - G(\hat h_{k-1}, u_{k-1}) - \hat d_{k-1})`
    (:meth:`NMPC.observer_function`): an integrating disturbance estimated
    from the one-step prediction error. The state is the last level estimate
    and the disturbance; :meth:`memory` and :meth:`restore` hand it to a
    fused closed loop and take it back.

    Parameters
    ----------
    mpc : NMPC
        The NMPC whose model and gain ``disturbance_gain`` the observer uses.
    """

    #: Entries of :meth:`memory`: the last estimate (4), the disturbance (4) and whether it has started (1).
    MEMORY = 9

    def __init__(self, mpc: NMPC):
        self.mpc = mpc
        self.reset()

    def reset(self) -> None:
        """Forget the last estimate and start from a zero disturbance."""
        self.h_prev = None  # the last level estimate [cm], None before the first sample
        self.estimate = np.zeros(4)  # the disturbance [cm per sample]

    def update(self, h_est, u_prev) -> np.ndarray:
        """One observer step from the new estimate; a non-finite estimate leaves the state as it is.

        Parameters
        ----------
        h_est : array_like, shape (4,)
            Level estimate [cm].
        u_prev : array_like, shape (2,)
            Input applied over the last sample [V].

        Returns
        -------
        numpy.ndarray, shape (4,)
            The disturbance estimate [cm per sample].
        """
        h_est = np.asarray(h_est, dtype=float)
        if h_est.shape == (4,) and np.all(np.isfinite(h_est)):  # a bad estimate is refused by the solve after
            if self.h_prev is not None:
                observe = self.mpc.observer_function()
                self.estimate = np.asarray(observe(self.h_prev, np.asarray(u_prev, dtype=float), self.estimate,
                                                   h_est)).ravel()
            self.h_prev = h_est.copy()
        return self.estimate

    def memory(self) -> np.ndarray:
        """The state as :data:`MEMORY` numbers, for a fused closed loop.

        Returns
        -------
        numpy.ndarray, shape (9,)
            The last estimate (zeros before the first), the disturbance, and 1 once started.
        """
        started = self.h_prev is not None
        return np.concatenate([self.h_prev if started else np.zeros(4), self.estimate, [float(started)]])

    def restore(self, memory) -> None:
        """Take the state back from a fused closed loop (:meth:`memory`'s layout); unstarted memory changes nothing.

        Parameters
        ----------
        memory : array_like, shape (9,)
            The state.
        """
        memory = np.asarray(memory, dtype=float).ravel()
        if memory.shape != (self.MEMORY,):
            raise ValueError(f"memory must hold {self.MEMORY} numbers, got shape {memory.shape}")
        if memory[-1]:
            self.h_prev, self.estimate = memory[:4].copy(), memory[4:8].copy()


def objective(result, config: NMPCConfig | None = None) -> float:
    r"""The NMPC's stage cost summed over a closed-loop run (true levels).

    :math:`\sum_k \|h_k - r_k\|_Q^2 + \|u_k\|_R^2 + \|\Delta u_k\|_{R_d}^2`:
    it scores any controller by the criterion the NMPC is designed for,
    which is how :func:`quadtank.tuning.tune_dpid` picks the PID baseline.

    Parameters
    ----------
    result : ClosedLoopResult
        The run (its true levels ``h``, references ``r`` and inputs ``u``).
    config : NMPCConfig, optional
        The weights ``q`` (on h1 and h2), ``r`` and ``rd``; Table IV by default.

    Returns
    -------
    float
        The summed cost.
    """
    config = NMPCConfig() if config is None else config
    q = np.asarray(config.q, dtype=float)[:2]
    e = result.h[:, :2] - result.r[:, :2]
    du = np.diff(result.u, axis=0)
    return float(np.sum(q * e ** 2) + config.r * np.sum(result.u ** 2) + config.rd * np.sum(du ** 2))


def effort_offset(config: NMPCConfig | None = None, point: plant.OperatingPoint = plant.P_MINUS) -> float:
    r"""The offset the paper's :math:`\|u\|_R^2` term alone leaves at a steady state, on a perfect model [cm].

    At a steady state with every prediction at rest, the cost per step is
    :math:`e^\top Q e + u^\top R u` with :math:`e = r - h(u)`; its minimum
    has :math:`K^\top Q e = R u` (``K`` the DC gain of the linearisation),
    so :math:`e = (K^\top Q)^{-1} R u`.

    Parameters
    ----------
    config : NMPCConfig, optional
        The NMPC's weights (Table IV's by default).
    point : OperatingPoint
        Where the gain is taken and ``u`` is.

    Returns
    -------
    float
        The larger of the two tanks' offsets [cm].
    """
    config = NMPCConfig() if config is None else config
    K = plant.dc_gain(plant.linearize(point.h, point.v))[:2]
    Q = np.diag(np.asarray(config.q, dtype=float)[:2])
    e = np.linalg.solve(K.T @ Q, config.r * np.asarray(point.v, dtype=float))
    return float(np.max(np.abs(e)))


def _sqp_backend(c: NMPCConfig, name: str, T, x, p, e, J, g) -> ca.Function:
    """The reference back-end: CasADi's ``sqpmethod`` with qpOASES, behind one packed argument.

    ``x`` are the free moves, ``p`` the parameters, ``e`` the residuals (the cost is their sum of squares)
    with Jacobian ``J``, and ``g`` the slew rows; ``name`` names the JIT-compiled derivatives.
    """
    nlp = {"x": x, "p": p, "f": ca.sumsqr(e), "g": g}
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
    f = ca.sumsqr(e)
    fopts = jit_options(name) if c.jit else {}
    opts["jac_fg"] = ca.Function("nlp_jac_fg", [x, p], [f, 2 * ca.mtimes(J.T, e), g, ca.jacobian(g, x)],
                                 ["x", "p"], ["f", "grad_f_x", "g", "jac_g_x"], fopts)
    if c.hessian == "gauss-newton":
        lam_f = T.sym("lam_f")
        lam_g = T.sym("lam_g", g.shape[0])
        hess = 2 * lam_f * ca.mtimes(J.T, J)
        opts["hess_lag"] = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [hess],
                                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"], fopts)
    solver = ca.nlpsol("nmpc", "sqpmethod", nlp, opts)
    nx, npar, ng = x.shape[0], p.shape[0], g.shape[0]
    # One packed input and one packed output: each numpy <-> DM conversion
    # costs about 10 us, so the solver is called through this wrapper.
    a = ca.MX.sym("a", 4 * nx + npar + ng)
    parts = ca.vertsplit(a, np.cumsum([0, nx, npar, nx, nx, nx, ng]).tolist())
    r = solver(x0=parts[0], p=parts[1], lbx=parts[2], ubx=parts[3], lam_x0=parts[4], lam_g0=parts[5],
                     lbg=-c.du_max * np.ones(ng), ubg=c.du_max * np.ones(ng))
    return ca.Function("nmpc_packed", [a], [ca.vertcat(r["x"], r["f"], r["lam_x"], r["lam_g"])])


def _fused_backend(c: NMPCConfig, name: str, T, residual: ca.Function, n_par: int, n_ref: int) -> ca.Function:
    """The fused real-time iteration: ``[h, u_prev, r, previous plan] -> [plan, status code]``, one CasADi function.

    ``residual`` maps (moves, parameters) to the residuals and their Jacobian; ``n_par`` parameters, of which
    ``n_ref`` are the references; ``name`` names the function (and its compiled library).
    """
    Nc, nx = c.control_horizon, 2 * c.control_horizon
    n_in = n_par + nx
    # N_c = 1 stays in the model's own graph type; qpOASES needs an MX graph
    S = T if Nc == 1 else ca.MX
    a = S.sym("a", n_in)
    h0, u_prev, previous = a[:4], a[4:6], a[n_par:]
    r, dist = a[6:6 + n_ref], a[6 + n_ref:n_par]
    u_prev = ca.fmin(ca.fmax(u_prev, c.u_low), c.u_high)
    # bounds of the stacked moves (move i, input j at 2 i + j): the first slew limit folded into u_0's
    lo = [ca.fmax(c.u_low, u_prev[j] - c.du_max) for j in range(2)] + [S(c.u_low)] * (nx - 2)
    hi = [ca.fmin(c.u_high, u_prev[j] + c.du_max) for j in range(2)] + [S(c.u_high)] * (nx - 2)
    # warm start: the previous plan shifted by one sample, projected move by move (as _fallback);
    # with blocks of several samples the plan is kept as it is (its blocks start one sample later)
    shift = 1 if c.move_block == 1 else 0
    shifted = [previous[2 * min(i + shift, Nc - 1) + j] for i in range(Nc) for j in range(2)]
    guess = []
    for i in range(Nc):
        for j in range(2):
            if i == 0:
                low, high = lo[j], hi[j]
            else:
                low = ca.fmax(c.u_low, guess[2 * (i - 1) + j] - c.du_max)
                high = ca.fmin(c.u_high, guess[2 * (i - 1) + j] + c.du_max)
            guess.append(ca.fmin(ca.fmax(shifted[2 * i + j], low), high))
    guess, lo, hi = ca.vertcat(*guess), ca.vertcat(*lo), ca.vertcat(*hi)
    p = ca.vertcat(h0, u_prev, r, dist)
    e, J = residual(guess, p)
    Hq = 2 * ca.mtimes(J.T, J)
    gq = 2 * ca.mtimes(J.T, e)
    lbd, ubd = lo - guess, hi - guess
    if Nc == 1:
        d, qp_ok = _box_qp_2(Hq, gq, lbd, ubd), S(1)
    else:
        d, qp_ok = _qpoases_step(c, Hq, gq, guess, lbd, ubd)
    plan = guess + d
    # fmin/fmax drop a NaN, so the QP data are checked themselves: a NaN never becomes a bound
    finite = ca.logic_and(ca.mmin(ca.fabs(ca.vertcat(ca.vec(Hq), gq)) < ca.inf), ca.mmin(ca.fabs(plan) < ca.inf))
    inside = ca.logic_and(ca.mmin(plan >= lo - BOUND_TOL), ca.mmin(plan <= hi + BOUND_TOL))
    code = ca.if_else(finite, ca.if_else(qp_ok, ca.if_else(inside, 0, 3), 2), 1)
    out = ca.if_else(code == 0, ca.fmin(ca.fmax(plan, lo), hi), guess)
    return ca.Function(f"{_c_name(name)}_rti", [a], [ca.vertcat(out, code)], ["a"], ["plan_code"])


def _qpoases_step(c: NMPCConfig, Hq, gq, guess, lbd, ubd):
    """The condensed QP with the slew rows, solved by qpOASES inside the graph, and its optimality check."""
    Nc = c.control_horizon
    nx = 2 * Nc
    A = np.zeros((nx - 2, nx))
    for k in range(nx - 2):  # u_{i+1, j} - u_{i, j}
        A[k, k], A[k, k + 2] = -1.0, 1.0
    Ag = ca.mtimes(A, guess)
    lba, uba = -c.du_max - Ag, c.du_max - Ag
    # qpOASES refuses NaN data (the evaluation would fail): give it a harmless QP, the caller rejects the step
    usable = ca.mmin(ca.fabs(ca.vertcat(ca.vec(Hq), gq)) < ca.inf)
    Hq, gq = ca.if_else(usable, Hq, ca.DM.eye(nx)), ca.if_else(usable, gq, ca.DM.zeros(nx))
    qp = ca.conic("rti_qp", "qpoases", {"h": ca.Sparsity.dense(nx, nx), "a": ca.Sparsity.dense(nx - 2, nx)},
                  {"printLevel": "none", "error_on_fail": False, "sparse": False})
    sol = qp(h=Hq, g=gq, a=A, lbx=lbd, ubx=ubd, lba=lba, uba=uba)
    d = sol["x"]
    # accepted only at a KKT point: stationarity and feasibility to a relative tolerance
    scale = 1 + ca.mmax(ca.fabs(gq)) + ca.mmax(ca.fabs(Hq))
    stationarity = ca.mmax(ca.fabs(ca.mtimes(Hq, d) + gq + ca.mtimes(A.T, sol["lam_a"]) + sol["lam_x"]))
    Ad = ca.mtimes(A, d)
    feasible = ca.logic_and(ca.mmin(Ad >= lba - BOUND_TOL), ca.mmin(Ad <= uba + BOUND_TOL))
    return d, ca.logic_and(stationarity <= KKT_TOL * scale, feasible)


def _c_name(name: str) -> str:
    """A CasADi function name (letters, digits, single underscores) made from a model name."""
    cleaned = "".join(ch if ch.isalnum() else "_" for ch in name).strip("_")
    while "__" in cleaned:
        cleaned = cleaned.replace("__", "_")
    if not cleaned:
        return "model"
    return cleaned if cleaned[:1].isalpha() else f"model_{cleaned}"


def _box_qp_2(H, g, lo, hi):
    r"""Exact minimiser of :math:`\tfrac12 d^\top H d + g^\top d` over the box ``lo <= d <= hi`` (2 variables).

    For a positive-definite ``H`` the minimiser is the unconstrained one
    when that is inside the box; otherwise it lies on the boundary, and the
    boundary's four edges each have a one-dimensional minimiser (clipped to
    the edge). The best of those four is the answer. A singular ``H`` gives
    a non-finite result, which the caller rejects.
    """
    a, b, c = H[0, 0], H[0, 1], H[1, 1]
    det = a * c - b * b
    free = ca.vertcat((b * g[1] - c * g[0]) / det, (b * g[0] - a * g[1]) / det)
    inside = ca.logic_and(ca.mmin(free >= lo), ca.mmin(free <= hi))

    def value(d):
        return 0.5 * (a * d[0] * d[0] + 2 * b * d[0] * d[1] + c * d[1] * d[1]) + g[0] * d[0] + g[1] * d[1]

    best, best_value = None, None
    for fixed, bound in ((0, lo[0]), (0, hi[0]), (1, lo[1]), (1, hi[1])):
        other = 1 - fixed
        curvature = a if other == 0 else c
        t = ca.fmin(ca.fmax(-(g[other] + b * bound) / curvature, lo[other]), hi[other])
        d = ca.vertcat(bound, t) if fixed == 0 else ca.vertcat(t, bound)
        v = value(d)
        if best is None:
            best, best_value = d, v
        else:
            better = v < best_value
            best, best_value = ca.if_else(better, d, best), ca.if_else(better, v, best_value)
    return ca.if_else(inside, free, best)
