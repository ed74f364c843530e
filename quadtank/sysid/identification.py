"""The identification experiment of Sections V-C to V-E, end to end."""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from quadtank import estimation, koopman, models, plant
from quadtank.core import cache
from quadtank.core.files import atomic_write, open_regular
from quadtank.core.hashing import content_hash
from quadtank.data import dataset
from quadtank.models import evaluation, pinn
from quadtank.sysid.experiment import DEFAULT_KOOPMAN, FILTERS, HORIZON_STEPS, Setup

if TYPE_CHECKING:
    from quadtank.sysid.experiment import KoopmanConfig

__all__ = [
    "estimate", "Identified", "fit_models", "evaluate", "spectra", "refit", "combine", "beyond_training",
    "identify",
]


def estimate(data: dataset.IdentificationData, method: str = "random_walk",
             params: plant.QuadTankParams = plant.MINIMUM_PHASE, use_cache: bool = True) -> np.ndarray:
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

    Parameters
    ----------
    data : IdentificationData
        The record.
    method : {"random_walk", "rts", "ekf", "none"}
        The estimate.
    params : QuadTankParams
        The EKF's plant model.
    use_cache : bool
        Read the EKF's estimates from the cache folder, and write them there
        (kind ``"estimates"``, keyed by the record, the plant and the code of
        :mod:`quadtank.estimation`). The other estimates take seconds and are
        always computed.

    Returns
    -------
    numpy.ndarray, shape (n, 4)
        Level estimates [cm].
    """
    if not isinstance(use_cache, bool):
        raise ValueError(f"use_cache must be True or False, got {use_cache!r}")
    if method == "random_walk":
        return estimation.random_walk_filter(data.h)
    if method == "rts":
        cut = data.n_train
        parts = [data.h[:cut]] + ([data.h[cut:]] if cut < data.h.shape[0] else [])
        return np.vstack([estimation.random_walk_smoother(part) for part in parts])
    if method == "ekf":
        return _cached_ekf(data, params) if use_cache else estimation.ekf_filter(data.h, data.v_cmd, data.dt, params)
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
    stability: dict = field(default_factory=dict)  # the stability check of the bilinear model (see fit_models)


def fit_models(data: dataset.IdentificationData, setup: Setup = Setup(), h_est=None, use_cache: bool = True,
               progress: bool | None = None, with_pinn: bool = True) -> Identified:
    """Fit every model of :data:`MODEL_NAMES` under ``setup``.

    Parameters
    ----------
    data : IdentificationData
        The record.
    setup : Setup
        Protocol, filter and model settings.
    h_est : array_like, optional
        Level estimates to use instead of running ``setup.filter``.
    use_cache : bool
        Load a PINN trained on the same data and settings from the cache
        (and store a newly trained one).
    progress : bool, optional
        Progress bars of the PINN training.
    with_pinn : bool
        Train (or load) the PINN; without it the result has no ``"pinn"`` entry.

    Returns
    -------
    Identified
        The models with their estimates and windows. Its ``stability`` holds the
        worst spectral radius over the input box [0, 6]^2 of the bilinear model
        as asked for (``"requested"``) and as used (``"worst_spectral_radius"``),
        the settings used (``"koopman"``), the ``"regressor"`` (``"ridge"`` or
        ``"stable_ridge"``) and the ``"action"``: ``"kept"``, ``"constrained"``
        (the settings asked for, fitted under the certificate's constraint) or
        ``"fallback"`` (:data:`DEFAULT_KOOPMAN` instead). With
        ``setup.stability == "enforce"`` it also holds ``"certified"`` (True)
        and the proven decay ``"rate"`` per step (:func:`quadtank.koopman.certify`),
        the result's ``setup.koopman`` is the settings used, and a record on
        which no certified model is found is refused (``ValueError``); with
        ``"off"`` both are None: nothing is proven.
    """
    if h_est is None:
        h_est = estimate(data, setup.filter, setup.params)
    h_est = np.asarray(h_est, dtype=float)
    if h_est.shape != data.h.shape:
        raise ValueError(f"h_est must have shape {data.h.shape}, got {h_est.shape}")
    fit_stop = float(data.t[-1]) if setup.protocol == "paper" else float(data.split)
    stop = data.index(fit_stop) + 1
    h_fit, u_fit = h_est[:stop], data.v[: stop - 1]
    timings = {}

    start = time.perf_counter()
    bilinear, config, stability = _bilinear(h_fit, u_fit, data.dt, setup)
    setup = replace(setup, koopman=config)
    timings["bilinear_koopman"] = time.perf_counter() - start
    start = time.perf_counter()
    linear = koopman.fit_linear(h_fit, u_fit, bilinear.dictionary, config.alpha, data.dt, setup.stride,
                                output_regressor=config.output_regressor())
    timings["linear_koopman"] = time.perf_counter() - start

    period = data.dt * setup.stride
    v0 = np.asarray(setup.linearization_voltage, dtype=float)
    lin = models.LinearizedModel(plant.linearize(plant.steady_state(v0, setup.params), v0, setup.params, dt=period))
    oracle = models.PlantModel(setup.params, dt=period)

    fitted = {"bilinear_koopman": bilinear, "linear_koopman": linear, "linearization": lin, "oracle": oracle}
    if with_pinn:
        key = content_hash(h_fit, u_fit, dt=data.dt, stride=setup.stride, config=asdict(setup.pinn),
                           params=asdict(setup.params), code=cache.code_fingerprint("models.pinn"))
        start = time.perf_counter()
        train = lambda: pinn.train(h_fit, u_fit, data.dt, setup.stride, setup.pinn, setup.params, progress)  # noqa: E731
        if not use_cache:
            net = train()
        elif (net := _cached_pinn(key)) is None:
            with cache.claim("pinn", key, "identification: this PINN"):  # another process may be training it
                net = _cached_pinn(key)  # it was, if this one waited: read what it stored
                if net is None:
                    net = train()
                    pinn.save(net, cache.entry("pinn", key, ".pt"), key=key)
        timings["pinn"] = time.perf_counter() - start
        fitted["pinn"] = net
    return Identified(setup, fitted, h_est, fit_stop, float(data.split), timings, stability)


def _bilinear(h_fit, u_fit, dt: float, setup: Setup):
    """The bilinear model of ``setup``, its settings and the stability record (see :func:`fit_models`)."""
    def fit(cfg, regressor=None):
        model = koopman.fit_bilinear(h_fit, u_fit, cfg.dictionary(h_fit), cfg.alpha, dt, setup.stride,
                                     regressor=regressor, output_regressor=cfg.output_regressor())
        return model, koopman.worst_spectral_radius(model)[0]

    def proof(model, worst):
        # a frozen matrix of the box that already grows rules a certificate out: no need to look for one
        return koopman.certify(model) if worst < 1.0 else None

    model, worst = fit(setup.koopman)
    record = {"requested": worst, "worst_spectral_radius": worst, "koopman": asdict(setup.koopman), "action": "kept",
              "regressor": "ridge", "certified": None, "rate": None}
    if setup.stability == "off":
        return model, setup.koopman, record
    record["certified"] = False
    candidates = [setup.koopman] + ([DEFAULT_KOOPMAN] if setup.koopman != DEFAULT_KOOPMAN else [])
    for cfg in candidates:
        if cfg is not setup.koopman:
            model, worst = fit(cfg)
        cert, regressor = proof(model, worst), "ridge"
        if (cert is None or not cert.certified) and model.n_state <= koopman.MAX_STABLE_OBSERVABLES:
            try:  # the same regression under the certificate's inequality (koopman.StableRidge)
                model, worst = fit(cfg, koopman.StableRidge(cfg.alpha, model.n_input))
            except koopman.StableRidgeError:
                pass  # the solver failed: the default settings next, or the refusal below
            else:
                cert, regressor = koopman.certify(model), "stable_ridge"
        if cert is not None and cert.certified:
            action = ("kept" if regressor == "ridge" else "constrained") if cfg is setup.koopman else "fallback"
            record.update(worst_spectral_radius=worst, koopman=asdict(cfg), action=action, regressor=regressor,
                          certified=True, rate=cert.rho)
            return model, cfg, record
    raise ValueError(f"koopman: no stable bilinear model on this record: no certificate for the settings asked for "
                     f"(worst spectral radius {record['requested']:.4f} over the input box), nor for the default ones, "
                     f"even fitted under the certificate's constraint (possible up to {koopman.MAX_STABLE_OBSERVABLES} "
                     "observables); use stability='off' to keep an uncertified one")


def _cached_ekf(data: dataset.IdentificationData, params: plant.QuadTankParams) -> np.ndarray:
    """The plant EKF's estimates of a record, from the cache when they were computed before with the same code.

    Every chapter that controls the plant filters the same record: this runs the EKF (100 000 steps
    at paper scale) once. A file that is not a regular file holding a finite array of the record's
    shape is named on stderr and computed again.
    """
    if not isinstance(params, plant.QuadTankParams):
        raise ValueError(f"params must be a quadtank.plant.QuadTankParams, got {type(params).__name__}")
    key = content_hash(data.h, data.v_cmd, dt=data.dt, params=asdict(params), code=cache.code_fingerprint("estimation.offline"))
    path = cache.entry("estimates", f"ekf-{key}", ".npy")
    out = _stored_estimates(path, data.h.shape, say=True)
    if out is None:
        with cache.claim("estimates", f"ekf-{key}", "identification: these EKF estimates"):
            out = _stored_estimates(path, data.h.shape)  # another process computed them if this one waited
            if out is None:
                out = estimation.ekf_filter(data.h, data.v_cmd, data.dt, params)
                with atomic_write(path, follow=False) as fh:
                    np.save(fh, out, allow_pickle=False)
    return out


def _stored_estimates(path, shape: tuple, say: bool = False):
    """The estimates stored at ``path`` if it holds a float array of ``shape``, else None (named on stderr if ``say``)."""
    if not path.exists():
        return None
    try:
        with open_regular(path, "cached EKF estimates") as fh:
            out = np.load(fh, allow_pickle=False)
        if out.shape == shape and out.dtype == np.float64 and np.all(np.isfinite(out)):
            return out
        reason = (f"it holds an array of shape {out.shape} and type {out.dtype}" if out.shape != shape
                  or out.dtype != np.float64 else "it holds NaN or infinite values")
    except (OSError, ValueError, EOFError) as exc:  # a truncated or foreign file, or not a file at all
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if say:
        print(f"identification: the cached EKF estimates are computed again: {reason}", file=sys.stderr)
    return None


def _cached_pinn(key: str):
    """The cached PINN for ``key``, or None; a damaged file is named on stderr and retrained."""
    path = cache.entry("pinn", key, ".pt")
    if not path.exists():
        return None
    try:
        return pinn.load(path, key=key)
    except ValueError as exc:  # a truncated or foreign file: train again rather than fail
        print(f"identification: the cached PINN is trained again: {str(exc).splitlines()[0]}", file=sys.stderr)
        return None


def evaluate(ident: Identified, data: dataset.IdentificationData) -> dict:
    """Score every model at every depth, plus the protocol's headline figures.

    Parameters
    ----------
    ident : Identified
        Fitted models (:func:`fit_models`).
    data : IdentificationData
        The record they were fitted on.

    Returns
    -------
    dict
        ``{"depths": {depth: {model: {tank: metrics}}}, "headline": {model: {tank: metrics}},
        "headline_depth": {model: depth}, "predictions": {model: free-run array}, "t": grid times}``.
        Every depth is scored against the true levels on the scored window
        (2500-5000 s); ``horizon`` is :data:`HORIZON_STEPS` steps ahead.
    """
    grid = evaluation.on_grid(data, ident.h_est, ident.setup.stride)
    t, h_est, u, h_true = grid.t, grid.h_est, grid.u, grid.h_true
    i0 = grid.index(ident.score_start)
    depths = {"one_step": {}, "horizon": {}, "free_run": {}}
    predictions = {}
    for name, model in ident.models.items():
        # one step and horizon-deep from every estimate in the scored window
        hw, uw, tw = h_est[i0:], u[i0:], h_true[i0:]
        depths["one_step"][name] = evaluation.score(tw[1:], evaluation.one_step(model, hw, uw))
        depths["horizon"][name] = evaluation.score(tw[HORIZON_STEPS:], evaluation.k_step(model, hw, uw, HORIZON_STEPS))
        if ident.setup.protocol == "paper":
            run = evaluation.free_run(model, h_est[0], u)[i0:]
            depths["free_run"][name] = evaluation.score(tw, run)
        else:
            run, depths["free_run"][name] = evaluation.holdout(model, grid, ident.score_start)
        predictions[name] = run
    headline, headline_depth = {}, {}
    for name in ident.models:
        if ident.setup.protocol == "paper" and name == "pinn":
            stop = grid.index(ident.fit_stop)
            pred = evaluation.one_step(ident.models[name], h_est[: stop + 1], u[:stop])
            headline[name] = evaluation.score(h_true[1: stop + 1], pred)
            headline_depth[name] = "one_step_training"
        else:
            headline[name] = depths["free_run"][name]
            headline_depth[name] = "free_run"
    return {"depths": depths, "headline": headline, "headline_depth": headline_depth,
            "predictions": predictions, "t": t[i0:], "h_true": h_true[i0:]}


def spectra(model) -> dict:
    """Spectral radius of ``A`` and the worst over the input box [0, 6]^2 (bilinear) or of ``A`` (linear).

    Parameters
    ----------
    model : BilinearKoopman or LinearKoopman
        The model.

    Returns
    -------
    dict
        ``{"spectral_radius"}``, plus ``"worst_spectral_radius"`` and
        ``"worst_input"`` for a bilinear model.
    """
    out = {"spectral_radius": koopman.spectral_radius(model.A)}
    if isinstance(model, koopman.BilinearKoopman):
        worst, where = koopman.worst_spectral_radius(model)
        out["worst_spectral_radius"] = worst
        out["worst_input"] = [float(x) for x in where]
    return out


def refit(data: dataset.IdentificationData, setup: Setup, h_est, config: KoopmanConfig, name: str = "bilinear_tuned"):
    """The bilinear Koopman model refitted with other settings, and scored alone under ``name``.

    Parameters
    ----------
    data : IdentificationData
        The record.
    setup : Setup
        Protocol and filter.
    h_est : array_like, shape (n, 4)
        Level estimates [cm].
    config : KoopmanConfig
        The settings (for example a study's best).
    name : str
        The name it is scored under.

    Returns
    -------
    model : BilinearKoopman
        The refitted model.
    results : dict
        :func:`evaluate` of it alone.
    """
    ident = fit_models(data, replace(setup, koopman=config), h_est=h_est, with_pinn=False)
    model = ident.models["bilinear_koopman"]
    return model, evaluate(replace(ident, models={name: model}), data)


def combine(res: dict, tuned: dict, part: str = "headline") -> dict:
    """A result's ``part`` (``"headline"`` or one depth) with the tuned bilinear row in second place.

    Parameters
    ----------
    res : dict
        :func:`evaluate`'s result.
    tuned : dict
        The same for the tuned model alone (:func:`quadtank.sysid.identification.refit`).
    part : str
        ``"headline"``, or a depth of ``res["depths"]``.

    Returns
    -------
    dict
        ``{model: {tank: scores}}`` in table order.
    """
    if part != "headline" and part not in res["depths"]:
        raise ValueError(f"part must be 'headline' or one of {sorted(res['depths'])}, got {part!r}")
    rows = res[part] if part == "headline" else res["depths"][part]
    extra = tuned[part] if part == "headline" else tuned["depths"][part]
    order = ("bilinear_koopman", "bilinear_tuned", "linear_koopman", "linearization", "pinn", "oracle")
    merged = {**rows, **extra}
    return {name: merged[name] for name in order if name in merged}


def beyond_training(ident: Identified, res: dict, data: dataset.IdentificationData, name: str = "pinn") -> dict:
    """A model's scored error split at the top of the levels it was trained on (:func:`~quadtank.models.evaluation.range_errors`).

    Parameters
    ----------
    ident : Identified
        The identification run (its estimates and fitting window).
    res : dict
        :func:`evaluate`'s result of it.
    data : IdentificationData
        The record the run was fitted on.
    name : str
        The model.

    Returns
    -------
    dict
        :func:`quadtank.models.evaluation.range_errors`, with ``top`` (the largest
        training estimate of the tank that rises furthest above it [cm]) and
        ``reached`` (that tank's largest true level in the scored window [cm]).
    """
    if name not in res["predictions"]:
        raise ValueError(f"name: {name!r} was not scored (there are {sorted(res['predictions'])})")
    top = ident.h_est[: data.index(ident.fit_stop) + 1].max(0)
    truth = res["h_true"]
    split = evaluation.range_errors(truth, res["predictions"][name], top)
    return {**split, "top": float(top[split["tank"]]), "reached": float(truth[:, split["tank"]].max())}


def identify(data: dataset.IdentificationData, setup: Setup = Setup(), use_cache: bool = True,
             progress: bool | None = None) -> tuple[Identified, dict]:
    """Fit and score: :func:`fit_models` then :func:`evaluate`.

    Parameters
    ----------
    data : IdentificationData
        The record.
    setup : Setup
        Protocol, filter and model settings.
    use_cache : bool
        Reuse a cached PINN trained on the same data and settings.
    progress : bool, optional
        Progress bars of the PINN training.

    Returns
    -------
    ident : Identified
        The fitted models.
    results : dict
        :func:`evaluate`'s scores.
    """
    ident = fit_models(data, setup, use_cache=use_cache, progress=progress)
    return ident, evaluate(ident, data)
