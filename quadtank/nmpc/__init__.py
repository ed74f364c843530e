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
so a closed loop fused around it (:func:`quadtank.loop.simulator.run`) keeps the
guarantee.

Modules of quadtank.nmpc
------------------------
- :mod:`quadtank.nmpc.config`: The NMPC's settings (Table IV) and the solution it returns.
- :mod:`quadtank.nmpc.backends`: The NMPC's CasADi back-ends: CasADi's SQP method and the fused real-time iteration.
- :mod:`quadtank.nmpc.objective`: The closed-loop objective the NMPC minimises, scored on a run.
- :mod:`quadtank.nmpc.observer`: The offset-free NMPC's disturbance observer.
- :mod:`quadtank.nmpc.solver`: The NMPC: a multiple-shooting problem over any model, solved by real-time iterations.
"""


from quadtank.nmpc.config import (
    HESSIANS,
    MAX_HORIZON,
    MODES,
    RTI_SOLVERS,
    STATUS,
    NMPCConfig,
    Solution,
)
from quadtank.nmpc.objective import effort_offset, objective
from quadtank.nmpc.observer import DisturbanceObserver
from quadtank.nmpc.solver import NMPC

__all__ = [
    "MODES",
    "RTI_SOLVERS",
    "STATUS",
    "MAX_HORIZON",
    "HESSIANS",
    "NMPCConfig",
    "Solution",
    "objective",
    "effort_offset",
    "DisturbanceObserver",
    "NMPC",
]
