r"""The closed loop of Sections V-F and V-G: plant, sensors, estimator, controller.

At every sample :math:`t_k = k\,\Delta t` (:math:`\Delta t` = 0.2 s):

1. the sensors read :math:`y_k = \max(h_k + w_k, 0)`, :math:`w_k \sim N(0, 0.1^2)`;
2. the estimator (the plant EKF by default) updates :math:`\hat h_k` from
   :math:`y_k` and the input it commanded over the last sample;
3. the controller picks :math:`u_k` from :math:`\hat h_k`, :math:`u_{k-1}`
   and the reference;
4. the pumps receive :math:`v_k = \mathrm{clip}(u_k + n_k, 0, 6)`,
   :math:`n_k \sim N(0, 0.15^2)`, held over the sample (zero-order hold),
   and the nonlinear plant is integrated by RK4 with 0.01 s substeps.

All noise is drawn up front from one seed, so every controller meets the
same noise sequence for the same seed (common random numbers), and the same
seed always gives the same run.

Controllers are objects with ``name``, ``dt``, ``preview`` (how many future
reference samples they need), ``reset(h, u)`` and
``control(h_est, u_prev, r_window) -> Decision``, and optionally ``du_max``
(the slew limit they promise, which the result records); ``r_window[0]`` is
:math:`r_k` and ``r_window[i]`` is :math:`r_{k+i}`. :class:`NMPCController`
and :class:`PIDController` are the two kinds the book uses; a student's own
needs only the same members.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, fields

import numpy as np
from tqdm.auto import tqdm

from . import estimation, metrics as _metrics, nmpc, pid, plant, references, settings, signals
from ._checks import as_finite_array, positive

__all__ = ["LoopConfig", "Decision", "NMPCController", "PIDController", "ClosedLoopResult", "run",
           "performance", "constraint_violation", "make_controller", "save", "load", "CONTROLLERS",
           "objective", "tune_dpid", "TUNING_STEPS", "PAPER_TABLE_V"]

#: The DPID's tuning sequence: steps unlike either scenario's, 800 s.
TUNING_STEPS = references.Steps(levels=((13.0, 14.0), (11.0, 12.0), (15.0, 15.0), (12.0, 13.5)), hold=200.0)

#: Table V of the paper: mean over 10 seeds of each metric (RTF on the authors' i5-8300H).
PAPER_TABLE_V = {
    "sine": {"bilinear_koopman": {"rmse": 0.0955, "nrmse": 0.0159, "ise": 27.382, "rtf": 22.38},
             "pinn": {"rmse": 0.0955, "nrmse": 0.0159, "ise": 27.444, "rtf": 10.68},
             "dpid": {"rmse": 0.1207, "nrmse": 0.0201, "ise": 47.787, "rtf": 9.51}},
    "steps": {"bilinear_koopman": {"rmse": 0.4403, "nrmse": 0.0734, "ise": 595.84, "rtf": 23.24},
              "pinn": {"rmse": 0.4528, "nrmse": 0.0755, "ise": 624.28, "rtf": 10.78},
              "dpid": {"rmse": 0.8224, "nrmse": 0.1371, "ise": 2032.3, "rtf": 10.24}},
}

#: Controller names of the command line and the chapter.
CONTROLLERS = ("bilinear_koopman", "linear_koopman", "linearization", "pinn", "oracle", "dpid")


@dataclass(frozen=True)
class LoopConfig:
    """Closed-loop settings (Sections V-F, V-G)."""

    duration: float = 1500.0  # simulated time [s]
    dt: float = 0.2  # sampling period [s]
    sigma_y: float = 0.1  # sensor noise standard deviation [cm]
    sigma_u: float = 0.15  # actuator noise standard deviation [V]
    h0: tuple = plant.P_MINUS.h  # initial levels [cm]
    u0: tuple = plant.P_MINUS.v  # input applied before t = 0 [V]
    estimator: str = "ekf"  # "ekf" (plant EKF), "random_walk" (the paper's filter) or "none"
    u_low: float = 0.0  # pump voltage range [V]
    u_high: float = 6.0  # pump voltage range [V]

    def __post_init__(self):
        positive(self.duration, "duration")
        positive(self.dt, "dt")
        for name in ("sigma_y", "sigma_u"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be non-negative and finite, got {value!r}")
        h0 = as_finite_array(self.h0, "h0", last=4)
        if h0.shape != (4,) or np.any(h0 < 0):
            raise ValueError(f"h0 must be four non-negative levels, got {self.h0!r}")
        u0 = as_finite_array(self.u0, "u0", last=2)
        if u0.shape != (2,):
            raise ValueError(f"u0 must have two entries, got {self.u0!r}")
        if self.estimator not in estimation.ESTIMATORS:
            raise ValueError(f"estimator must be one of {tuple(estimation.ESTIMATORS)}, got {self.estimator!r}")

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))


@dataclass
class Decision:
    """What a controller returns at one sample."""

    u: np.ndarray  # input to apply [V]
    success: bool = True  # False when the controller fell back
    status: str = "ok"  # solver status or fallback reason
    solve_time: float = 0.0  # wall-clock time of the decision [s]
    iterations: int = 0  # solver iterations [-]


class NMPCController:
    """An :class:`~quadtank.nmpc.NMPC` as a closed-loop controller."""

    def __init__(self, mpc: nmpc.NMPC, name: str | None = None):
        self.mpc = mpc
        self.name = name or mpc.model.name
        self.dt = mpc.dt
        self.preview = mpc.config.horizon
        self.du_max = mpc.config.du_max

    def reset(self, h, u):
        self.mpc.reset(u)

    def control(self, h, u_prev, r_window) -> Decision:
        sol = self.mpc.solve(h, u_prev, r_window[1:])
        return Decision(sol.u, sol.success, sol.status, sol.solve_time, sol.iterations)


class PIDController:
    """A :class:`~quadtank.pid.DecentralizedPID` as a closed-loop controller."""

    preview = 0

    def __init__(self, dpid: pid.DecentralizedPID, name: str = "dpid"):
        self.pid = dpid
        self.name = name
        self.dt = dpid.dt
        self.du_max = dpid.du_max

    def reset(self, h, u):
        self.pid.reset()

    def control(self, h, u_prev, r_window) -> Decision:
        start = time.perf_counter()
        u = self.pid.step(h, u_prev, r_window[0])
        return Decision(u, True, "ok", time.perf_counter() - start, 0)


@dataclass
class ClosedLoopResult:
    """The logged time series of one closed-loop run (row ``k`` is sample :math:`t_k`)."""

    t: np.ndarray  # sample times [s]
    r: np.ndarray  # references r_k (h1, h2) [cm]
    h: np.ndarray  # true levels [cm]
    y: np.ndarray  # measurements [cm]
    h_est: np.ndarray  # estimates the controller used [cm]
    u: np.ndarray  # commanded inputs [V]
    v: np.ndarray  # inputs the pumps received (with actuator noise) [V]
    solve_time: np.ndarray  # controller time per sample [s]
    success: np.ndarray  # False where the controller fell back
    status: np.ndarray  # solver status per sample
    wall_time: float  # wall-clock time of the whole loop [s]
    controller: str = ""
    scenario: str = ""
    seed: int = 0
    dt: float = 0.2  # sampling period [s]
    u_low: float = 0.0  # input bounds the run enforced [V]
    u_high: float = 6.0
    du_max: float = float("inf")  # slew limit the run enforced [V]; inf for none

    @property
    def steps(self) -> int:
        return int(self.t.shape[0])

    @property
    def failures(self) -> int:
        return int(np.count_nonzero(~self.success))


def make_controller(name: str, models: dict | None = None, config: nmpc.NMPCConfig = nmpc.NMPCConfig(),
                    dt: float = 0.2, gains: pid.PIDGains | None = None):
    """A controller of :data:`CONTROLLERS` by name.

    ``models`` maps model names to :class:`~quadtank.models.Model` objects
    (see :func:`quadtank.identification.control_models`); ``"dpid"`` needs
    none and uses ``gains`` (the IMC tuning of :data:`quadtank.pid.BOOK_TAU_C`
    by default).
    """
    if name == "dpid":
        return PIDController(pid.DecentralizedPID(gains or pid.imc_tuning(), dt, config.u_low, config.u_high,
                                                  config.du_max))
    if name not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {name!r}")
    if not models or name not in models:
        raise ValueError(f"models must hold a {name!r} model for that controller")
    model = models[name]
    if not np.isclose(model.dt, dt):
        raise ValueError(f"models[{name!r}].dt ({model.dt}) must equal the sampling period ({dt})")
    return NMPCController(nmpc.NMPC(model, config), name)


def run(controller, reference, config: LoopConfig = LoopConfig(), seed: int = 0,
        params: plant.QuadTankParams = plant.MINIMUM_PHASE, scenario: str = "", progress: bool | None = None,
        ) -> ClosedLoopResult:
    """Simulate ``controller`` against the nonlinear plant.

    Parameters
    ----------
    controller : NMPCController, PIDController or alike
    reference : callable
        ``r(t) -> (len(t), 2)`` set-points [cm] (see :mod:`quadtank.references`).
    config : LoopConfig
    seed : int
        Seed of every noise draw of the run.
    params : QuadTankParams
        The plant.
    progress : bool, optional
        Progress bar; on by default except in tests and fast mode.

    Returns
    -------
    ClosedLoopResult
    """
    if not np.isclose(controller.dt, config.dt):
        raise ValueError(f"controller.dt ({controller.dt}) must equal config.dt ({config.dt})")
    n, dt = config.n_steps, config.dt
    rng = signals.make_rng(seed)
    noise_y = rng.normal(0.0, config.sigma_y, (n, 4)) if config.sigma_y > 0 else np.zeros((n, 4))
    noise_u = rng.normal(0.0, config.sigma_u, (n, 2)) if config.sigma_u > 0 else np.zeros((n, 2))
    preview = int(controller.preview)
    r_grid = references.evaluate(reference, dt * np.arange(n + preview + 1))
    step = plant.step_function(params, dt)

    t = dt * np.arange(n)
    H = np.empty((n, 4)); Y = np.empty((n, 4)); X = np.empty((n, 4))
    U = np.empty((n, 2)); V = np.empty((n, 2))
    solve_time = np.empty(n); success = np.ones(n, dtype=bool); status = []
    h = np.asarray(config.h0, dtype=float).copy()
    u_prev = np.asarray(config.u0, dtype=float).copy()
    controller.reset(h, u_prev)
    show = not settings.progress_disabled() if progress is None else progress
    bar = tqdm(total=n, desc=f"{controller.name} {scenario}".strip(), unit="step", disable=not show, mininterval=1.0)
    start = time.perf_counter()
    y = np.maximum(h + noise_y[0], 0.0)
    estimator = estimation.make_estimator(config.estimator, y, dt, params)  # starts at the first reading
    x = estimator.x.copy()
    for k in range(n):
        if k:
            y = np.maximum(h + noise_y[k], 0.0)
            x = estimator.step(y, u_prev)
        d = controller.control(x, u_prev, r_grid[k: k + 1 + preview])
        u = np.asarray(d.u, dtype=float).reshape(2)
        v = np.clip(u + noise_u[k], config.u_low, config.u_high)
        H[k], Y[k], X[k], U[k], V[k] = h, y, x, u, v
        solve_time[k] = d.solve_time
        success[k] = d.success
        status.append(d.status)
        h = np.asarray(step(h, v)).ravel()
        u_prev = u
        if (k + 1) % 250 == 0 or k == n - 1:
            bar.update(k + 1 - bar.n)
    wall = time.perf_counter() - start
    bar.close()
    return ClosedLoopResult(t, r_grid[:n, :2].copy(), H, Y, X, U, V, solve_time, success, np.array(status),
                            wall, controller.name, scenario, int(seed), dt, config.u_low, config.u_high,
                            float(getattr(controller, "du_max", float("inf"))))


def performance(result: ClosedLoopResult, start: float = 0.0) -> dict:
    r"""Table V's metrics of a run, pooled over :math:`h_1, h_2` against the true levels.

    - ``rmse`` :math:`= \sqrt{\frac{1}{2n}\sum_k (e_{1,k}^2 + e_{2,k}^2)}` [cm];
    - ``nrmse`` = rmse / (max r - min r) [-] (0.4403 / 6 = 0.0734 in Table V);
    - ``ise`` :math:`= \sum_k (e_{1,k}^2 + e_{2,k}^2)\,\Delta t` [cm^2 s];
    - ``rtf`` = simulated time / wall-clock time of the whole loop [-];
    - ``solve_time_median_ms``, ``solve_time_p99_ms`` per sample [ms];
    - ``solver_failures`` and ``steps``.

    ``start`` [s] skips an initial part of the run for the error metrics.
    """
    keep = result.t >= start - 1e-9
    e = (result.h[keep, :2] - result.r[keep, :2])
    r = result.r[keep, :2]
    rmse = float(_metrics.rmse(r.ravel(), result.h[keep, :2].ravel()))  # pooled over h1 and h2
    span = float(r.max() - r.min())
    return {
        "rmse": rmse,
        "nrmse": rmse / span if span > 0 else float("nan"),
        "ise": float(np.sum(e ** 2) * result.dt),
        "rtf": float(result.steps * result.dt / result.wall_time) if result.wall_time > 0 else float("inf"),
        "solve_time_median_ms": float(np.median(result.solve_time) * 1e3),
        "solve_time_p99_ms": float(np.percentile(result.solve_time, 99) * 1e3),
        "solver_failures": result.failures,
        "steps": result.steps,
    }


def constraint_violation(result: ClosedLoopResult) -> dict:
    """Largest violation of the input bounds and of the slew limit over a run [V] (0 when they hold)."""
    u = result.u
    moves = np.abs(np.diff(u, axis=0))
    return {
        "bounds": float(max(0.0, np.max(result.u_low - u), np.max(u - result.u_high))),
        "slew": float(max(0.0, np.max(moves) - result.du_max)) if np.isfinite(result.du_max) else 0.0,
    }


_ARRAYS = ("t", "r", "h", "y", "h_est", "u", "v", "solve_time", "success", "status")


def save(result: ClosedLoopResult, path) -> None:
    """Write a run to ``path`` (``.npz``) atomically: a partial file never replaces a good one."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    payload = {f.name: getattr(result, f.name) for f in fields(result)}
    payload["status"] = np.asarray(result.status, dtype=str)
    payload["format"] = np.array("quadtank-closed-loop-1")
    fd, tmp = tempfile.mkstemp(dir=directory, suffix=".npz.tmp")
    os.close(fd)
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **{k: np.asarray(v) for k, v in payload.items()})
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def load(path) -> ClosedLoopResult:
    """Read a run written by :func:`save` (no pickles: ``allow_pickle=False``)."""
    with np.load(os.fspath(path), allow_pickle=False) as f:
        if "format" not in f or str(f["format"]) != "quadtank-closed-loop-1":
            raise ValueError(f"path: {path} is not a quadtank closed-loop result")
        kwargs = {}
        for fl in fields(ClosedLoopResult):
            value = f[fl.name]
            if fl.name in _ARRAYS:
                kwargs[fl.name] = value
            elif fl.name in ("controller", "scenario"):
                kwargs[fl.name] = str(value)
            elif fl.name == "seed":
                kwargs[fl.name] = int(value)
            else:
                kwargs[fl.name] = float(value)
    return ClosedLoopResult(**kwargs)


def objective(result: ClosedLoopResult, config: nmpc.NMPCConfig = nmpc.NMPCConfig()) -> float:
    r"""The NMPC's stage cost summed over a closed-loop run (true levels):
    :math:`\sum_k \|h_k - r_k\|_Q^2 + \|u_k\|_R^2 + \|\Delta u_k\|_{R_d}^2`.

    It scores any controller by the criterion the NMPC is designed for, which
    is how :func:`tune_dpid` picks the PID baseline.
    """
    q = np.asarray(config.q, dtype=float)[:2]
    e = result.h[:, :2] - result.r[:, :2]
    du = np.diff(result.u, axis=0)
    return float(np.sum(q * e ** 2) + config.r * np.sum(result.u ** 2) + config.rd * np.sum(du ** 2))


def tune_dpid(tau_c=(0.5, 1.0, 2.0, 5.0, 10.0, 20.0), reference=TUNING_STEPS, seeds=(1000, 1001),
              config: LoopConfig = LoopConfig(duration=800.0), nmpc_config: nmpc.NMPCConfig = nmpc.NMPCConfig(),
              params: plant.QuadTankParams = plant.MINIMUM_PHASE) -> dict:
    """Sweep the IMC closed-loop time constant of the DPID on :data:`TUNING_STEPS`.

    Each candidate runs in closed loop (same estimator, noise and limits as
    the scenarios, seeds distinct from theirs) and is scored by
    :func:`objective`, the NMPC's own cost. Returns
    ``{"tau_c": [...], "objective": [...], "rmse": [...], "best": tau}``.
    """
    taus = [positive(t, "tau_c") for t in tau_c]
    if not taus:
        raise ValueError("tau_c must hold at least one candidate")
    scores, rmses = [], []
    for tau in taus:
        ctrl = make_controller("dpid", config=nmpc_config, dt=config.dt, gains=pid.imc_tuning(tau, params=params))
        runs = [run(ctrl, reference, config, seed=s, params=params, progress=False) for s in seeds]
        scores.append(float(np.mean([objective(r, nmpc_config) for r in runs])))
        rmses.append(float(np.mean([performance(r)["rmse"] for r in runs])))
    return {"tau_c": taus, "objective": scores, "rmse": rmses, "best": taus[int(np.argmin(scores))]}
