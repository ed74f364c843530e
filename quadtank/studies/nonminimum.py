"""The non-minimum-phase plant in closed loop: the rim, the study, the horizon."""

from __future__ import annotations

from dataclasses import replace

from quadtank import nmpc, plant
from quadtank.controllers import pid
from quadtank.controllers.registry import make_controller
from quadtank.core.validate import positive
from quadtank.data import references, setting
from quadtank.loop import simulator
from quadtank.studies import batch
from quadtank.studies.robustness import OFFSET_FREE_FORMULATION, PAPER_FORMULATION, Formulation, measure_runs, pick_formulations
from quadtank.studies.runspec import RunSpec

__all__ = [
    "rim_runs", "STEADY_WEIGHT", "NONMINIMUM_SCENARIO", "NONMINIMUM_FORMULATIONS", "HORIZON_VARIANTS",
    "nonminimum_loop", "nonminimum_study", "horizon_study",
]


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
                                 truth=simulator.SimulatedPlant(params, above_rim=True), progress=False)
            for label, config in (("no limit", nmpc.NMPCConfig()), ("soft limit", limited))}


#: The weight of the steady-state term of the non-minimum-phase NMPC [1/cm^2]: 80 times the horizon's tracking
#: weight (500 per step over 25 steps), so that the held last move settles the levels on the set-point.
STEADY_WEIGHT = 1e6

#: The non-minimum-phase chapter's reference: the step cascade's set-points, each held 600 s.
NONMINIMUM_SCENARIO = "long_steps"

#: On the non-minimum-phase plant: the paper's NMPC, and the offset-free one with the steady-state term.
NONMINIMUM_FORMULATIONS = (
    Formulation("paper", "paper formulation", nmpc.NMPCConfig(), PAPER_FORMULATION),
    Formulation("offset_free", "offset-free, steady-state term",
                nmpc.NMPCConfig(offset_free=True, steady_weight=STEADY_WEIGHT), OFFSET_FREE_FORMULATION),
)


#: What the non-minimum-phase plant needs, one change at a time (:func:`horizon_study`).
HORIZON_VARIANTS = {
    "paper's NMPC": Formulation("paper", "paper", nmpc.NMPCConfig(), PAPER_FORMULATION),
    "paper's, 20 s horizon, 3 blocks of 5 s": Formulation(
        "paper-20", "paper, 20 s", nmpc.NMPCConfig(horizon=100, control_horizon=3, move_block=25), PAPER_FORMULATION),
    "offset-free": Formulation("offset_free", "offset-free", nmpc.NMPCConfig(offset_free=True), OFFSET_FREE_FORMULATION),
    "paper's + steady-state term": Formulation("paper-steady", "paper, steady-state term",
                                               nmpc.NMPCConfig(steady_weight=STEADY_WEIGHT), PAPER_FORMULATION),
    "offset-free + steady-state term": NONMINIMUM_FORMULATIONS[1],
}


def nonminimum_loop(duration: float | None = None, **fields) -> simulator.LoopConfig:
    """Closed-loop settings on the non-minimum-phase setting: started at rest at P+'s voltages.

    Parameters
    ----------
    duration : float, optional
        Simulated time [s]; the whole long-steps reference (3000 s) by default.
    **fields
        Other :class:`~quadtank.loop.simulator.LoopConfig` fields.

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
    (``pipeline.control_models(..., params=plant.NONMINIMUM_PHASE)``); the
    DPID is the crossed one of :func:`quadtank.controllers.pid.book_gains`. The offset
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
    chosen = pick_formulations(formulations, NONMINIMUM_FORMULATIONS)
    loop = nonminimum_loop() if loop is None else loop
    seeds, controllers = list(seeds), tuple(controllers)
    hold = references.scenario(NONMINIMUM_SCENARIO).hold
    if loop.duration < hold:
        raise ValueError(f"loop: the run must cover at least one step ({hold:g} s), got {loop.duration:g} s")
    params = plant.NONMINIMUM_PHASE
    runs, folders, ran, reused, wall = {}, {}, 0, 0, 0.0
    for form in chosen:
        lp = replace(loop, estimator=form.estimator)
        spec = RunSpec(NONMINIMUM_SCENARIO, loop=lp, config=form.config, params=params, gains=pid.book_gains(params))
        out = batch.run_batch(spec, fitted, controllers, seeds, n_jobs=n_jobs, progress=progress)
        ran, reused, wall = ran + out["ran"], reused + out["reused"], wall + out["wall_time"]
        runs[form.name] = {"nonminimum": measure_runs(out["directory"], controllers, seeds, form.config.horizon * lp.dt,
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
        spec = RunSpec(scenario, loop=lp, config=config, params=plant.NONMINIMUM_PHASE)
        res = batch.run_batch(spec, {controller: fitted[controller]}, (controller,), [seed], n_jobs=1, progress=progress)
        cell = measure_runs(res["directory"], (controller,), [seed], form.config.horizon * lp.dt, None, hold, scenario)
        out[label] = {k: v[0] for k, v in cell[controller].items()}
        out[label].update(horizon_s=form.config.horizon * lp.dt, wall_time=res["wall_time"])
    return out
