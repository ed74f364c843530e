r"""The simulator of Sections V-F and V-G: plant, sensors, estimator and a controller in closed loop.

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

A controller's output never reaches the plant unchecked. If ``control``
raises, reports a failure, or returns an input that is not finite, leaves
the pump range or breaks the slew limit it promised, the sample counts as a
failure (``success`` False, the reason in ``status``) and the pumps get the
last input instead, which is within the range and the slew limit.

The controller is anything with the members of
:class:`quadtank.core.roles.Controller`; :mod:`quadtank.controllers` builds the
book's by name. The result is a :class:`quadtank.loop.results.ClosedLoopResult`.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from tqdm.auto import tqdm

from quadtank import estimation, plant
from quadtank.core import cache, scales
from quadtank.core.casadi_tools import compiled_or_vm, silenced_stdout
from quadtank.core.roles import Controller, Decision
from quadtank.core.scales import Scale
from quadtank.core.validate import LEVEL_MAX, VOLTAGE_MAX, as_finite_array, non_negative, positive
from quadtank.data import references, setting, signals
from quadtank.loop.results import ClosedLoopResult

__all__ = ["LoopConfig", "PlantChange", "SimulatedPlant", "run", "checked_decision", "nominal_params", "OUTPUT_TOL",
           "MAX_STEPS", "MAX_PREVIEW"]

#: Slack on the bounds and the slew limit before a controller output is rejected [V].
OUTPUT_TOL = 1e-9
#: Most samples one run may have (ten days at 0.2 s): a longer request is refused before it starts.
MAX_STEPS = 5_000_000
MAX_PREVIEW = 10_000  # most reference samples ahead a controller may ask for [-]


@dataclass(frozen=True)
class LoopConfig:
    """Closed-loop settings (Sections V-F, V-G)."""

    duration: float = 1500.0  # simulated time [s]
    dt: float = 0.2  # sampling period [s]
    sigma_y: float = 0.1  # sensor noise standard deviation [cm]
    sigma_u: float = 0.15  # actuator noise standard deviation [V]
    h0: tuple = plant.P_MINUS.h  # initial levels [cm]
    u0: tuple = plant.P_MINUS.v  # input applied before t = 0 [V]
    estimator: str = "ekf"  # "ekf" (plant EKF), "ekf_disturbance" (with integrating disturbances), "random_walk" or "none"
    u_low: float = 0.0  # pump voltage range [V]
    u_high: float = 6.0  # pump voltage range [V]

    def __post_init__(self):
        positive(self.duration, "duration")
        positive(self.dt, "dt")
        for name in ("sigma_y", "sigma_u"):
            non_negative(getattr(self, name), name)
        h0 = as_finite_array(self.h0, "h0", last=4)
        if h0.shape != (4,) or np.any(h0 < 0) or np.any(h0 > LEVEL_MAX):
            raise ValueError(f"h0 must be four levels in [0, {LEVEL_MAX:g}] cm, got {self.h0!r}")
        if self.estimator not in estimation.ESTIMATORS:
            raise ValueError(f"estimator must be one of {tuple(estimation.ESTIMATORS)}, got {self.estimator!r}")
        non_negative(self.u_low, "u_low")
        positive(self.u_high, "u_high")
        if not self.u_low < self.u_high <= VOLTAGE_MAX:
            raise ValueError(f"u_low must be below u_high, and u_high at most {VOLTAGE_MAX:g} V, "
                             f"got u_low={self.u_low!r}, u_high={self.u_high!r}")
        u0 = as_finite_array(self.u0, "u0", last=2)
        if u0.shape != (2,) or np.any(u0 < self.u_low) or np.any(u0 > self.u_high):
            raise ValueError(f"u0 must be two voltages in [u_low, u_high] = [{self.u_low:g}, {self.u_high:g}] V "
                             f"(it is applied before t = 0, never clipped), got {self.u0!r}")
        if self.dt > 10.0:
            raise ValueError(f"dt must be at most 10 s (a sampled controller of this plant), got {self.dt!r}")
        steps = self.duration / self.dt
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ValueError(f"duration must be a whole number of samples of dt = {self.dt:g} s, got {self.duration!r} "
                             f"({steps:.4g} samples)")
        if steps < 2 - 1e-9:
            raise ValueError(f"duration must cover at least two samples ({2 * self.dt:g} s at dt = {self.dt:g} s), "
                             f"got {self.duration!r}")
        if steps > MAX_STEPS:
            raise ValueError(f"duration must be at most {MAX_STEPS} samples ({MAX_STEPS * self.dt:g} s), "
                             f"got {self.duration!r}")

    @property
    def n_steps(self) -> int:
        """Samples in a run."""
        return int(round(self.duration / self.dt))

    @classmethod
    def at(cls, scale: Scale, duration: float = 1500.0, **fields) -> LoopConfig:
        """Closed-loop settings at a scale: ``duration`` at the paper's, :meth:`Scale.seconds` of it otherwise.

        Parameters
        ----------
        scale : Scale
            :data:`quadtank.core.scales.PAPER` or :data:`quadtank.core.scales.FAST`.
        duration : float
            Simulated time at paper scale [s].
        **fields
            Other fields.

        Returns
        -------
        LoopConfig
            The settings.
        """
        if not isinstance(scale, Scale):
            raise ValueError(f"scale must be a quadtank.core.scales.Scale, got {type(scale).__name__}")
        return cls(duration=scale.seconds(duration), **fields)


@dataclass(frozen=True)
class PlantChange:
    """An unmeasured disturbance: from ``time`` on, the plant runs on ``params`` (a pump gain steps down, say)."""

    time: float  # when the plant changes [s]
    params: plant.QuadTankParams  # the plant from then on

    def __post_init__(self):
        non_negative(self.time, "time")
        if not isinstance(self.params, plant.QuadTankParams):
            raise ValueError(f"params must be a quadtank.plant.QuadTankParams, got {type(self.params).__name__}")


def nominal_params(params: plant.QuadTankParams) -> plant.QuadTankParams:
    r"""The nominal parameters of the setting ``params`` belongs to: what an estimator assumes of that plant.

    Parameters
    ----------
    params : QuadTankParams
        A plant, perhaps with changed parameters.

    Returns
    -------
    QuadTankParams
        The parameters of :func:`quadtank.data.setting.of` ``params``:
        :data:`quadtank.plant.MINIMUM_PHASE` or :data:`quadtank.plant.NONMINIMUM_PHASE`.
    """
    return setting.of(params).params


@dataclass(frozen=True)
class SimulatedPlant:
    """The plant a run simulates: its parameters, an unmeasured change during the run, and what the estimator assumes.

    The controller and the estimator keep their own models: a plant that is
    not the nominal one is a model mismatch. A run on tanks with a rim
    (``params.height``) must start below it, and its set-points must lie
    below it unless ``above_rim`` says the run studies a spill.
    """

    params: plant.QuadTankParams = plant.MINIMUM_PHASE  # the plant from t = 0
    change: PlantChange | None = None  # an unmeasured step in its parameters during the run
    estimator_params: plant.QuadTankParams | None = None  # the estimator's model; None: nominal_params(params)
    above_rim: bool = False  # set-points may lie at or above the rim: a study of what spilling does

    def __post_init__(self):
        for name in ("params", "estimator_params"):
            value = getattr(self, name)
            if (value is not None or name == "params") and not isinstance(value, plant.QuadTankParams):
                raise ValueError(f"{name} must be a quadtank.plant.QuadTankParams, got {type(value).__name__}")
        if not isinstance(self.above_rim, bool):
            raise ValueError(f"above_rim must be True or False, got {self.above_rim!r}")
        if self.change is not None and not isinstance(self.change, PlantChange):
            raise ValueError(f"change must be a quadtank.loop.simulator.PlantChange, got {type(self.change).__name__}")

    @property
    def estimator_model(self) -> plant.QuadTankParams:
        """The parameters the estimator assumes: ``estimator_params``, or the nominal plant of ``params``."""
        return nominal_params(self.params) if self.estimator_params is None else self.estimator_params

    def record(self) -> str:
        """The plant as a result stores it: its parameters and change, as sorted JSON."""
        record = {"params": dataclasses.asdict(self.params)}
        if self.change is not None:
            record["change"] = {"time": self.change.time, "params": dataclasses.asdict(self.change.params)}
        return json.dumps(record, sort_keys=True)


def run(controller: Controller, reference, config: LoopConfig = LoopConfig(), seed: int = 0,
        truth: SimulatedPlant = SimulatedPlant(), scenario: str = "", progress: bool | None = None,
        fused: bool = True) -> ClosedLoopResult:
    """Simulate ``controller`` against the nonlinear plant.

    Parameters
    ----------
    controller : Controller
        Anything with the members of :class:`quadtank.core.roles.Controller`.
    reference : callable
        ``r(t) -> (len(t), 2)`` set-points [cm] (see :mod:`quadtank.data.references`).
    config : LoopConfig
        Duration, period, noise, initial state, estimator and input range.
    seed : int
        Seed of every noise draw of the run.
    truth : SimulatedPlant
        The simulated plant, a change of it during the run, and the
        estimator's model (the nominal minimum-phase plant by default).
    scenario : str
        Name recorded with the result.
    progress : bool, optional
        Progress bar; on by default unless ``TQDM_DISABLE`` or fast mode is set.
    fused : bool
        Fuse each sample into one CasADi call when the controller offers a
        :class:`~quadtank.core.roles.Policy` and the estimator a CasADi update
        (the default); ``False`` takes the general path, one Python call
        per role.

    Returns
    -------
    ClosedLoopResult
        Every logged series of the run.
    """
    preview = _checked_request(controller, config, truth)
    n, dt = config.n_steps, config.dt
    change = truth.change
    rng = signals.make_rng(seed)
    noise_y = rng.normal(0.0, config.sigma_y, (n, 4)) if config.sigma_y > 0 else np.zeros((n, 4))
    noise_u = rng.normal(0.0, config.sigma_u, (n, 2)) if config.sigma_u > 0 else np.zeros((n, 2))
    r_grid = references.evaluate(reference, dt * np.arange(n + preview + 1))
    _check_rims(truth, config.h0, r_grid)
    step = plant.step_function(truth.params, dt)
    step_after = plant.step_function(change.params, dt) if change is not None else None
    k_change = int(np.ceil(change.time / dt - 1e-9)) if change is not None else n  # first sample on the new plant

    t = dt * np.arange(n)
    H = np.empty((n, 4)); Y = np.empty((n, 4)); X = np.empty((n, 4))  # noqa: E702
    U = np.empty((n, 2)); V = np.empty((n, 2))  # noqa: E702
    solve_time = np.empty(n); success = np.ones(n, dtype=bool); status = []  # noqa: E702
    h = np.asarray(config.h0, dtype=float).copy()
    u_prev = np.array(config.u0, dtype=float)  # inside the bounds: LoopConfig refuses it otherwise
    du_max = float(getattr(controller, "du_max", float("inf")))
    controller.reset(h, u_prev)
    show = not scales.progress_disabled() if progress is None else progress
    bar = tqdm(total=n, desc=f"{controller.name} {scenario}".strip(), unit="step", disable=not show, mininterval=1.0)
    start = time.perf_counter()
    y = np.maximum(h + noise_y[0], 0.0)
    estimator = estimation.make_estimator(config.estimator, y, dt, truth.estimator_model)  # starts at the first reading
    x = estimator.x.copy()
    policy = controller.policy(r_grid.shape[1]) if fused and hasattr(controller, "policy") else None
    policy = policy if hasattr(estimator, "casadi_update") else None
    if policy is not None:
        drive = _Drive(r_grid, noise_y, noise_u, preview, config, du_max)
        solve_time, success, status = _run_fused(policy, estimator, (step, step_after, k_change), (h, u_prev), drive,
                                                 (H, Y, X, U, V), bar)
    for k in range(n if policy is None else 0):
        if k:
            y = np.maximum(h + noise_y[k], 0.0)
            x = estimator.step(y, u_prev)
        d = checked_decision(controller, x, u_prev, r_grid[k: k + 1 + preview], config, du_max)
        u = d.u
        v = np.clip(u + noise_u[k], config.u_low, config.u_high)
        H[k], Y[k], X[k], U[k], V[k] = h, y, x, u, v
        solve_time[k] = d.solve_time
        success[k] = d.success
        status.append(d.status)
        h = np.asarray((step if k < k_change else step_after)(h, v)).ravel()
        u_prev = u
        if (k + 1) % 250 == 0 or k == n - 1:
            bar.update(k + 1 - bar.n)
    wall = time.perf_counter() - start
    bar.close()
    _check_diverged(H, t)
    return ClosedLoopResult(t, r_grid[:n, :2].copy(), H, Y, X, U, V, solve_time, success, np.array(status),
                            wall, controller.name, scenario, int(seed), dt, config.u_low, config.u_high, du_max,
                            plant=truth.record(), estimator=config.estimator,
                            formulation=str(getattr(controller, "formulation", "")))


def _check_diverged(H: np.ndarray, t: np.ndarray) -> None:
    """Refuse a run whose simulated levels overflowed or left every tank (its parameters are no plant's)."""
    bad = ~np.all(np.isfinite(H), axis=1) | (np.nan_to_num(H, nan=np.inf).max(axis=1) > LEVEL_MAX)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise ValueError(f"params: the simulated plant diverged at t = {t[k]:g} s (a level beyond {LEVEL_MAX:g} cm "
                         "or not finite): its parameters describe no tank")


def _checked_request(controller, config: LoopConfig, truth) -> int:
    """Every argument of :func:`run` checked before the run starts; returns the controller's preview [samples]."""
    if not isinstance(controller, Controller):
        raise ValueError(f"controller must have the members of quadtank.core.roles.Controller "
                         f"(name, dt, preview, du_max, reset, control), got {type(controller).__name__}")
    if not np.isclose(controller.dt, config.dt):
        raise ValueError(f"controller.dt ({controller.dt}) must equal config.dt ({config.dt})")
    if not isinstance(truth, SimulatedPlant):
        raise ValueError(f"truth must be a quadtank.loop.simulator.SimulatedPlant, got {type(truth).__name__}")
    n, dt, change = config.n_steps, config.dt, truth.change
    if change is not None and int(np.ceil(change.time / dt - 1e-9)) >= n:  # the sample it would first act on
        raise ValueError(f"change: at {change.time} s it comes after the run's last sample ({(n - 1) * dt:g} s): "
                         "it would be recorded but never applied")
    preview = controller.preview
    if isinstance(preview, bool) or not isinstance(preview, int | np.integer) or not 0 <= preview <= MAX_PREVIEW:
        raise ValueError(f"controller.preview must be a whole number of samples from 0 to {MAX_PREVIEW}, got {preview!r}")
    return int(preview)


def _check_rims(truth: SimulatedPlant, h0, r_grid: np.ndarray) -> None:
    """Refuse tanks whose rim is below the start, or below a set-point unless the request says it studies that."""
    for when, params in (("", truth.params), (" after the change", truth.change.params if truth.change else None)):
        if params is None or params.height is None:
            continue
        start = np.asarray(h0, dtype=float)
        if np.any(start > params.height):
            i = int(np.argmax(start > params.height))
            raise ValueError(f"h0: the loop starts above the tanks' rim{when} ({params.height:g} cm): "
                             f"h{i + 1} = {start[i]:g} cm")
        top = float(r_grid.max())
        if top >= params.height and not truth.above_rim:
            raise ValueError(f"reference: a set-point of {top:g} cm is at or above the tanks' rim{when} "
                             f"({params.height:g} cm): no level can reach it")


#: Status of a fused sample whose controller output broke a limit (codes after the policy's own).
LOOP_STATUS = ("non-finite input", "input outside the pump range", "move beyond the slew limit",
               "controller evaluation failed")


@dataclass(frozen=True)
class _Drive:
    """What every sample of a run reads besides the state: the references, both noises, the preview and the limits."""

    r_grid: np.ndarray  # the reference grid, one row per sample [cm]
    noise_y: np.ndarray  # sensor noise, (n, 4) [cm]
    noise_u: np.ndarray  # actuator noise, (n, 2) [V]
    preview: int  # reference samples ahead the controller reads [-]
    config: LoopConfig  # the loop's settings
    du_max: float  # the slew limit the controller promised [V]


def _run_fused(policy, estimator, plants, start, drive: _Drive, logs, bar):
    """Every sample as one CasADi call: sensor noise, estimator, policy, limit checks, actuator noise, plant.

    The same arithmetic as the general loop, in the same order, with the
    same checks: an output that is not finite, leaves the pump range or
    breaks the slew limit is counted and replaced by the last input.
    ``solve_time`` is the time of the whole sample's call, an upper bound on
    the controller's.
    """
    n = drive.noise_y.shape[0]
    k_change = plants[2]
    width = drive.r_grid.shape[1]
    n_window = (drive.preview + 1) * width
    functions, state, ne, nm = _fused_functions(policy, estimator, plants, drive.config, drive.du_max, n_window)
    start_carry = np.concatenate([start[0], state, start[1], policy.memory]).astype(float)
    carries = (start_carry, np.zeros(start_carry.size))
    inp = np.zeros(functions[0].numel_in(1))
    row = np.zeros(17)  # h, y, x, u, v (16) and the code
    buffers = _fused_buffers(functions, carries, inp, row)
    noise = np.hstack([drive.noise_y, drive.noise_u])
    flat = np.ascontiguousarray(drive.r_grid).ravel()
    windows = np.lib.stride_tricks.sliding_window_view(flat, n_window)[::width]  # row k: sample k's window (a view)
    log = np.empty((n, 17))
    solve_time = np.empty(n)
    perf = time.perf_counter
    chunk = 250  # samples per progress update; their per-sample inputs are assembled at once
    for begin in range(0, n, chunk):
        end = min(n, begin + chunk)
        rows = np.empty((end - begin, inp.size))
        rows[:, :6] = noise[begin:end]
        rows[:, 6:6 + n_window] = windows[begin:end]
        rows[:, -2] = np.arange(begin, end) >= k_change
        rows[:, -1] = 0.0
        if begin == 0:
            rows[0, -1] = 1.0
        for j in range(end - begin):
            k = begin + j
            (buffer, evaluate), (_, hold) = buffers[k & 1]
            inp[:] = rows[j]
            start = perf()
            try:
                if k == 0:
                    with silenced_stdout():  # a QP solver's banner on its first solve
                        evaluate()
                else:
                    evaluate()
                failed = buffer.ret() != 0
            except RuntimeError:  # a Python callback inside the graph raised
                failed = True
            if failed:  # the controller's output is not used
                hold()
            solve_time[k] = perf() - start
            log[k] = row
        bar.update(end - bar.n)
    final = carries[n & 1]
    H, Y, X, U, V = logs
    H[:], Y[:], X[:], U[:], V[:] = log[:, :4], log[:, 4:8], log[:, 8:12], log[:, 12:14], log[:, 14:16]
    raw = log[:, 16]
    policy.finish(final[6 + ne: 6 + ne + nm].copy())
    return solve_time, raw == 0, _status_texts(raw, policy)


def _fused_functions(policy, estimator, plants, config: LoopConfig, du_max: float, n_window: int) -> tuple:
    """The fused sample as CasADi functions (one that decides, one that holds), the estimator's state and sizes."""
    step, step_after, k_change = plants
    update, state = estimator.casadi_update()
    if policy.compiled:
        folder = cache.cache_dir() / "compiled"
        update, step = compiled_or_vm(update, folder), compiled_or_vm(step, folder)
        step_after = compiled_or_vm(step_after, folder) if step_after is not None else None
    ne, nm = state.size, np.asarray(policy.memory).size
    fun = policy.function
    if not isinstance(fun, ca.Function) or fun.n_in() != 1 or fun.n_out() != 1 \
            or fun.numel_in(0) != 6 + n_window + nm or fun.numel_out(0) != 3 + nm:
        raise ValueError(f"policy: its function must map one input of {6 + n_window + nm} entries (estimate, last "
                         f"input, reference window, memory) to one output of {3 + nm} (input, code, memory)")
    carry = ca.MX.sym("carry", 4 + ne + 2 + nm)
    per = ca.MX.sym("sample", 6 + n_window + 2)  # sensor and actuator noise, reference window, changed, first
    hk, s, up, mem = carry[:4], carry[4:4 + ne], carry[4 + ne:6 + ne], carry[6 + ne:]
    ny, nu, window, changed, first = per[:4], per[4:6], per[6:6 + n_window], per[-2], per[-1]
    y = ca.fmax(hk + ny, 0.0)
    s_new, x_new = update(s, y, up)
    x = ca.if_else(first, s[:4], x_new)
    s_new = ca.if_else(first, s, s_new)
    n_codes = len(policy.status)

    def sample(decide: bool, name: str):
        if decide:
            out = policy.function(ca.vertcat(x, up, window, mem))
            u, code, mem_new = out[:2], out[2], out[3:]
            finite = ca.mmin(ca.fabs(u) < ca.inf)
            in_range = ca.logic_and(ca.mmin(u >= config.u_low - OUTPUT_TOL), ca.mmin(u <= config.u_high + OUTPUT_TOL))
            slew = ca.mmin(ca.fabs(u - up) <= du_max + OUTPUT_TOL) if np.isfinite(du_max) else ca.MX(1)
            code = ca.if_else(finite, ca.if_else(in_range, ca.if_else(slew, code, n_codes + 2), n_codes + 1), n_codes)
            u = ca.if_else(code >= n_codes, up,
                           ca.if_else(code == 0, ca.fmin(ca.fmax(u, config.u_low), config.u_high), u))
        else:  # the policy's evaluation failed: hold the last input, keep its memory
            u, code, mem_new = up, ca.MX(n_codes + 3), mem
        v = ca.fmin(ca.fmax(u + nu, config.u_low), config.u_high)
        h_next = step(hk, v) if step_after is None else ca.if_else(changed, step_after(hk, v), step(hk, v))
        # (carry, sample) -> (the next carry, the logged h, y, x, u, v and the code)
        return ca.Function(name, [carry, per], [ca.vertcat(h_next, s_new, u, mem_new), ca.vertcat(hk, y, x, u, v, code)])

    return (sample(True, "fused_sample"), sample(False, "fused_hold")), state, ne, nm


def _fused_buffers(functions, carries, inp, row) -> list:
    """Each function's buffer on the arrays it reads and writes: ``[parity][decide, hold]``, kept alive with them.

    The carry goes back and forth between two arrays: the sample of an even k reads ``carries[0]`` and writes
    ``carries[1]``, an odd one the other way round, so nothing is copied from one sample to the next.
    """
    buffers = []
    for parity in (0, 1):
        pair = []
        for fun in functions:
            buffer, evaluate = fun.buffer()
            buffer.set_arg(0, memoryview(carries[parity]))
            buffer.set_arg(1, memoryview(inp))
            buffer.set_res(0, memoryview(carries[1 - parity]))
            buffer.set_res(1, memoryview(row))
            pair.append((buffer, evaluate))
        buffers.append(pair)
    return buffers


def _status_texts(raw, policy) -> list:
    """The status of every fused sample from its code: the policy's own, then the loop's (:data:`LOOP_STATUS`)."""
    texts = tuple(policy.status) + LOOP_STATUS
    known = np.isfinite(raw) & (raw == np.round(raw)) & (raw >= 0) & (raw < len(texts))
    return [texts[int(c)] if ok else "controller returned an unknown status code" for c, ok in zip(raw, known)]


def checked_decision(controller, h_est, u_prev, window, config: LoopConfig, du_max: float) -> Decision:
    """The controller's decision, or the held last input when it raised, failed or broke a limit.

    Parameters
    ----------
    controller : Controller
        The controller.
    h_est : numpy.ndarray
        The estimate it sees [cm].
    u_prev : numpy.ndarray
        The last input applied [V].
    window : numpy.ndarray
        The reference window, one row per sample from now [cm].
    config : LoopConfig
        The loop's input range.
    du_max : float
        The slew limit the controller promised [V]; inf for none.

    Returns
    -------
    Decision
        What the pumps may receive: the controller's input (clipped to the
        range), its own fallback (``success`` False), or ``u_prev`` with the
        reason in ``status``.
    """
    start = time.perf_counter()
    try:
        d = controller.control(h_est, u_prev, window)
        u = np.asarray(d.u, dtype=float).reshape(2)
    except Exception as exc:  # a controller that raises must not end the run or reach the plant
        return Decision(u_prev.copy(), False, f"controller raised {type(exc).__name__}: {exc}"[:200],
                        time.perf_counter() - start, 0)
    problem = None
    if not np.all(np.isfinite(u)):
        problem = "non-finite input"
    elif np.any(u < config.u_low - OUTPUT_TOL) or np.any(u > config.u_high + OUTPUT_TOL):
        problem = f"input {np.round(u, 6).tolist()} outside [{config.u_low:g}, {config.u_high:g}] V"
    elif np.isfinite(du_max) and np.any(np.abs(u - u_prev) > du_max + OUTPUT_TOL):
        problem = f"move {np.round(u - u_prev, 6).tolist()} beyond the slew limit {du_max:g} V"
    if problem:
        return Decision(u_prev.copy(), False, problem, d.solve_time, d.iterations)
    if not d.success:
        # the controller's own fallback (e.g. the NMPC's shifted plan) is within the limits: apply it, count it
        return Decision(u, False, d.status, d.solve_time, d.iterations)
    return Decision(np.clip(u, config.u_low, config.u_high), True, d.status, d.solve_time, d.iterations)
