"""Plants that are not the model: mismatch, a disturbance, offset-free control."""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import numpy as np

from quadtank import nmpc, plant
from quadtank.core.validate import non_negative, positive
from quadtank.data import references, setting
from quadtank.loop import results, simulator
from quadtank.studies import batch, stats
from quadtank.studies.runspec import RunSpec

__all__ = [
    "SCENARIO", "TAIL", "TOLERANCE", "Formulation", "FORMULATIONS", "mismatch_cases", "disturbance",
    "recovery_time", "run_study", "load_run", "compare_formulations",
]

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


#: The estimators the formulations are paired with (:data:`quadtank.data.setting.FORMULATION_ESTIMATORS`).
PAPER_FORMULATION = setting.FORMULATION_ESTIMATORS["paper"]
OFFSET_FREE_FORMULATION = setting.FORMULATION_ESTIMATORS["offset_free"]

#: The paper's NMPC with the plant EKF, and the offset-free NMPC with the EKF of integrating disturbances.
FORMULATIONS = (
    Formulation("paper", "paper formulation", nmpc.NMPCConfig(), PAPER_FORMULATION),
    Formulation("offset_free", "offset-free", nmpc.NMPCConfig(offset_free=True), OFFSET_FREE_FORMULATION),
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


def measure_runs(directory: str, controllers, seeds, before: float, change: simulator.PlantChange | None,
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


def pick_formulations(names, among: tuple = FORMULATIONS) -> tuple:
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


def run_study(fitted: dict | None, controllers, seeds=range(10), spec: RunSpec | None = None,
              cases: dict | None = None, n_jobs: int | None = None, progress: bool | None = None,
              formulations=None) -> dict:
    """Every case, formulation, controller and seed on the plateaus: offsets, recovery times and run counts.

    The offset of a run is :func:`quadtank.loop.results.steady_offset` over the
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
    spec : RunSpec, optional
        The study's request: the :data:`SCENARIO`, the loop (its estimator is
        each formulation's), the disturbance case's plant and step
        (:func:`disturbance` when ``change`` is None) and the DPID's gains.
        Its NMPC settings must be the default: each formulation sets its
        own. ``RunSpec(SCENARIO)`` by default.
    cases : dict, optional
        ``{name: (label, QuadTankParams)}``; :func:`mismatch_cases` by default.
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
    spec = _study_spec(spec)
    change, loop = spec.change, spec.loop
    cases = mismatch_cases() if cases is None else cases
    seeds = list(seeds)
    controllers = tuple(controllers)
    chosen = pick_formulations(formulations)
    hold = references.plateaus.hold
    runs, folders, ran, reused, wall = {}, {}, 0, 0, 0.0
    for form in chosen:
        lp = replace(loop, estimator=form.estimator)
        before = form.config.horizon * lp.dt
        per, folders[form.name] = {}, {}
        jobs = [(case, params, None) for case, (_, params) in cases.items()]
        jobs.append(("disturbance", spec.params, change))
        for case, params, step in jobs:
            each = replace(spec, loop=lp, config=form.config, params=params, change=step)
            out = batch.run_batch(each, fitted, controllers, seeds, n_jobs=n_jobs, progress=progress)
            ran, reused, wall = ran + out["ran"], reused + out["reused"], wall + out["wall_time"]
            per[case] = measure_runs(out["directory"], controllers, seeds, before, step, hold)
            folders[form.name][case] = out["directory"]
        runs[form.name] = per
    return {"cases": {k: label for k, (label, _) in cases.items()}, "change": change, "runs": runs,
            "directories": folders, "ran": ran, "reused": reused, "wall_time": wall, "seeds": seeds, "controllers": controllers}


def _study_spec(spec: RunSpec | None) -> RunSpec:
    """The study's request checked, its step filled in: the plateaus, the default NMPC settings, a plateau's loop."""
    spec = RunSpec(SCENARIO) if spec is None else spec
    if not isinstance(spec, RunSpec):
        raise ValueError(f"spec must be a quadtank.studies.runspec.RunSpec, got {type(spec).__name__}")
    if spec.scenario != SCENARIO:
        raise ValueError(f"spec: the study runs the scenario {SCENARIO!r}, got {spec.scenario!r}")
    if spec.config != nmpc.NMPCConfig():
        raise ValueError("spec: its NMPC settings must be the default; each formulation sets its own")
    hold = references.plateaus.hold
    if spec.loop.duration < hold:
        raise ValueError(f"loop: the run must cover at least one plateau ({hold:g} s), got {spec.loop.duration:g} s")
    return spec if spec.change is not None else replace(spec, change=disturbance())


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
        ``{(case, controller): quadtank.studies.stats.compare(first, second)}`` (``a_lower`` and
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
