"""The book's controllers on plants that are not their models: the robustness and offset-free chapters' study.

The models were identified on the nominal plant; here the loop runs them on
a changed one, as a real rig differs from its data sheet:

- :func:`mismatch_cases`: the outlet areas, the pump gains or the valve
  splits changed, each way (plus the nominal plant);
- :func:`disturbance`: an unmeasured step in pump 1's gain during the run;
- :func:`rim_runs`: a rig whose tanks spill over at their rim, without and
  with the NMPC's soft upper-level limit;
- :func:`nonminimum_study` and :func:`horizon_study`: the non-minimum-phase
  setting end to end, on models identified on its own record
  (:func:`quadtank.pipeline.control_models` with ``params``).

:func:`run_study` runs every case for every controller and seed, with the
paper's formulation and with the offset-free one (:data:`FORMULATIONS`), as
:func:`quadtank.batch.run_batch` batches (resumable, keyed by the plant and
the formulation), and measures each run's steady-state offset
(:func:`quadtank.results.steady_offset`) and, after the disturbance, its
recovery time (:func:`recovery_time`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import numpy as np

from . import batch, nmpc, pid, plant, references, results, setting, simulator, stats
from ._checks import non_negative, positive
from .controllers import make_controller

__all__ = ["compare_formulations", "FORMULATIONS", "Formulation", "mismatch_cases", "disturbance", "recovery_time",
           "run_study", "load_run", "rim_runs",
           "SCENARIO", "TAIL", "TOLERANCE", "NONMINIMUM_FORMULATIONS", "NONMINIMUM_SCENARIO", "STEADY_WEIGHT",
           "HORIZON_VARIANTS", "nonminimum_loop", "nonminimum_study", "horizon_study"]

#: The reference of the study: ten set-point pairs held 150 s each.
SCENARIO = "plateaus"
#: Window of the steady-state offset, per plateau [s].
TAIL = 50.0
#: Band the levels must return to after the disturbance [cm].
TOLERANCE = 0.05


@dataclass(frozen=True)
class Formulation:
    """An NMPC formulation and the estimator it is paired with."""

    name: str  # key in tables and findings
    label: str  # row label
    config: nmpc.NMPCConfig  # NMPC settings (the DPID takes only its bounds and slew limit)
    estimator: str  # the loop's estimator


#: The estimators the formulations are paired with (:data:`quadtank.setting.FORMULATION_ESTIMATORS`).
_PAPER, _OFFSET_FREE = setting.FORMULATION_ESTIMATORS["paper"], setting.FORMULATION_ESTIMATORS["offset_free"]

#: The paper's NMPC with the plant EKF, and the offset-free NMPC with the EKF of integrating disturbances.
FORMULATIONS = (
    Formulation("paper", "paper formulation", nmpc.NMPCConfig(), _PAPER),
    Formulation("offset_free", "offset-free", nmpc.NMPCConfig(offset_free=True), _OFFSET_FREE),
)


def mismatch_cases(size: float = 0.10, gamma: float = 0.05) -> dict:
    """The nominal plant and six changed ones: outlets, pump gains and valve splits, each way.

    Parameters
    ----------
    size : float
        Relative change of the outlet areas a1..a4 and of the pump gains k1, k2 [-].
    gamma : float
        Change of both valve splits [-].

    Returns
    -------
    dict
        ``{name: (label, QuadTankParams)}``, the nominal plant first.
    """
    size, gamma = positive(size, "size"), positive(gamma, "gamma")
    if size >= 1.0:
        raise ValueError(f"size must be below 1 (a relative change), got {size!r}")
    P = plant.MINIMUM_PHASE
    cases = {"nominal": ("nominal plant", P)}
    for sign, word in ((1, "+"), (-1, "-")):
        f = 1.0 + sign * size
        cases[f"outlets{word}"] = (f"outlets a1..a4 {word}{size:.0%}",
                                   replace(P, a1=P.a1 * f, a2=P.a2 * f, a3=P.a3 * f, a4=P.a4 * f))
        cases[f"pumps{word}"] = (f"pump gains k1, k2 {word}{size:.0%}", replace(P, k1=P.k1 * f, k2=P.k2 * f))
        cases[f"valves{word}"] = (f"valve splits {word}{gamma:g}",
                                  replace(P, gamma1=P.gamma1 + sign * gamma, gamma2=P.gamma2 + sign * gamma))
    order = ("nominal", "outlets+", "outlets-", "pumps+", "pumps-", "valves+", "valves-")
    return {k: cases[k] for k in order}


def disturbance(time: float = 675.0, size: float = 0.10) -> simulator.PlantChange:
    """Pump 1 loses ``size`` of its gain at ``time``: an unmeasured input disturbance.

    Parameters
    ----------
    time : float
        When it happens [s]; by default the middle of the fifth plateau.
    size : float
        Relative loss of k1 [-].

    Returns
    -------
    PlantChange
        The change.
    """
    size = positive(size, "size")
    if size >= 1.0:
        raise ValueError(f"size must be below 1 (a relative change), got {size!r}")
    P = plant.MINIMUM_PHASE
    return simulator.PlantChange(non_negative(time, "time"), replace(P, k1=P.k1 * (1.0 - size)))


def recovery_time(result: results.ClosedLoopResult, start: float, until: float, tolerance: float = TOLERANCE,
                  smooth: float = 10.0, settle: float = 20.0) -> float:
    """Seconds from ``start`` until both levels are back within ``tolerance`` of the set-point and stay there.

    The error :math:`|r - h|` of each tank is averaged over a trailing
    window of ``smooth`` seconds (the sensor and actuator noise alone move
    the levels by a few hundredths). Once the larger of the two has left the
    band, the recovery time is when it is back inside and then stays there
    for ``settle`` seconds (a later excursion of the noise does not undo it);
    if it never leaves the band, the recovery time is 0.

    Parameters
    ----------
    result : ClosedLoopResult
        The run.
    start : float
        When the disturbance happened [s].
    until : float
        End of the stretch looked at [s] (before the set-point changes).
    tolerance : float
        Band [cm].
    smooth : float
        Averaging window [s].
    settle : float
        How long the error must stay in the band [s].

    Returns
    -------
    float
        The recovery time [s]; ``inf`` if the levels do not settle in the band before ``until``.
    """
    tolerance, smooth, settle = positive(tolerance, "tolerance"), positive(smooth, "smooth"), positive(settle, "settle")
    if not until > start:
        raise ValueError(f"until must come after start, got {until!r} <= {start!r}")
    k = max(1, int(round(smooth / result.dt)))
    err = np.abs(result.r[:, :2] - result.h[:, :2])
    csum = np.vstack([np.zeros((1, 2)), np.cumsum(err, axis=0)])
    mean = np.full(err.shape, np.inf)
    mean[k - 1:] = (csum[k:] - csum[:-k]) / k  # trailing means
    keep = (result.t >= start - 1e-9) & (result.t < until - 1e-9)
    t, worst = result.t[keep], mean[keep].max(axis=1)
    if worst.size == 0:
        return float("inf")
    if np.all(worst <= tolerance):
        return 0.0
    m = max(1, int(round(settle / result.dt)))
    inside = worst <= tolerance
    run = np.convolve(inside.astype(int), np.ones(m, dtype=int), mode="valid") == m  # run[i]: inside for m samples
    first_out = int(np.argmax(~inside))  # the disturbance's excursion begins here
    candidates = np.flatnonzero(run[first_out:]) + first_out
    return float(t[candidates[0]] - start) if candidates.size else float("inf")


def _measure(directory: str, controllers, seeds, before: float, change: simulator.PlantChange | None,
             hold: float, scenario: str = SCENARIO) -> dict:
    """Offsets (and recovery times) of the stored runs of one batch."""
    out = {}
    for name in controllers:
        offset, literal, recovery, failures, violation, rmse = [], [], [], [], [], []
        for seed in seeds:
            res = results.load(os.path.join(directory, batch.run_name(scenario, name, seed)))
            rmse.append(results.performance(res)["rmse"])
            offset.append(results.steady_offset(res, hold, TAIL, before=before)["offset"])
            literal.append(results.steady_offset(res, hold, TAIL)["offset"])
            failures.append(res.failures)
            violation.append(max(results.constraint_violation(res).values()))
            if change is not None:
                end = (np.floor(change.time / hold) + 1) * hold - before
                recovery.append(recovery_time(res, change.time, end))
        out[name] = {"offset": offset, "offset_last": literal, "failures": failures, "violation": violation, "rmse": rmse}
        if change is not None:
            out[name]["recovery"] = recovery
    return out


def _formulations(names, among: tuple = FORMULATIONS) -> tuple:
    """The formulations of ``among`` named by ``names`` (all for None), in their order there; checked."""
    known = [form.name for form in among]
    if names is None:
        return among
    if isinstance(names, str):
        names = (names,)
    try:
        names = list(names)
    except TypeError:
        raise ValueError(f"formulations must be a sequence of names from {known}, got {names!r}") from None
    wrong = [n for n in names if n not in known]
    if not names or wrong or len(set(names)) != len(names):
        raise ValueError(f"formulations must name each of {known} at most once, and one at least, got {names!r}")
    return tuple(form for form in among if form.name in names)


def run_study(fitted: dict | None, controllers, seeds=range(10), loop: simulator.LoopConfig = simulator.LoopConfig(),
              cases: dict | None = None, change: simulator.PlantChange | None = None, n_jobs: int | None = None,
              progress: bool | None = None, formulations=None) -> dict:
    """Every case, formulation, controller and seed on the plateaus: offsets, recovery times and run counts.

    The offset of a run is :func:`quadtank.results.steady_offset` over the
    last 50 s of each plateau that end before the NMPC sees the next
    set-point (its horizon, 5 s with Table IV's), so that the anticipation
    of the next step is not counted as offset; ``offset_last`` is the same
    over the plateau's very last 50 s.

    Parameters
    ----------
    fitted : dict or None
        Models by name (for the NMPCs).
    controllers : sequence of str
        Controller names.
    seeds : iterable of int
        Noise seeds.
    loop : LoopConfig
        Closed-loop settings; the estimator is each formulation's.
    cases : dict, optional
        ``{name: (label, QuadTankParams)}``; :func:`mismatch_cases` by default.
    change : PlantChange, optional
        The disturbance case (on the nominal plant); :func:`disturbance` by default.
    n_jobs : int, optional
        Parallel workers of every batch.
    progress : bool, optional
        Progress bars.
    formulations : sequence of str, optional
        Names of the :data:`FORMULATIONS` to run, in their order there
        (all by default). A study of one formulation and then of all
        reads the first one's runs back from their batches.

    Returns
    -------
    dict
        ``{"cases": {name: label}, "change": PlantChange, "runs": {formulation: {case or "disturbance":
        {controller: {"offset": [...], "offset_last": [...], "failures": [...], "violation": [...],
        ["recovery": [...]]}}}}, "directories": {formulation: {case: folder}}, "ran", "reused", "wall_time",
        "seeds", "controllers"}``; one value per seed in every list.
    """
    cases = mismatch_cases() if cases is None else cases
    change = disturbance() if change is None else change
    seeds = list(seeds)
    controllers = tuple(controllers)
    chosen = _formulations(formulations)
    hold = references.plateaus.hold
    if loop.duration < hold:
        raise ValueError(f"loop: the run must cover at least one plateau ({hold:g} s), got {loop.duration:g} s")
    runs, folders, ran, reused, wall = {}, {}, 0, 0, 0.0
    for form in chosen:
        lp = replace(loop, estimator=form.estimator)
        before = form.config.horizon * lp.dt
        per, folders[form.name] = {}, {}
        jobs = [(case, params, None) for case, (_, params) in cases.items()]
        jobs.append(("disturbance", plant.MINIMUM_PHASE, change))
        for case, params, step in jobs:
            out = batch.run_batch(SCENARIO, fitted, controllers, seeds, loop=lp, config=form.config, n_jobs=n_jobs,
                                  progress=progress, params=params, change=step)
            ran, reused, wall = ran + out["ran"], reused + out["reused"], wall + out["wall_time"]
            per[case] = _measure(out["directory"], controllers, seeds, before, step, hold)
            folders[form.name][case] = out["directory"]
        runs[form.name] = per
    return {"cases": {k: label for k, (label, _) in cases.items()}, "change": change, "runs": runs,
            "directories": folders, "ran": ran, "reused": reused, "wall_time": wall, "seeds": seeds, "controllers": controllers}


def load_run(study: dict, formulation: str, case: str, controller: str, seed: int = 0) -> results.ClosedLoopResult:
    """One stored run of a study, read back from its batch folder.

    Parameters
    ----------
    study : dict
        :func:`run_study`.
    formulation : str
        ``"paper"`` or ``"offset_free"``.
    case : str
        A plant of the study, or ``"disturbance"``.
    controller : str
        A controller of the study.
    seed : int
        One of the study's seeds.

    Returns
    -------
    ClosedLoopResult
        The run.
    """
    folders = study["directories"]
    if formulation not in folders:
        raise ValueError(f"formulation must be one of {tuple(folders)}, got {formulation!r}")
    if case not in folders[formulation]:
        raise ValueError(f"case must be one of {tuple(folders[formulation])}, got {case!r}")
    if controller not in study["controllers"]:
        raise ValueError(f"controller must be one of {study['controllers']}, got {controller!r}")
    if seed not in study["seeds"]:
        raise ValueError(f"seed must be one of the study's seeds {study['seeds']}, got {seed!r}")
    return results.load(os.path.join(folders[formulation][case], batch.run_name(SCENARIO, controller, seed)))


def rim_runs(fitted: dict, controller: str, reference, params: plant.QuadTankParams, level_max: float,
             loop: simulator.LoopConfig = simulator.LoopConfig(), seed: int = 0) -> dict:
    """One NMPC on a rig with a rim, without and with the soft upper-level limit.

    Parameters
    ----------
    fitted : dict
        Models by name.
    controller : str
        An NMPC's name.
    reference : callable
        Set-points (one above the rim, to see what happens).
    params : QuadTankParams
        The rig; its ``height`` must be set.
    level_max : float
        The NMPC's soft limit [cm].
    loop : LoopConfig
        Closed-loop settings (the duration should cover the reference).
    seed : int
        Noise seed.

    Returns
    -------
    dict
        ``{"no limit": ClosedLoopResult, "soft limit": ClosedLoopResult}``.
    """
    if params.height is None:
        raise ValueError("params: the rig needs a height (QuadTankParams(height=...)) for a rim to spill over")
    limited = nmpc.NMPCConfig(level_max=positive(level_max, "level_max"))
    return {label: simulator.run(make_controller(controller, fitted, config, loop.dt), reference, loop, seed=seed,
                                 params=params, progress=False)
            for label, config in (("no limit", nmpc.NMPCConfig()), ("soft limit", limited))}


#: The weight of the steady-state term of the non-minimum-phase NMPC [1/cm^2]: 80 times the horizon's tracking
#: weight (500 per step over 25 steps), so that the held last move settles the levels on the set-point.
STEADY_WEIGHT = 1e6
#: The non-minimum-phase chapter's reference: the step cascade's set-points, each held 600 s.
NONMINIMUM_SCENARIO = "long_steps"

#: On the non-minimum-phase plant: the paper's NMPC, and the offset-free one with the steady-state term.
NONMINIMUM_FORMULATIONS = (
    Formulation("paper", "paper formulation", nmpc.NMPCConfig(), _PAPER),
    Formulation("offset_free", "offset-free, steady-state term",
                nmpc.NMPCConfig(offset_free=True, steady_weight=STEADY_WEIGHT), _OFFSET_FREE),
)


#: What the non-minimum-phase plant needs, one change at a time (:func:`horizon_study`).
HORIZON_VARIANTS = {
    "paper's NMPC": Formulation("paper", "paper", nmpc.NMPCConfig(), _PAPER),
    "paper's, 20 s horizon, 3 blocks of 5 s": Formulation(
        "paper-20", "paper, 20 s", nmpc.NMPCConfig(horizon=100, control_horizon=3, move_block=25), _PAPER),
    "offset-free": Formulation("offset_free", "offset-free", nmpc.NMPCConfig(offset_free=True), _OFFSET_FREE),
    "paper's + steady-state term": Formulation("paper-steady", "paper, steady-state term",
                                               nmpc.NMPCConfig(steady_weight=STEADY_WEIGHT), _PAPER),
    "offset-free + steady-state term": NONMINIMUM_FORMULATIONS[1],
}


def nonminimum_loop(duration: float | None = None, **fields) -> simulator.LoopConfig:
    """Closed-loop settings on the non-minimum-phase setting: started at rest at P+'s voltages.

    Parameters
    ----------
    duration : float, optional
        Simulated time [s]; the whole long-steps reference (3000 s) by default.
    **fields
        Other :class:`~quadtank.simulator.LoopConfig` fields.

    Returns
    -------
    LoopConfig
        The settings.
    """
    ref = references.scenario(NONMINIMUM_SCENARIO)
    duration = ref.hold * len(ref.levels) if duration is None else duration
    s = setting.NONMINIMUM_PHASE
    return simulator.LoopConfig(duration=duration, h0=s.loop_h0, u0=s.point.v, **fields)


def nonminimum_study(fitted: dict | None, controllers, seeds=range(10), loop: simulator.LoopConfig | None = None,
                     n_jobs: int | None = None, progress: bool | None = None, formulations=None) -> dict:
    """Every controller and seed on the non-minimum-phase plant, both formulations of
    :data:`NONMINIMUM_FORMULATIONS`, on the long steps.

    The models must be the non-minimum-phase record's
    (``pipeline.control_models(..., params=plant.NON_MINIMUM_PHASE)``); the
    DPID is the crossed one of :func:`quadtank.pid.book_gains`. The offset
    is measured as in :func:`run_study`, per 600 s step.

    Parameters
    ----------
    fitted : dict or None
        Models by name (for the NMPCs).
    controllers : sequence of str
        Controller names.
    seeds : iterable of int
        Noise seeds.
    loop : LoopConfig, optional
        Closed-loop settings (:func:`nonminimum_loop` by default); the estimator is each formulation's.
    n_jobs : int, optional
        Parallel workers of every batch.
    progress : bool, optional
        Progress bars.
    formulations : sequence of str, optional
        The names of the :data:`NONMINIMUM_FORMULATIONS` to run (all by
        default), as for :func:`run_study`: a study of one formulation and
        then of both runs the first one's batches once.

    Returns
    -------
    dict
        As :func:`run_study`, with the one case ``"nonminimum"`` and no disturbance.
    """
    chosen = _formulations(formulations, NONMINIMUM_FORMULATIONS)
    loop = nonminimum_loop() if loop is None else loop
    seeds, controllers = list(seeds), tuple(controllers)
    hold = references.scenario(NONMINIMUM_SCENARIO).hold
    if loop.duration < hold:
        raise ValueError(f"loop: the run must cover at least one step ({hold:g} s), got {loop.duration:g} s")
    params = plant.NON_MINIMUM_PHASE
    runs, folders, ran, reused, wall = {}, {}, 0, 0, 0.0
    for form in chosen:
        lp = replace(loop, estimator=form.estimator)
        out = batch.run_batch(NONMINIMUM_SCENARIO, fitted, controllers, seeds, loop=lp, config=form.config,
                              n_jobs=n_jobs, progress=progress, params=params, gains=pid.book_gains(params))
        ran, reused, wall = ran + out["ran"], reused + out["reused"], wall + out["wall_time"]
        runs[form.name] = {"nonminimum": _measure(out["directory"], controllers, seeds, form.config.horizon * lp.dt,
                                                  None, hold, NONMINIMUM_SCENARIO)}
        folders[form.name] = {"nonminimum": out["directory"]}
    return {"cases": {"nonminimum": "non-minimum-phase plant"}, "change": None, "runs": runs, "directories": folders,
            "ran": ran, "reused": reused, "wall_time": wall, "seeds": seeds, "controllers": controllers,
            "scenario": NONMINIMUM_SCENARIO}


def horizon_study(fitted: dict, controller: str, variants: dict, scenario: str = NONMINIMUM_SCENARIO,
                  loop: simulator.LoopConfig | None = None, seed: int = 0, progress: bool | None = None) -> dict:
    """One NMPC on the non-minimum-phase plant under several settings: what horizon and tuning it needs.

    Each variant is a one-run batch (stored and resumable).

    Parameters
    ----------
    fitted : dict
        Models by name.
    controller : str
        The NMPC (the oracle, say).
    variants : dict
        ``{label: Formulation}``: the NMPC settings and the estimator of each.
    scenario : str
        The reference (the long steps by default).
    loop : LoopConfig, optional
        Closed-loop settings (:func:`nonminimum_loop` for the whole reference by default).
    seed : int
        Noise seed.
    progress : bool, optional
        Progress bars.

    Returns
    -------
    dict
        ``{label: {"offset", "offset_last", "rmse", "failures", "violation", "horizon_s", "wall_time"}}``.
    """
    ref = references.scenario(scenario)
    hold = getattr(ref, "hold", None)
    if hold is None:
        raise ValueError(f"scenario: {scenario!r} is not a staircase of set-points")
    loop = nonminimum_loop(ref.hold * len(ref.levels)) if loop is None else loop
    if not variants:
        raise ValueError("variants must hold at least one formulation")
    if controller not in (fitted or {}):
        raise ValueError(f"controller: fitted holds no {controller!r} model")
    out = {}
    for label, form in variants.items():
        if not isinstance(form, Formulation):
            raise ValueError(f"variants[{label!r}] must be a Formulation, got {type(form).__name__}")
        lp = replace(loop, estimator=form.estimator)
        # one run per variant: compiling its NMPC (a 100-step horizon, say) would cost more than the run
        config = replace(form.config, jit=False) if form.config.jit is None else form.config
        res = batch.run_batch(scenario, {controller: fitted[controller]}, (controller,), [seed], loop=lp,
                              config=config, n_jobs=1, progress=progress, params=plant.NON_MINIMUM_PHASE)
        cell = _measure(res["directory"], (controller,), [seed], form.config.horizon * lp.dt, None, hold, scenario)
        out[label] = {k: v[0] for k, v in cell[controller].items()}
        out[label].update(horizon_s=form.config.horizon * lp.dt, wall_time=res["wall_time"])
    return out


def compare_formulations(study: dict, cases=None, first: str = "offset_free", second: str = "paper",
                         alpha: float = 0.01) -> dict:
    """Two formulations of a study compared on the steady-state offsets, per plant and controller.

    Parameters
    ----------
    study : dict
        :func:`run_study` or :func:`nonminimum_study`.
    cases : sequence of str, optional
        Plants compared; by default every case of the study and, when it has
        one, the disturbance run.
    first, second : str
        The formulations.
    alpha : float
        Level of the Welch and Mann-Whitney tests.

    Returns
    -------
    dict
        ``{(case, controller): quadtank.stats.compare(first, second)}`` (``a_lower`` and
        ``a_higher`` give the verdict at level ``alpha``).
    """
    a, b = study["runs"][first], study["runs"][second]
    if cases is None:
        cases = [c for c in (*study["cases"], "disturbance") if c in a]
    for c in cases:
        if c not in a or c not in b:
            raise ValueError(f"cases: {c!r} is not a case of the study (it has {sorted(a)})")
    return {(c, n): stats.compare(a[c][n]["offset"], b[c][n]["offset"], alpha)
            for c in cases for n in study["controllers"]}
