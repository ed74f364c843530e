"""The book's models: the identification setting behind its controllers, and the paper's tables."""

from __future__ import annotations

from dataclasses import replace

from quadtank import models, plant
from quadtank.core import scales
from quadtank.core.scales import Scale
from quadtank.data import dataset, setting
from quadtank.models import evaluation, pinn
from quadtank.sysid import identification, tuning
from quadtank.sysid.experiment import Setup
from quadtank.sysid.storage import StudySettings

__all__ = [
    "PAPER_TABLE_III", "PAPER_TABLE_V", "control_data", "control_setup", "control_models",
    "tanks_at_or_below_paper", "ORACLE_SUBSTEPS",
]

#: RK4 substeps of the oracle per 0.2 s sample (0.05 s each).
ORACLE_SUBSTEPS = 4

#: The paper's Table III: RMSE [cm] and VAF [%] per tank.
PAPER_TABLE_III = {
    "pinn": {"rmse": (0.2061, 0.1770, 0.1228, 0.1125), "vaf": (99.85, 99.83, 99.06, 99.03)},
    "bilinear_koopman": {"rmse": (0.2107, 0.1764, 0.1222, 0.1114), "vaf": (99.84, 99.83, 99.07, 99.05)},
    "linear_koopman": {"rmse": (0.8986, 0.7192, 0.3322, 0.2543), "vaf": (98.35, 98.75, 93.25, 95.28)},
    "linearization": {"rmse": (1.3188, 1.2000, 1.1826, 0.8995), "vaf": (96.24, 96.59, 59.26, 75.24)},
}

#: Table V of the paper: mean over 10 seeds of each metric (RTF on the authors' i5-8300H).
PAPER_TABLE_V = {
    "sine": {"bilinear_koopman": {"rmse": 0.0955, "nrmse": 0.0159, "ise": 27.382, "rtf": 22.38},
             "pinn": {"rmse": 0.0955, "nrmse": 0.0159, "ise": 27.444, "rtf": 10.68},
             "dpid": {"rmse": 0.1207, "nrmse": 0.0201, "ise": 47.787, "rtf": 9.51}},
    "steps": {"bilinear_koopman": {"rmse": 0.4403, "nrmse": 0.0734, "ise": 595.84, "rtf": 23.24},
              "pinn": {"rmse": 0.4528, "nrmse": 0.0755, "ise": 624.28, "rtf": 10.78},
              "dpid": {"rmse": 0.8224, "nrmse": 0.1371, "ise": 2032.3, "rtf": 10.24}},
}


def control_data(params: plant.QuadTankParams = plant.MINIMUM_PHASE, scale: Scale = scales.PAPER,
                 seed: int = 100) -> dataset.IdentificationData:
    """The identification record of a setting: Section V-B's experiment on that plant, from its operating point.

    Parameters
    ----------
    params : QuadTankParams
        The plant: :data:`quadtank.plant.MINIMUM_PHASE` (the paper's
        record) or :data:`quadtank.plant.NONMINIMUM_PHASE` (started from P+).
    scale : Scale
        The paper's record, or the short test record (:meth:`quadtank.data.dataset.ExcitationConfig.at`).
    seed : int
        Seed of the experiment.

    Returns
    -------
    IdentificationData
        The record.
    """
    if not isinstance(params, plant.QuadTankParams):
        raise ValueError(f"params must be a quadtank.plant.QuadTankParams, got {type(params).__name__}")
    config = dataset.ExcitationConfig.at(scale, seed=seed, h0=setting.of(params).record.h0)
    return dataset.generate(config, params)


def _base_setup(params: plant.QuadTankParams, scale: Scale) -> Setup:
    """The controllers' setting before the Koopman study: hold-out, plant EKF, collocation PINN."""
    base = Setup(protocol="holdout", filter="ekf", params=params, linearization_voltage=setting.of(params).point.v,
                 pinn=pinn.COLLOCATION)
    return base.at(scale)


def control_setup(data: dataset.IdentificationData, n_trials: int | None = None, scale: Scale = scales.PAPER,
                  storage: str | None = None, progress: bool = False, h_est=None,
                  params: plant.QuadTankParams = plant.MINIMUM_PHASE) -> Setup:
    """The identification setting behind the book's controllers.

    Hold-out protocol (fit on 0-2500 s) with the plant EKF, the Koopman
    settings of the Optuna study of the identification chapter (40 trials,
    objective inside the training window) and the collocation PINN
    (:data:`quadtank.models.pinn_config.COLLOCATION`: scaled to the operating box, not
    clipped, physics residual over the whole box). The study is stored, so
    a second call only reads it back.

    Parameters
    ----------
    data : IdentificationData
        The record.
    n_trials : int, optional
        Trials of the Koopman study (the scale's ``koopman_trials`` by default).
    scale : Scale
        The paper's scale, or the notebook tests' (fewer trials, the PINN's short schedule).
    storage : str, optional
        Optuna storage URL.
    progress : bool
        Optuna's progress bar.
    h_est : array_like, optional
        EKF estimates of ``data`` (computed when not given).
    params : QuadTankParams
        The nominal plant of the record (the EKF's, the linearisation's and
        the oracle's); the linearisation is taken at its setting's operating
        voltage.

    Returns
    -------
    Setup
        The setting.
    """
    if not isinstance(params, plant.QuadTankParams):
        raise ValueError(f"params must be a quadtank.plant.QuadTankParams, got {type(params).__name__}")
    base = _base_setup(params, scale)
    n_trials = scale.koopman_trials if n_trials is None else n_trials
    h_est = identification.estimate(data, "ekf", base.params) if h_est is None else h_est
    study = tuning.tune_koopman(data, h_est, n_trials=n_trials, setup=base, settings=StudySettings(storage=storage),
                                progress=progress)
    return replace(base, koopman=tuning.koopman_config(study))


def control_models(data: dataset.IdentificationData | None = None, setup: Setup | None = None,
                   scale: Scale = scales.PAPER, use_cache: bool = True, progress: bool | None = None,
                   h_est=None, names=None, params: plant.QuadTankParams | None = None) -> dict:
    """The models the NMPC chapter puts in closed loop, all at the 0.2 s period.

    The oracle is the plant with :data:`ORACLE_SUBSTEPS` RK4 substeps per 0.2 s
    sample (0.05 s each): its predictions differ from the simulator's
    0.01 s integration by less than 1e-6 cm over a horizon.

    Parameters
    ----------
    data : IdentificationData, optional
        The record; the paper's (seed 100) by default.
    setup : Setup, optional
        The identification setting; :func:`control_setup` by default.
    scale : Scale
        The paper's scale, or the notebook tests' (a short study and PINN schedule).
    use_cache : bool
        Reuse a cached PINN.
    progress : bool, optional
        Progress bars of the PINN training.
    h_est : array_like, optional
        EKF estimates of ``data``.
    names : sequence of str, optional
        Build only these models: the Koopman study runs only for a Koopman
        model and the PINN trains only when asked for, so an oracle or
        linearisation NMPC starts at once. All of them by default; leave out
        ``"pinn"`` to train none.
    params : QuadTankParams, optional
        The nominal plant when ``setup`` is not given (the minimum-phase one by
        default); a given ``setup`` carries its own, and a different
        ``params`` beside it is refused.

    Returns
    -------
    dict
        Models by name (:data:`quadtank.controllers.MODEL_NAMES`).
    """
    from quadtank.core.names import MODEL_NAMES

    wanted = set(MODEL_NAMES if names is None else names)
    unknown = wanted - set(MODEL_NAMES)
    if unknown:
        raise ValueError(f"names: unknown models {sorted(unknown)}; choose from {MODEL_NAMES}")
    if params is not None and not isinstance(params, plant.QuadTankParams):
        raise ValueError(f"params must be a quadtank.plant.QuadTankParams, got {type(params).__name__}")
    if setup is not None and params is not None and setup.params != params:
        raise ValueError("params: differs from setup.params; give one of them")
    params = (setup.params if setup is not None else plant.MINIMUM_PHASE) if params is None else params
    data = control_data(params, scale) if data is None else data
    if setup is None:
        needs = wanted & {"bilinear_koopman", "linear_koopman", "pinn"}
        h_est = identification.estimate(data, "ekf", params) if h_est is None and needs else h_est
        if wanted & {"bilinear_koopman", "linear_koopman"}:
            setup = control_setup(data, scale=scale, h_est=h_est, params=params)
        else:  # no Koopman model asked for: no study
            setup = _base_setup(params, scale)
    fitted = {}
    if wanted - {"oracle"}:
        ident = identification.fit_models(data, setup, h_est=h_est if setup.filter == "ekf" else None,
                                          use_cache=use_cache, progress=progress, with_pinn="pinn" in wanted)
        fitted.update({name: m for name, m in ident.models.items() if name in wanted})
    if "oracle" in wanted:
        fitted["oracle"] = models.PlantModel(setup.params, dt=setup.stride * data.dt, substeps=ORACLE_SUBSTEPS)
    return fitted


def tanks_at_or_below_paper(res: dict, name: str, paper_name: str = "bilinear_koopman") -> list:
    """Tanks on which a headline RMSE is at or below the paper's Table III.

    Parameters
    ----------
    res : dict
        :func:`quadtank.sysid.identification.evaluate`'s result.
    name : str
        Model name in ``res``.
    paper_name : str
        Row of :data:`PAPER_TABLE_III`.

    Returns
    -------
    list of str
        The tanks.
    """
    paper = PAPER_TABLE_III[paper_name]["rmse"]
    return [t for i, t in enumerate(evaluation.TANKS) if res["headline"][name][t]["rmse"] <= paper[i]]
