"""The NMPC: a multiple-shooting problem over any model, solved by real-time iterations."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from quadtank.core import cache
from quadtank.core.casadi_tools import compiled_or_vm, compiler, scratch_directory, silenced_stdout
from quadtank.core.validate import as_finite_array
from quadtank.models.base import Model
from quadtank.nmpc import config as nmpc_config
from quadtank.nmpc.backends import fused_backend, sqp_backend
from quadtank.nmpc.config import STATUS, NMPCConfig, Solution

__all__ = ["NMPC"]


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
        T = self._graph_type()
        # [nlp-start]
        U = T.sym("U", nu, Nc)
        h0 = T.sym("h0", 4)
        z0 = m.casadi_lift(h0)  # lifted in the graph: cheaper than in numpy
        u_prev = T.sym("u_prev", nu)
        R = T.sym("r", nt, Np)
        # move blocking: moves 0..Nc-2 held move_block samples, the last to the end
        nb, last = c.move_block, Np - (Nc - 1) * c.move_block
        moves = [(U[:, i], nb) for i in range(Nc - 1)] + [(U[:, Nc - 1], last)]
        dist = T.sym("d", 4 if c.offset_free else 0)
        hs, us = T.sym("h", 4), T.sym("u", nu)
        # one step in level coordinates (lift, step, output), inlined by the
        # horizon and the steady-state term: no call node per step
        def level_step(h, u):
            return m.casadi_output(m.casadi_step(m.casadi_lift(h), u))
        self._one_step = ca.Function("one_step", [hs, us], [level_step(hs, us)])
        self._observe = self._observer(T, hs, us)
        if c.offset_free:
            # h_{i+1} = G(h_i, u_i) + d: the disturbance acts on every step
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
        # effort: the last move once per step it is held; offset-free, from u_prev
        counts = np.array([float(count) for _, count in moves])
        effort = U - ca.repmat(u_prev, 1, Nc) if c.offset_free else U
        e_effort = ca.vec(effort * np.tile(np.sqrt(c.r * counts), (nu, 1)))
        steps = ca.horzcat(u_prev, U)
        e_slew = np.sqrt(c.rd) * ca.vec(steps[:, 1:] - steps[:, :-1])
        e = ca.vertcat(e_track, e_effort, e_slew)
        if c.level_max is not None:
            # soft upper-level limits: the excess is a residual (a slack penalty)
            excess = H - c.level_max
            e = ca.vertcat(e, np.sqrt(c.level_weight) * ca.vec(ca.fmax(excess, 0)))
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
        self._functions(T, x, p, e, J, g, H)

    def _graph_type(self):
        """CasADi's SX, or MX when the settings or the model's own graph ask for it (see :attr:`graph`)."""
        m = self.model
        hint = (m.compiled_graph or m.casadi_graph) if self.compiles else m.casadi_graph
        T = ca.MX if self.config.graph == "MX" or (self.config.graph is None and hint == "MX") else ca.SX
        self.graph = T.__name__
        return T

    def _observer(self, T, hs, us) -> ca.Function:
        """The offset-free NMPC's disturbance observer: d + L (h - G(h_prev, u_prev) - d), u_prev clipped to the bounds."""
        c = self.config
        ho, do = T.sym("h", 4), T.sym("d", 4)
        error = ho - self._one_step(hs, ca.fmin(ca.fmax(us, c.u_low), c.u_high)) - do
        return ca.Function("observe", [hs, us, do, ho], [do + c.disturbance_gain * error])

    def _functions(self, T, x, p, e, J, g, H) -> None:
        """The cost, the prediction, and the back-end that solves the problem (fused or CasADi's sqpmethod)."""
        self._n_par = p.shape[0]
        self._cost = ca.Function("cost", [x, p], [ca.sumsqr(e)])
        self._predict = ca.Function("predict", [x, p], [H])
        self._fused = self._packed = None
        if self.config.fused:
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
        """The reference back-end (:func:`sqp_backend`) and the arrays its calls reuse."""
        self._packed = sqp_backend(self.config, self.model.name, T, x, p, e, J, g)
        self._ng = g.shape[0]
        self._zeros_x = np.zeros(x.shape[0])
        self._zeros_g = np.zeros(self._ng)

    def _build_fused(self, T, residual: ca.Function):
        """The fused back-end (:func:`fused_backend`), compiled with ``jit``, called through a buffer."""
        c = self.config
        self._fused = fused_backend(c, self.model.name, T, residual, self._n_par, self._n_ref)
        if self.compiles:  # compiled once per content, then loaded from the cache
            self._fused = compiled_or_vm(self._fused, cache.cache_dir() / "compiled", required=c.jit is True)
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
            ok = bool(np.all(plan >= lo - nmpc_config.BOUND_TOL) and np.all(plan <= hi + nmpc_config.BOUND_TOL))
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
