"""The NMPC's CasADi back-ends: CasADi's SQP method and the fused real-time iteration."""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from quadtank.core.casadi_tools import jit_options
from quadtank.nmpc import config as nmpc_config

if TYPE_CHECKING:
    from quadtank.nmpc.config import NMPCConfig

__all__ = []


def sqp_backend(c: NMPCConfig, name: str, T, x, p, e, J, g) -> ca.Function:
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


def fused_backend(c: NMPCConfig, name: str, T, residual: ca.Function, n_par: int, n_ref: int) -> ca.Function:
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
        d, qp_ok = box_qp_2(Hq, gq, lbd, ubd), S(1)
    else:
        d, qp_ok = qpoases_step(c, Hq, gq, guess, lbd, ubd)
    plan = guess + d
    # fmin/fmax drop a NaN, so the QP data are checked themselves: a NaN never becomes a bound
    finite = ca.logic_and(ca.mmin(ca.fabs(ca.vertcat(ca.vec(Hq), gq)) < ca.inf), ca.mmin(ca.fabs(plan) < ca.inf))
    inside = ca.logic_and(ca.mmin(plan >= lo - nmpc_config.BOUND_TOL), ca.mmin(plan <= hi + nmpc_config.BOUND_TOL))
    code = ca.if_else(finite, ca.if_else(qp_ok, ca.if_else(inside, 0, 3), 2), 1)
    out = ca.if_else(code == 0, ca.fmin(ca.fmax(plan, lo), hi), guess)
    return ca.Function(f"{c_name(name)}_rti", [a], [ca.vertcat(out, code)], ["a"], ["plan_code"])


def qpoases_step(c: NMPCConfig, Hq, gq, guess, lbd, ubd):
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
    feasible = ca.logic_and(ca.mmin(Ad >= lba - nmpc_config.BOUND_TOL), ca.mmin(Ad <= uba + nmpc_config.BOUND_TOL))
    return d, ca.logic_and(stationarity <= nmpc_config.KKT_TOL * scale, feasible)


def c_name(name: str) -> str:
    """A CasADi function name (letters, digits, single underscores) made from a model name."""
    cleaned = "".join(ch if ch.isalnum() else "_" for ch in name).strip("_")
    while "__" in cleaned:
        cleaned = cleaned.replace("__", "_")
    if not cleaned:
        return "model"
    return cleaned if cleaned[:1].isalpha() else f"model_{cleaned}"


def box_qp_2(H, g, lo, hi):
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
