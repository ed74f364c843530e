r"""The identification experiment of Sections V-C to V-E, end to end.

:func:`identify` takes an identification record, estimates the levels with a
Kalman filter, fits the four surrogates (bilinear Koopman, linear Koopman,
the linearisation, the PINN) plus the true plant as an oracle, and scores
them per tank at three depths (:mod:`quadtank.evaluation`).

Sampling period
    Every model predicts at the controller's period, ``stride * dt`` =
    4 x 0.05 s = 0.2 s: it is identified on transitions four data samples
    apart, with the input averaged over them. The NMPC then uses the very
    map that was identified and scored, and its 25-step horizon is 5 s.
    Scores are taken on the 0.2 s grid.

Protocols
    ``"paper"`` is what the paper's public code did: every model is fitted on
    the whole 5000 s record, the Koopman models and the linearisation run
    free from t = 0 and are scored on 2500-5000 s, and the PINN is scored
    one step ahead over its own training data. All of it is in-sample.
    ``"holdout"`` fits on 0-2500 s only and scores every model's free run
    over 2500-5000 s, out of sample.

Models that take time to train (the PINN) are cached on disk, keyed by a
hash of their data and settings (:mod:`quadtank.cache`).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from . import cache, dataset, estimation, evaluation, koopman, models, pinn, plant
from ._checks import positive

__all__ = ["KoopmanConfig", "Setup", "Identified", "PROTOCOLS", "FILTERS", "MODEL_NAMES",
           "estimate", "fit_models", "evaluate", "identify", "HORIZON_STEPS", "PAPER_TABLE_III",
           "control_setup", "control_models"]

PROTOCOLS = ("paper", "holdout")
FILTERS = ("random_walk", "rts", "ekf", "none")
MODEL_NAMES = ("bilinear_koopman", "linear_koopman", "linearization", "pinn", "oracle")
HORIZON_STEPS = 25  # NMPC prediction horizon N_p (Table IV) [-]

#: The paper's Table III: RMSE [cm] and VAF [%] per tank.
PAPER_TABLE_III = {
    "pinn": {"rmse": (0.2061, 0.1770, 0.1228, 0.1125), "vaf": (99.85, 99.83, 99.06, 99.03)},
    "bilinear_koopman": {"rmse": (0.2107, 0.1764, 0.1222, 0.1114), "vaf": (99.84, 99.83, 99.07, 99.05)},
    "linear_koopman": {"rmse": (0.8986, 0.7192, 0.3322, 0.2543), "vaf": (98.35, 98.75, 93.25, 95.28)},
    "linearization": {"rmse": (1.3188, 1.2000, 1.1826, 0.8995), "vaf": (96.24, 96.59, 59.26, 75.24)},
}


@dataclass(frozen=True)
class KoopmanConfig:
    """Dictionary and regression settings of the Koopman models (Table II)."""

    m: int = koopman.PAPER_M  # RBF centres [-]
    sigma: float = koopman.PAPER_SIGMA  # RBF bandwidth [cm^2]
    alpha: float = koopman.PAPER_ALPHA  # ridge penalty of the dynamics [-]
    alpha_out: float | None = None  # ridge penalty of C; None means alpha [-]
    centres_seed: int = 0  # seed of the k-means centre selection [-]

    def __post_init__(self):
        if isinstance(self.m, bool) or int(self.m) != self.m or self.m < 1:
            raise ValueError(f"m must be a positive integer, got {self.m!r}")
        positive(self.sigma, "sigma")
        if not np.isfinite(self.alpha) or self.alpha < 0:
            raise ValueError(f"alpha must be non-negative and finite, got {self.alpha!r}")
        if self.alpha_out is not None and (not np.isfinite(self.alpha_out) or self.alpha_out < 0):
            raise ValueError(f"alpha_out must be non-negative and finite, got {self.alpha_out!r}")

    def dictionary(self, h_train) -> koopman.Dictionary:
        return koopman.paper_dictionary(h_train, self.m, self.sigma, self.centres_seed)


@dataclass(frozen=True)
class Setup:
    """Everything an identification run depends on besides the data."""

    protocol: str = "paper"  # "paper" or "holdout"
    filter: str = "random_walk"  # level estimates: "random_walk" (paper), "rts", "ekf" or "none"
    stride: int = 4  # data samples per model step (0.2 s) [-]
    koopman: KoopmanConfig = field(default_factory=KoopmanConfig)
    pinn: pinn.PINNConfig = field(default_factory=pinn.PINNConfig)
    linearization_voltage: tuple = (3.0, 3.0)  # equilibrium input of the linearisation [V]
    params: plant.QuadTankParams = plant.MINIMUM_PHASE

    def __post_init__(self):
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        if self.filter not in FILTERS:
            raise ValueError(f"filter must be one of {FILTERS}, got {self.filter!r}")
        dataset._stride(self.stride)

    def fast(self) -> "Setup":
        """The same setup with the PINN's short test schedule."""
        return replace(self, pinn=replace(self.pinn, adam_epochs=min(self.pinn.adam_epochs, 150),
                                          lbfgs_iterations=min(self.pinn.lbfgs_iterations, 50)))


def estimate(data: dataset.IdentificationData, method: str = "random_walk", params: plant.QuadTankParams = plant.MINIMUM_PHASE) -> np.ndarray:
    """Level estimates for a record.

    ``"random_walk"`` is the paper's filter, ``"rts"`` the same filter
    with a Rauch-Tung-Striebel backward pass (offline, model-free),
    ``"ekf"`` the plant EKF, and ``"none"`` the raw measurements.

    The smoother is not causal, so it runs on the training window
    (up to ``data.split``) and on the rest of the record separately: the
    estimates a model is fitted on never see the scored window. Inside the
    scored window its estimates do use later samples, so one-step and
    horizon scores from them are not what a controller could reach; the
    free run, which uses only its first estimate, is unaffected.
    """
    if method == "random_walk":
        return estimation.random_walk_filter(data.h)
    if method == "rts":
        cut = _index(data.t, data.split) + 1
        parts = [data.h[:cut]] + ([data.h[cut:]] if cut < data.h.shape[0] else [])
        return np.vstack([estimation.random_walk_smoother(part) for part in parts])
    if method == "ekf":
        return estimation.ekf_filter(data.h, data.v_cmd, data.dt, params)
    if method == "none":
        return data.h.copy()
    raise ValueError(f"method must be one of {FILTERS}, got {method!r}")


@dataclass
class Identified:
    """Fitted models with the estimates and windows they were fitted on."""

    setup: Setup
    models: dict
    h_est: np.ndarray  # level estimates over the whole record [cm]
    fit_stop: float  # end of the fitting window [s]
    score_start: float  # start of the scored window [s]
    timings: dict  # fit/training wall-clock times [s]


def _index(t, time_s) -> int:
    return int(np.argmin(np.abs(t - time_s)))


def fit_models(data: dataset.IdentificationData, setup: Setup = Setup(), h_est=None, use_cache: bool = True,
               progress: bool | None = None, with_pinn: bool = True) -> Identified:
    """Fit every model of :data:`MODEL_NAMES` under ``setup``.

    Parameters
    ----------
    data : IdentificationData
    setup : Setup
    h_est : array_like, optional
        Level estimates to use instead of running ``setup.filter``.
    use_cache : bool
        Load a PINN trained on the same data and settings from the cache
        (and store a newly trained one).
    with_pinn : bool
        Train (or load) the PINN; without it the result has no ``"pinn"`` entry.
    """
    if h_est is None:
        h_est = estimate(data, setup.filter, setup.params)
    h_est = np.asarray(h_est, dtype=float)
    if h_est.shape != data.h.shape:
        raise ValueError(f"h_est must have shape {data.h.shape}, got {h_est.shape}")
    fit_stop = float(data.t[-1]) if setup.protocol == "paper" else float(data.split)
    stop = _index(data.t, fit_stop) + 1
    h_fit, u_fit = h_est[:stop], data.v[: stop - 1]
    timings = {}

    start = time.perf_counter()
    dictionary = setup.koopman.dictionary(h_fit)
    bilinear = koopman.fit_bilinear(h_fit, u_fit, dictionary, setup.koopman.alpha, setup.koopman.alpha_out,
                                    data.dt, setup.stride)
    timings["bilinear_koopman"] = time.perf_counter() - start
    start = time.perf_counter()
    linear = koopman.fit_linear(h_fit, u_fit, dictionary, setup.koopman.alpha, setup.koopman.alpha_out,
                                data.dt, setup.stride)
    timings["linear_koopman"] = time.perf_counter() - start

    period = data.dt * setup.stride
    v0 = np.asarray(setup.linearization_voltage, dtype=float)
    lin = models.LinearizedModel(plant.linearize(plant.steady_state(v0, setup.params), v0, setup.params, dt=period))
    oracle = models.PlantModel(setup.params, dt=period)

    fitted = {"bilinear_koopman": bilinear, "linear_koopman": linear, "linearization": lin, "oracle": oracle}
    if with_pinn:
        key = pinn.fingerprint(h_fit, u_fit, dt=data.dt, stride=setup.stride, config=asdict(setup.pinn),
                               params=asdict(setup.params), version=cache.VERSION)
        start = time.perf_counter()
        net = cache.load_pinn(key) if use_cache else None
        if net is None:
            net = pinn.train(h_fit, u_fit, data.dt, setup.stride, setup.pinn, setup.params, progress)
            if use_cache:
                cache.store_pinn(key, net)
        timings["pinn"] = time.perf_counter() - start
        fitted["pinn"] = net
    return Identified(setup, fitted, h_est, fit_stop, float(data.split), timings)


def evaluate(ident: Identified, data: dataset.IdentificationData) -> dict:
    """Score every model at every depth, plus the protocol's headline figures.

    Returns
    -------
    dict
        ``{"depths": {depth: {model: {tank: metrics}}}, "headline": {model: {tank: metrics}},
        "headline_depth": {model: depth}, "predictions": {model: free-run array}, "t": grid times}``.
        Every depth is scored against the true levels on the scored window
        (2500-5000 s); ``horizon`` is :data:`HORIZON_STEPS` steps ahead.
    """
    s = ident.setup.stride
    h_est, u, h_true = evaluation.resample(ident.h_est, data.v, data.h_true, s)
    t = data.t[: h_est.shape[0] * s: s]
    i0 = _index(t, ident.score_start)
    depths = {"one_step": {}, "horizon": {}, "free_run": {}}
    predictions = {}
    for name, model in ident.models.items():
        # one step and horizon-deep from every estimate in the scored window
        hw, uw, tw = h_est[i0:], u[i0:], h_true[i0:]
        depths["one_step"][name] = evaluation.score(tw[1:], evaluation.one_step(model, hw, uw))
        depths["horizon"][name] = evaluation.score(tw[HORIZON_STEPS:], evaluation.k_step(model, hw, uw, HORIZON_STEPS))
        if ident.setup.protocol == "paper":
            run = evaluation.free_run(model, h_est[0], u)[i0:]
        else:
            run = evaluation.free_run(model, h_est[i0], u[i0:])
        predictions[name] = run
        depths["free_run"][name] = evaluation.score(tw, run)
    headline, headline_depth = {}, {}
    for name in ident.models:
        if ident.setup.protocol == "paper" and name == "pinn":
            stop = _index(t, ident.fit_stop)
            pred = evaluation.one_step(ident.models[name], h_est[: stop + 1], u[:stop])
            headline[name] = evaluation.score(h_true[1: stop + 1], pred)
            headline_depth[name] = "one_step_training"
        else:
            headline[name] = depths["free_run"][name]
            headline_depth[name] = "free_run"
    return {"depths": depths, "headline": headline, "headline_depth": headline_depth,
            "predictions": predictions, "t": t[i0:], "h_true": h_true[i0:]}


def spectra(model) -> dict:
    """Spectral radius of ``A`` and the worst over the input box [0, 6]^2 (bilinear) or of ``A`` (linear)."""
    out = {"spectral_radius": koopman.spectral_radius(model.A)}
    if isinstance(model, koopman.BilinearKoopman):
        worst, where = koopman.worst_spectral_radius(model)
        out["worst_spectral_radius"] = worst
        out["worst_input"] = [float(x) for x in where]
    return out


def identify(data: dataset.IdentificationData, setup: Setup = Setup(), use_cache: bool = True,
             progress: bool | None = None) -> tuple[Identified, dict]:
    """Fit and score: :func:`fit_models` then :func:`evaluate`."""
    ident = fit_models(data, setup, use_cache=use_cache, progress=progress)
    return ident, evaluate(ident, data)


def control_setup(data: dataset.IdentificationData, n_trials: int = 40, fast: bool = False,
                  storage: str | None = None, progress: bool = False, h_est=None) -> Setup:
    """The identification setting behind the book's controllers.

    Hold-out protocol (fit on 0-2500 s) with the plant EKF, and the Koopman
    settings of the Optuna study of the identification chapter (40 trials,
    objective inside the training window). The study is stored, so a second
    call only reads it back.
    """
    from . import tuning  # imported here: tuning imports this module

    base = Setup(protocol="holdout", filter="ekf")
    base = base.fast() if fast else base
    h_est = estimate(data, "ekf", base.params) if h_est is None else h_est
    study = tuning.tune_koopman(data, h_est, n_trials=n_trials, setup=base,
                                storage=storage, progress=progress)
    return replace(base, koopman=tuning.koopman_config(study))


def control_models(data: dataset.IdentificationData | None = None, setup: Setup | None = None, fast: bool = False,
                   use_cache: bool = True, oracle_substeps: int = 4, progress: bool | None = None,
                   h_est=None, with_pinn: bool = True) -> dict:
    """The models the NMPC chapter puts in closed loop, all at the 0.2 s period.

    ``data`` defaults to the paper's record (seed 100) and ``setup`` to
    :func:`control_setup`. The oracle is the plant with ``oracle_substeps``
    RK4 substeps per 0.2 s sample (0.05 s each): its predictions differ from
    the simulator's 0.01 s integration by less than 1e-6 cm over a horizon.
    """
    data = dataset.generate() if data is None else data
    h_est = estimate(data, "ekf") if h_est is None else h_est
    setup = control_setup(data, n_trials=3 if fast else 40, fast=fast, h_est=h_est) if setup is None else setup
    ident = fit_models(data, setup, h_est=h_est if setup.filter == "ekf" else None, use_cache=use_cache,
                       progress=progress, with_pinn=with_pinn)
    fitted = dict(ident.models)
    fitted["oracle"] = models.PlantModel(setup.params, dt=setup.stride * data.dt, substeps=oracle_substeps)
    return fitted
