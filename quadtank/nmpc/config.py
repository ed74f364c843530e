"""The NMPC's settings (Table IV) and the solution it returns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadtank.core.casadi_tools import can_compile
from quadtank.core.validate import LEVEL_MAX, VOLTAGE_MAX, non_negative, positive, positive_int

__all__ = ["MODES", "RTI_SOLVERS", "STATUS", "MAX_HORIZON", "HESSIANS", "NMPCConfig", "Solution"]

MODES = ("rti", "converged")

RTI_SOLVERS = ("fused", "sqpmethod")

#: Status of a fused step by its code (the step returns the code; 0 is success).
STATUS = ("rti_step", "non-finite plan", "QP failed", "plan violates bounds", "evaluation failed")

KKT_TOL = 1e-7  # relative optimality residual a fused qpOASES answer may have before it is rejected [-]

BOUND_TOL = 1e-8  # bound violation a returned plan may have before it is rejected [V]

MAX_HORIZON = 600  # longest prediction horizon the NMPC builds (2 min at 0.2 s) [steps]

MAX_STEADY_ITERATIONS = 50  # most Newton iterations of the steady-state term, unrolled in the graph [-]
MAX_ITER = 1000  # most SQP iterations of one sample in "converged" mode [-]
MIN_TOL = 1e-12  # tightest tolerance of "converged" mode: a few hundred float spacings at unit scale [-]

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
        if self.u_high > VOLTAGE_MAX:
            raise ValueError(f"u_high: pump voltages are at most {VOLTAGE_MAX:g} V, got {self.u_high!r}")
        positive(self.du_max, "du_max")
        if self.max_iter > MAX_ITER:
            raise ValueError(f"max_iter must be at most {MAX_ITER} (each sample must end), got {self.max_iter}")
        if not positive(self.tol, "tol") >= MIN_TOL:
            raise ValueError(f"tol must be at least {MIN_TOL:g} (below that no iteration of floats can reach it), "
                             f"got {self.tol!r}")
        non_negative(self.steady_weight, "steady_weight")
        positive_int(self.steady_iterations, "steady_iterations")
        if self.steady_iterations > MAX_STEADY_ITERATIONS:
            raise ValueError(f"steady_iterations must be at most {MAX_STEADY_ITERATIONS} (each is unrolled in the "
                             f"problem's graph), got {self.steady_iterations}")
        if self.level_max is not None and not 0.1 <= positive(self.level_max, "level_max") <= LEVEL_MAX:
            raise ValueError(f"level_max must be a level in [0.1, {LEVEL_MAX:g}] cm, got {self.level_max!r}")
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
