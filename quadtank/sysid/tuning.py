"""Hyperparameter studies with Optuna (Section V-C, Table II), and the DPID sweep."""

from __future__ import annotations

import sys
from dataclasses import asdict, replace

import numpy as np
import optuna

from quadtank import koopman, nmpc, plant
from quadtank.controllers import pid
from quadtank.core import cache
from quadtank.core.hashing import content_hash
from quadtank.core.validate import positive
from quadtank.data import dataset
from quadtank.loop import results, simulator
from quadtank.models import evaluation, pinn
from quadtank.sysid.experiment import DEFAULT_KOOPMAN, KoopmanConfig, Setup
from quadtank.sysid.storage import StudySettings, name_of_study, open_study, run_trials, sole_creator, unique_trial

__all__ = [
    "TUNING_SPLIT", "PENALTY", "KOOPMAN_SPACES", "tune_koopman", "tune_pinn", "summary", "koopman_config",
    "pinn_config", "tune_dpid",
]

#: Fraction of the training window used for fitting inside a study.
TUNING_SPLIT = 0.8

#: Objective value of a candidate whose free run diverges [cm].
PENALTY = 100.0

#: Search spaces of :func:`tune_koopman`: Table II's (RBFs, bandwidth, penalty) and one with the dictionary as well.
KOOPMAN_SPACES = ("paper", "dictionary")

#: Points per input of the grid on which ``space="dictionary"`` checks the spectral radius (0.5 V apart) [-].
STABILITY_GRID = 13


def _windows(data: dataset.IdentificationData, h_est, stride: int):
    """The fitting part of the training window and the scored rest, on the model's grid."""
    t_fit = data.t[0] + TUNING_SPLIT * (data.split - data.t[0])
    a, b = data.index(t_fit), data.index(data.split)
    h_est = np.asarray(h_est, dtype=float)
    grid = evaluation.on_grid(data.window(data.t[a], data.t[b]), h_est[a: b + 1], stride)
    return h_est[: a + 1], data.v[:a], grid


def _settings(settings) -> StudySettings:
    if not isinstance(settings, StudySettings):
        raise ValueError(f"settings must be a quadtank.sysid.storage.StudySettings, got {type(settings).__name__}")
    return settings


def _objective_value(model, grid: evaluation.Grid) -> float:
    _, scores = evaluation.holdout(model, grid, grid.t[0])
    values = [min(s["rmse"], PENALTY) for s in scores.values()]
    return float(np.mean(values))


def tune_koopman(data: dataset.IdentificationData, h_est, n_trials: int = 60, setup: Setup = Setup(),
                 settings: StudySettings = StudySettings(), progress: bool = False, space: str = "paper") -> optuna.Study:
    """Tune ``m``, ``sigma`` and ``alpha`` of the bilinear Koopman model (and its dictionary).

    The first trial of a new study is Table II (8 centres, sigma = 20,
    alpha = 8.8e-7), so the study shows how the paper's setting ranks.
    ``space="paper"`` tunes 2-16 RBFs on the paper's elementwise
    observables. ``space="dictionary"`` tunes the elementwise families as
    well (``families``), allows no RBF (``m = 0``, when ``sigma`` is not
    asked for) and requires stability: a candidate whose worst spectral
    radius over the input box [0, 6]^2 (on a grid 0.5 V apart) is 1 or more
    has :data:`PENALTY` added to its score, which ranks it behind every
    stable one. Its trials record ``worst_spectral_radius``.

    Parameters
    ----------
    data : IdentificationData
        The record; only its training window is used.
    h_est : array_like, shape (n, 4)
        Level estimates [cm].
    n_trials : int
        Completed trials the study should hold.
    setup : Setup
        Stride and centre seed.
    settings : StudySettings
        Where the study lives (a SQLite file in the cache by default), its
        name, the sampler's seed and the parallel trials, which share the
        process's compute threads (``$QUADTANK_THREADS``, else its cores)
        evenly, at least one each.
    progress : bool
        Optuna's progress bar.
    space : {"paper", "dictionary"}
        The search space (:data:`KOOPMAN_SPACES`).

    Returns
    -------
    optuna.Study
        The study.
    """
    settings = _settings(settings)
    if space not in KOOPMAN_SPACES:
        raise ValueError(f"space must be one of {KOOPMAN_SPACES}, got {space!r}")
    h_fit, u_fit, grid = _windows(data, h_est, setup.stride)
    wide = space == "dictionary"
    key = content_hash(h_fit, u_fit, grid.h_est, kind="koopman", stride=setup.stride, seed=setup.koopman.centres_seed,
                       code=cache.code_fingerprint("sysid.tuning"), **({"space": space} if wide else {}))
    first = {"m": koopman.PAPER_M, "sigma": koopman.PAPER_SIGMA, "alpha": koopman.PAPER_ALPHA}

    def objective(trial):
        families = trial.suggest_categorical("families", sorted(koopman.FAMILY_SETS)) if wide else "paper"
        m = trial.suggest_int("m", 0 if wide else 2, 16)
        sigma = trial.suggest_float("sigma", 1.0, 200.0, log=True) if m else koopman.PAPER_SIGMA
        cfg = KoopmanConfig(m=m, sigma=sigma, alpha=trial.suggest_float("alpha", 1e-10, 1e-1, log=True),
                            centres_seed=setup.koopman.centres_seed, families=families)
        unique_trial(study, trial, settings.seed)
        model = koopman.fit_bilinear(h_fit, u_fit, cfg.dictionary(h_fit), cfg.alpha, data.dt, setup.stride,
                                     output_regressor=cfg.output_regressor())
        trial.set_user_attr("spectral_radius", koopman.spectral_radius(model.A))
        value = _objective_value(model, grid)
        if wide:
            worst = koopman.worst_spectral_radius(model, n=STABILITY_GRID)[0]
            trial.set_user_attr("worst_spectral_radius", worst)
            if worst >= 1.0:  # ranked behind every stable candidate, yet still by its score
                value += PENALTY
        return value

    with sole_creator(settings.storage, name_of_study("koopman", key, settings.study_name)):
        study, heartbeat = open_study("koopman", key, settings.storage, settings.seed, settings.study_name,
                                  {"families": "paper", **first} if wide else first)
        return run_trials(study, heartbeat, objective, n_trials, settings.n_jobs, progress)


def tune_pinn(data: dataset.IdentificationData, h_est, n_trials: int = 12, setup: Setup = Setup(),
              adam_epochs: int = 400, lbfgs_iterations: int = 100, settings: StudySettings = StudySettings(),
              progress: bool = False) -> optuna.Study:
    """Tune depth, width, learning rate and loss weights of the PINN on a short schedule.

    The first trial of a new study is Table II's architecture (4 x 48) with
    the package's default learning rate and weights.

    Parameters
    ----------
    data : IdentificationData
        The record; only its training window is used.
    h_est : array_like, shape (n, 4)
        Level estimates [cm].
    n_trials : int
        Completed trials the study should hold.
    setup : Setup
        Stride, base PINN settings and plant parameters of the residual.
    adam_epochs, lbfgs_iterations : int
        The short schedule of every trial.
    settings : StudySettings
        Where the study lives (a SQLite file in the cache by default), its
        name, the sampler's seed and the parallel trials, which share the
        process's compute threads (``$QUADTANK_THREADS``, else its cores)
        evenly, at least one each.
    progress : bool
        Optuna's progress bar.

    Returns
    -------
    optuna.Study
        The study.
    """
    settings = _settings(settings)
    h_fit, u_fit, grid = _windows(data, h_est, setup.stride)
    key = content_hash(h_fit, u_fit, grid.h_est, kind="pinn", stride=setup.stride, adam=adam_epochs,
                       lbfgs=lbfgs_iterations, base=asdict(setup.pinn), code=cache.code_fingerprint("sysid.tuning"))
    base = setup.pinn

    def objective(trial):
        cfg = replace(base, hidden_layers=trial.suggest_int("hidden_layers", 2, 5),
                      width=trial.suggest_int("width", 16, 64, step=16),
                      learning_rate=trial.suggest_float("learning_rate", 1e-4, 1e-2, log=True),
                      w_phys=trial.suggest_float("w_phys", 1e-2, 1e2, log=True),
                      w_ic=trial.suggest_float("w_ic", 1e-3, 1.0, log=True),
                      adam_epochs=adam_epochs, lbfgs_iterations=lbfgs_iterations)
        unique_trial(study, trial, settings.seed)
        model = pinn.train(h_fit, u_fit, data.dt, setup.stride, cfg, setup.params, progress=False)
        return _objective_value(model, grid)

    with sole_creator(settings.storage, name_of_study("pinn", key, settings.study_name)):
        study, heartbeat = open_study("pinn", key, settings.storage, settings.seed, settings.study_name,
                                  {"hidden_layers": base.hidden_layers, "width": base.width,
                                   "learning_rate": base.learning_rate, "w_phys": base.w_phys, "w_ic": base.w_ic})
        return run_trials(study, heartbeat, objective, n_trials, settings.n_jobs, progress)


def summary(study: optuna.Study) -> dict:
    """How a study went: its first and best objective, its trial count and how many trials were penalised.

    Parameters
    ----------
    study : optuna.Study
        A study of :func:`tune_koopman` or :func:`tune_pinn`.

    Returns
    -------
    dict
        ``first`` (the first finished trial's) and ``best`` (objective values), ``n`` (complete trials:
        not the ones pruned without work because the study already had its
        trials or another trial had their parameters, which processes that
        share a study leave behind) and ``unstable`` (finished trials at or
        above :data:`PENALTY`: diverged or unstable fits).
    """
    done = [t for t in study.trials if t.value is not None]
    if not done:
        raise ValueError(f"study: {study.study_name!r} has no finished trial")
    complete = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    return {"first": float(done[0].value), "best": float(study.best_value), "n": complete,
            "unstable": sum(t.value >= PENALTY for t in done)}


def koopman_config(study: optuna.Study, base: KoopmanConfig = KoopmanConfig()) -> KoopmanConfig:
    """The best trial of a Koopman study as a :class:`KoopmanConfig`.

    Parameters
    ----------
    study : optuna.Study
        A study of :func:`tune_koopman`.
    base : KoopmanConfig
        Settings the study does not tune.

    Returns
    -------
    KoopmanConfig
        The best settings; when every trial diverged in its free run (each
        scored at :data:`PENALTY`), no setting of the study is usable and the
        package's default (:data:`quadtank.sysid.experiment.DEFAULT_KOOPMAN`)
        is returned instead, and said so on stderr.
    """
    if study.best_value >= PENALTY:
        n = sum(t.value is not None for t in study.trials)
        print(f"koopman: every one of the study's {n} trials diverged in its free run; the default Koopman settings "
              f"({DEFAULT_KOOPMAN.describe()}) are used instead", file=sys.stderr)
        return DEFAULT_KOOPMAN
    p = study.best_params
    return replace(base, m=int(p["m"]), sigma=float(p.get("sigma", base.sigma)), alpha=float(p["alpha"]),
                   families=str(p.get("families", base.families)))


def pinn_config(study: optuna.Study, base: pinn.PINNConfig = pinn.PINNConfig()) -> pinn.PINNConfig:
    """The best trial of a PINN study, with ``base``'s (full) schedule.

    Parameters
    ----------
    study : optuna.Study
        A study of :func:`tune_pinn`.
    base : PINNConfig
        Settings the study does not tune.

    Returns
    -------
    PINNConfig
        The best settings.
    """
    p = study.best_params
    return replace(base, hidden_layers=int(p["hidden_layers"]), width=int(p["width"]),
                   learning_rate=float(p["learning_rate"]), w_phys=float(p["w_phys"]), w_ic=float(p["w_ic"]))


def tune_dpid(tau_c=(0.5, 1.0, 2.0, 5.0, 10.0, 20.0), reference=pid.TUNING_STEPS, seeds=(1000, 1001),
              config: simulator.LoopConfig = simulator.LoopConfig(duration=800.0),
              nmpc_config: nmpc.NMPCConfig = nmpc.NMPCConfig(),
              params: plant.QuadTankParams = plant.MINIMUM_PHASE, pairing: str = "diagonal",
              point: plant.OperatingPoint = plant.P_MINUS) -> dict:
    """Sweep the IMC closed-loop time constant of the DPID on :data:`quadtank.controllers.pid.TUNING_STEPS`.

    Each candidate runs in closed loop (same estimator, noise and limits as
    the scenarios, seeds distinct from theirs) and is scored by
    :func:`quadtank.nmpc.objective`, the NMPC's own cost.

    Parameters
    ----------
    tau_c : sequence of float
        Candidate closed-loop time constants [s].
    reference : callable
        The tuning reference.
    seeds : sequence of int
        Noise seeds; each candidate's score is the mean over them.
    config : LoopConfig
        Closed-loop settings.
    nmpc_config : NMPCConfig
        Bounds, slew limit and the cost weights of the score.
    params : QuadTankParams
        The plant.
    pairing : {"diagonal", "crossed"}
        Which input each loop drives.
    point : OperatingPoint
        Where the loops are linearised.

    Returns
    -------
    dict
        ``{"tau_c": [...], "objective": [...], "rmse": [...], "best": tau}``.
    """
    taus = [positive(t, "tau_c") for t in tau_c]
    if not taus:
        raise ValueError("tau_c must hold at least one candidate")
    if pairing not in pid.PAIRINGS:
        raise ValueError(f"pairing must be one of {tuple(pid.PAIRINGS)}, got {pairing!r}")
    scores, rmses = [], []
    for tau in taus:
        ctrl = pid.DecentralizedPID(pid.imc_tuning(tau, point.h, point.v, params, pairing), config.dt, nmpc_config.u_low,
                                nmpc_config.u_high, nmpc_config.du_max)
        truth = simulator.SimulatedPlant(params, estimator_params=params)
        runs = [simulator.run(ctrl, reference, config, seed=s, truth=truth, progress=False) for s in seeds]
        scores.append(float(np.mean([nmpc.objective(r, nmpc_config) for r in runs])))
        rmses.append(float(np.mean([results.performance(r)["rmse"] for r in runs])))
    return {"tau_c": taus, "objective": scores, "rmse": rmses, "best": taus[int(np.argmin(scores))]}
