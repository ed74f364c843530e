r"""The chapters' tables, findings and figures: what a chapter shows, computed here.

A chapter calls a function of this module and glues what it returns, whole:

- a *findings* function returns a ``{key: value}`` dict of the numbers and
  short phrases its prose quotes (formatted as the prose shows them);
- a *table* function returns a :class:`pandas.DataFrame` of formatted cells,
  which :meth:`Findings.table` glues as one MyST table inside the chapter's
  ``{table}`` directive (so it is numbered as a table);
- figures come from :mod:`quadtank.plotting` and are glued with
  :meth:`Findings.figure`.

:class:`Findings` also writes everything a chapter glued to
``$QUADTANK_FINDINGS/<chapter>.json`` when that variable is set (the book
build sets it). ``tests/test_book.py`` reads those files after a paper-scale
build and checks the chapters' statements and the stored reference figures
(``tests/reference/findings.json``), with tolerances: the regression checks
live in the tests, and the chapters only state what they computed.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from . import evaluation, identification, koopman, metrics, pipeline, plant, results, stats
from ._checks import atomic_write
from .controllers import short_label

__all__ = ["FINDINGS_ENV", "Findings", "cell", "tank_list", "worst_vaf", "tanks_at_or_below_paper",
           "refit_bilinear", "estimate_errors", "dictionary_facts", "spectra_findings", "with_tuned",
           "table_iii", "table_iii_findings", "depth_table", "depth_findings", "depth_curves", "study_findings",
           "default_findings", "default_table", "collocation_findings", "collocation_table",
           "identification_checks", "nmpc_settings_findings", "horizon_errors", "dpid_findings", "table_v_seed0",
           "table_v_seed0_findings", "converged_findings", "estimator_table", "estimator_findings",
           "horizon_findings", "batch_findings", "table_v", "table_v_findings", "claims",
           "claims_table", "claims_findings", "band_findings", "params_table", "plant_findings", "step_responses",
           "filter_findings", "edmd_findings", "toy_findings", "one_tank_findings", "receding_findings",
           "rti_speed_table", "rti_speed_findings", "cluster_findings", "robustness_table", "recovery_table",
           "effort_offset", "robustness_findings", "rim_findings", "robustness_tests", "robustness_tests_table",
           "robustness_tests_findings", "nonminimum_table", "nonminimum_tests", "horizon_table", "nonminimum_findings",
           "nonminimum_setting"]

#: Folder the chapters' findings are written to (unset: nothing is written).
FINDINGS_ENV = "QUADTANK_FINDINGS"
TANKS = evaluation.TANKS


# ----- gluing ----------------------------------------------------------------------------------
def _plain(value):
    """A JSON-ready copy: numpy scalars become Python numbers; non-finite floats stay as strings."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else str(float(value))
    return value


class Findings:
    """What one chapter glues: findings, tables and figures, recorded for the regression tests.

    Parameters
    ----------
    chapter : str
        Name of the chapter's file (``"identification"``); the JSON record is
        ``$QUADTANK_FINDINGS/<chapter>.json``.
    """

    def __init__(self, chapter: str):
        if not chapter or os.sep in chapter:
            raise ValueError(f"chapter must be a plain name, got {chapter!r}")
        self.chapter = chapter
        self.values = {}

    def _glue(self, key, value):
        from myst_nb import glue

        glue(key, value, display=False)

    def _write(self):
        folder = os.environ.get(FINDINGS_ENV)
        if folder:
            with atomic_write(Path(folder) / f"{self.chapter}.json", "w") as fh:
                json.dump(_plain(self.values), fh, indent=1, sort_keys=True)

    def add(self, values: dict) -> dict:
        """Glue every ``key: value`` (for ``{glue:text}`` in the prose) and record them.

        Parameters
        ----------
        values : dict
            Findings by glue key.

        Returns
        -------
        dict
            ``values``, for use in later cells.
        """
        for key, value in values.items():
            self._glue(key, value)
            self.values[key] = value
        self._write()
        return values

    def table(self, key: str, frame: pd.DataFrame) -> pd.DataFrame:
        """Glue a whole table as MyST markdown (use ``{glue:md}`` with ``:format: myst``) and record its cells.

        Parameters
        ----------
        key : str
            Glue key.
        frame : pandas.DataFrame
            The table, cells already formatted.

        Returns
        -------
        pandas.DataFrame
            ``frame``.
        """
        from IPython.display import Markdown

        self._glue(key, Markdown(frame.to_markdown(index=False, disable_numparse=True)))
        self.values[f"table:{key}"] = {"columns": list(frame.columns), "rows": frame.astype(str).values.tolist()}
        self._write()
        return frame

    def figure(self, key: str, fig) -> None:
        """Glue a matplotlib figure and close it (so it is shown only where the chapter places it).

        Parameters
        ----------
        key : str
            Glue key.
        fig : matplotlib.figure.Figure
            The figure.
        """
        import matplotlib.pyplot as plt

        self._glue(key, fig)
        plt.close(fig)


def cell(x: float, digits: int) -> str:
    """A table cell: the number with ``digits`` decimals, or ``"diverged"``.

    Parameters
    ----------
    x : float
        The value.
    digits : int
        Decimals.

    Returns
    -------
    str
        The cell.
    """
    return "diverged" if not np.isfinite(x) else f"{x:.{digits}f}"


def tank_list(tanks) -> str:
    """``"h1, h2"``, or ``"no tank"`` for an empty list.

    Parameters
    ----------
    tanks : sequence of str
        Tank names.

    Returns
    -------
    str
        The phrase.
    """
    return ", ".join(tanks) or "no tank"


# ----- identification ------------------------------------------------------------------------------
def worst_vaf(res: dict, name: str) -> float:
    """Worst-tank headline VAF of a model in :func:`quadtank.identification.evaluate`'s result [%].

    Parameters
    ----------
    res : dict
        The result.
    name : str
        Model name.

    Returns
    -------
    float
        The smallest VAF over the tanks.
    """
    return min(s["vaf"] for s in res["headline"][name].values())


def tanks_at_or_below_paper(res: dict, name: str, paper_name: str = "bilinear_koopman") -> list:
    """Tanks on which a headline RMSE is at or below the paper's Table III.

    Parameters
    ----------
    res : dict
        :func:`quadtank.identification.evaluate`'s result.
    name : str
        Model name in ``res``.
    paper_name : str
        Row of :data:`quadtank.pipeline.PAPER_TABLE_III`.

    Returns
    -------
    list of str
        The tanks.
    """
    paper = pipeline.PAPER_TABLE_III[paper_name]["rmse"]
    return [t for i, t in enumerate(TANKS) if res["headline"][name][t]["rmse"] <= paper[i]]


def refit_bilinear(data, setup: identification.Setup, h_est, config: identification.KoopmanConfig):
    """The bilinear Koopman model refitted with other settings, scored as ``"bilinear_tuned"``.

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

    Returns
    -------
    model : BilinearKoopman
        The refitted model.
    results : dict
        :func:`quadtank.identification.evaluate` of it alone.
    """
    s = dataclasses.replace(setup, koopman=config)
    ident = identification.fit_models(data, s, h_est=h_est, with_pinn=False)
    model = ident.models["bilinear_koopman"]
    return model, identification.evaluate(dataclasses.replace(ident, models={"bilinear_tuned": model}), data)


def estimate_errors(data, estimates: dict, stride: int, horizon: int) -> dict:
    """The filters' errors against the true levels and the sampling facts the chapter quotes.

    Parameters
    ----------
    data : IdentificationData
        The record.
    estimates : dict
        Level estimates by filter name.
    stride : int
        Data samples per model step.
    horizon : int
        NMPC horizon [steps].

    Returns
    -------
    dict
        Findings.
    """
    out = {"period": data.dt * stride, "horizon-s": data.dt * stride * horizon}
    for name, est in estimates.items():
        err = metrics.rmse(data.h_true, est)
        out[f"kf-{name}"] = ", ".join(f"{e:.3f}" for e in err)
        out[f"kf-{name}-h1"] = float(err[0])
    return out


def dictionary_facts(dictionary: koopman.Dictionary, h_train) -> dict:
    """Size and numerical rank of the lifted training data.

    Parameters
    ----------
    dictionary : Dictionary
        The lifting.
    h_train : array_like, shape (n, 4)
        Training levels [cm].

    Returns
    -------
    dict
        Findings ``n-obs`` and ``z-rank``.
    """
    Z = dictionary.numpy(h_train)
    rank = int(np.linalg.matrix_rank(Z / np.sqrt((Z ** 2).mean(0)), tol=1e-9 * len(Z)))
    return {"n-obs": dictionary.size, "z-rank": rank}


def spectra_findings(runs: dict) -> dict:
    """Spectral radii, fit and training times of every identification run.

    Parameters
    ----------
    runs : dict
        ``{key: (Identified, results)}``.

    Returns
    -------
    dict
        Findings.
    """
    out = {}
    for key, (ident, _) in runs.items():
        bk = ident.models["bilinear_koopman"]
        sp = identification.spectra(bk)
        out[f"rho-{key}"] = sp["spectral_radius"]
        out[f"worst-{key}"] = sp["worst_spectral_radius"]
        out[f"worst-u-{key}"] = "({:.2f}, {:.2f})".format(*sp["worst_input"])
        out[f"fit-s-{key}"] = ident.timings["bilinear_koopman"]
        if "pinn" in ident.models:
            h = ident.models["pinn"].history  # training time as measured when it was trained (it may be cached)
            out[f"pinn-s-{key}"] = h.adam_seconds + h.lbfgs_seconds
        out[f"zero-eigs-{key}"] = int(np.sum(np.abs(np.linalg.eigvals(bk.A)) < 1e-6))
    net = runs["ekf"][0].models["pinn"]
    out["pinn-params"] = net.n_parameters
    out["pinn-adam-ms"] = 1e3 * net.history.adam_seconds / max(1, len(net.history.adam["total"]))
    out["pinn-lbfgs-iters"] = net.history.lbfgs_iterations
    return out


def with_tuned(res: dict, tuned: dict, part: str = "headline") -> dict:
    """A result's ``part`` (``"headline"`` or one depth) with the tuned bilinear row in second place.

    Parameters
    ----------
    res : dict
        :func:`quadtank.identification.evaluate`'s result.
    tuned : dict
        The same for the tuned model alone (:func:`refit_bilinear`).
    part : str
        ``"headline"``, or a depth of ``res["depths"]``.

    Returns
    -------
    dict
        ``{model: {tank: scores}}`` in table order.
    """
    rows = res[part] if part == "headline" else res["depths"][part]
    extra = tuned[part] if part == "headline" else tuned["depths"][part]
    order = ("bilinear_koopman", "bilinear_tuned", "linear_koopman", "linearization", "pinn", "oracle")
    merged = {**rows, **extra}
    return {name: merged[name] for name in order if name in merged}


_ROW = {"bilinear_koopman": "Bilinear Koopman (Table II)", "bilinear_tuned": "Bilinear Koopman (tuned)",
        "bilinear_default": "Bilinear Koopman (default)"}
#: Rows of the paper's Table III a row of ours is compared with, where the names differ.
_PAPER_ROW = {"bilinear_default": "bilinear_koopman"}


def table_iii(columns: dict, paper: bool = False) -> pd.DataFrame:
    """Table III: RMSE [cm] and VAF [%] per model and tank, one pair of columns per fitting.

    Parameters
    ----------
    columns : dict
        ``{column label: {model: {tank: scores}}}`` (see :func:`with_tuned`);
        a model missing from a column shows "–" there.
    paper : bool
        Add the paper's values.

    Returns
    -------
    pandas.DataFrame
        Formatted cells.
    """
    names = list(dict.fromkeys(name for table in columns.values() for name in table))
    rows = []
    for name in names:
        for i, tank in enumerate(TANKS):
            row = {"Model": (_ROW.get(name) or short_label(name)) if i == 0 else "", "Tank": f"$h_{i + 1}$"}
            for label, table in columns.items():
                s = table[name][tank] if name in table else None  # a model not fitted for this column
                row[f"RMSE, {label}"] = cell(s["rmse"], 4) if s else "–"
                row[f"VAF, {label}"] = cell(s["vaf"], 2) if s else "–"
            if paper:
                ref = pipeline.PAPER_TABLE_III.get(_PAPER_ROW.get(name, name))
                row["paper RMSE"] = f"{ref['rmse'][i]:.4f}" if ref else "–"
                row["paper VAF"] = f"{ref['vaf'][i]:.2f}" if ref else "–"
            rows.append(row)
    return pd.DataFrame(rows)


def table_iii_findings(paper_rw: dict, paper_rts: dict, tuned_rw: dict, tuned_rts: dict, holdout_rw: dict,
                       holdout_ekf: dict, tuned_hrw: dict, tuned_hekf: dict, configs: dict) -> dict:
    """The statements of the chapter's Table III paragraphs.

    Parameters
    ----------
    paper_rw, paper_rts : dict
        Paper-protocol results on the random-walk filter and on the smoother.
    tuned_rw, tuned_rts : dict
        The tuned bilinear model's, under the paper protocol.
    holdout_rw, holdout_ekf : dict
        Hold-out results on the random-walk filter and on the EKF.
    tuned_hrw, tuned_hekf : dict
        The tuned bilinear model's, hold-out.
    configs : dict
        Tuned :class:`~quadtank.identification.KoopmanConfig` by filter name.

    Returns
    -------
    dict
        Findings.
    """
    out = {}
    for key, name in (("rw", "random_walk"), ("rts", "rts"), ("ekf", "ekf")):
        c = configs[name]
        out[f"tuned-{key}"] = f"M = {c.m}, σ = {c.sigma:.1f}, α = {c.alpha:.1e}"
    out.update({
        "p3-bk-min-vaf": cell(worst_vaf(paper_rw, "bilinear_koopman"), 2),
        "p3-pinn-min-vaf": cell(worst_vaf(paper_rw, "pinn"), 2),
        "p3-tuned-min-vaf": cell(worst_vaf(tuned_rw, "bilinear_tuned"), 2),
        "h3-ekf-tuned-min-vaf": cell(worst_vaf(tuned_hekf, "bilinear_tuned"), 2),
        "h3-rw-tuned-min-vaf": cell(worst_vaf(tuned_hrw, "bilinear_tuned"), 2),
        "p3-rts-tuned-min-vaf": cell(worst_vaf(tuned_rts, "bilinear_tuned"), 2),
        "h3-ekf-pinn-min-vaf": cell(worst_vaf(holdout_ekf, "pinn"), 2),
        "pinn-beats": "below" if tanks_at_or_below_paper(paper_rw, "pinn", "pinn") == list(TANKS) else "not below",
        "bk-beats": tank_list(tanks_at_or_below_paper(paper_rw, "bilinear_koopman")),
        "tuned-beats": tank_list(tanks_at_or_below_paper(tuned_rw, "bilinear_tuned")),
        "rts-tuned-beats": tank_list(tanks_at_or_below_paper(tuned_rts, "bilinear_tuned")),
        "rts-bk-beats": tank_list(tanks_at_or_below_paper(paper_rts, "bilinear_koopman")),
    })
    return out


def depth_table(columns: dict) -> pd.DataFrame:
    """Mean RMSE over the tanks [cm] at three depths, one group of columns per fitting.

    Parameters
    ----------
    columns : dict
        ``{label: {depth: {model: {tank: scores}}}}`` with depths
        ``"one_step"``, ``"horizon"``, ``"free_run"``; a model missing from
        a column shows "–" there.

    Returns
    -------
    pandas.DataFrame
        Formatted cells.
    """
    heads = {"one_step": "1 step", "horizon": "horizon", "free_run": "free run"}
    names = list(dict.fromkeys(name for depths in columns.values() for name in depths["one_step"]))
    rows = []
    for name in names:
        row = {"Model": _ROW.get(name) or ("Oracle (true plant)" if name == "oracle" else short_label(name))}
        for label, depths in columns.items():
            for d, head in heads.items():
                tanks = depths[d].get(name)  # "–": not fitted for this column
                row[f"{head}, {label}"] = cell(float(np.mean([s["rmse"] for s in tanks.values()])), 3) if tanks else "–"
        rows.append(row)
    return pd.DataFrame(rows)


def depth_findings(columns: dict) -> dict:
    """The cells of :func:`depth_table` the prose quotes, as ``dep-<key>-<depth>-<model>``.

    Parameters
    ----------
    columns : dict
        ``{key: {depth: {model: {tank: scores}}}}``.

    Returns
    -------
    dict
        Findings.
    """
    return {f"dep-{key}-{d}-{name}": cell(float(np.mean([s["rmse"] for s in tanks.values()])), 3)
            for key, depths in columns.items() for d, table in depths.items() for name, tanks in table.items()}


def depth_curves(data, ident, models: dict, stride: int) -> dict:
    """Error against prediction depth of every model on the scored window.

    Parameters
    ----------
    data : IdentificationData
        The record.
    ident : Identified
        The identification run (its estimates and scored window).
    models : dict
        Models by name.
    stride : int
        Data samples per model step.

    Returns
    -------
    dict
        ``{name: (steps, mean RMSE)}`` (:func:`quadtank.evaluation.depth_curve`).
    """
    grid = evaluation.on_grid(data, ident.h_est, stride)
    i0 = grid.index(ident.score_start)
    steps = tuple(k for k in evaluation.DEPTH_STEPS if k < grid.h_est.shape[0] - i0 - 1)
    return {name: evaluation.depth_curve(m, grid.h_est[i0:], grid.u[i0:], grid.h_true[i0:], steps)
            for name, m in models.items()}


def study_findings(studies: dict) -> dict:
    """First and best objective, and trial count, of every study; the PINN study's best settings.

    Parameters
    ----------
    studies : dict
        Optuna studies by name (one named ``"pinn"``).

    Returns
    -------
    dict
        Findings.
    """
    out = {}
    for name, study in studies.items():
        out[f"study-{name}-first"] = float(study.trials[0].value)
        out[f"study-{name}-best"] = float(study.best_value)
        out[f"study-{name}-n"] = len(study.trials)
    out["study-pinn-params"] = ", ".join(f"{k} = {v:.3g}" for k, v in studies["pinn"].best_params.items())
    return out


def default_findings(study, runs: dict) -> dict:
    """The statements of the default-identification section.

    Parameters
    ----------
    study : optuna.Study
        The Koopman study over dictionaries (``space="dictionary"``) on the
        paper's record.
    runs : dict
        ``{key: (Identified, evaluate's result)}`` fitted with
        :meth:`quadtank.identification.Setup.defaults`; a key ``"paper"``
        is the paper protocol.

    Returns
    -------
    dict
        Findings: the study's pick and whether it is the default
        (``default-matches``), its trial counts, and per run the worst VAF
        of the bilinear model (``def-KEY-min-vaf``), its worst spectral
        radius (``def-KEY-worst``) and the stability action
        (``def-KEY-action``), and the linear model's spectral radius
        (``def-KEY-linear-rho``); for ``"paper"`` also the tanks at or below
        the paper's RMSE (``def-paper-beats``) and, with a PINN, the same and
        its worst VAF (``def-paper-pinn-beats``, ``def-paper-pinn-min-vaf``).
    """
    from .tuning import PENALTY, koopman_config

    pick = koopman_config(study)
    default = identification.DEFAULT_KOOPMAN
    done = [t for t in study.trials if t.value is not None]
    out = {"default-koopman": default.describe(), "default-study-pick": pick.describe(),
           "default-matches": "yes" if (pick.families, pick.m) == (default.families, default.m) else "no",
           "default-study-n": len(study.trials), "default-study-best": float(study.best_value),
           "default-study-unstable": sum(t.value >= PENALTY for t in done),
           "default-table2-worst": float(study.trials[0].user_attrs["worst_spectral_radius"])}
    for key, (ident, res) in runs.items():
        out[f"def-{key}-min-vaf"] = cell(worst_vaf(res, "bilinear_koopman"), 2)
        out[f"def-{key}-worst"] = float(ident.stability["worst_spectral_radius"])
        out[f"def-{key}-action"] = ident.stability["action"]
        out[f"def-{key}-n-obs"] = int(ident.models["bilinear_koopman"].n_state)
        out[f"def-{key}-linear-rho"] = koopman.spectral_radius(ident.models["linear_koopman"].A)
    if "paper" in runs:
        res = runs["paper"][1]
        out["def-paper-beats"] = tank_list(tanks_at_or_below_paper(res, "bilinear_koopman"))
        if "pinn" in res["headline"]:
            out["def-paper-pinn-beats"] = tank_list(tanks_at_or_below_paper(res, "pinn", "pinn"))
            out["def-paper-pinn-min-vaf"] = cell(worst_vaf(res, "pinn"), 2)
    return out


def default_table(runs: dict, labels: dict) -> pd.DataFrame:
    """Table III's bilinear row for the default identification, one pair of columns per run, beside the paper's.

    Parameters
    ----------
    runs : dict
        ``{key: (Identified, evaluate's result)}`` as for :func:`default_findings`.
    labels : dict
        Column label by key, in the order of the columns.

    Returns
    -------
    pandas.DataFrame
        Formatted cells.
    """
    return table_iii({label: {"bilinear_default": runs[key][1]["headline"]["bilinear_koopman"]}
                      for key, label in labels.items()}, paper=True)


def collocation_findings(data, runs: dict) -> dict:
    """Hold-out free-run errors of PINNs inside and beyond the range of levels they were trained on.

    Parameters
    ----------
    data : IdentificationData
        The record of ``runs`` (each run may carry its own: ``(ident, result, record)``).
    runs : dict
        ``{key: (Identified, evaluate's result)}`` or ``{key: (Identified, result, record)}``,
        hold-out protocol, each with a ``"pinn"``.

    Returns
    -------
    dict
        Per key: ``col-KEY-min-vaf`` (worst tank), ``col-KEY-in`` and
        ``col-KEY-beyond`` (RMSE [cm] over the (sample, tank) pairs whose true
        level is within, or above, the largest level of that tank in the
        training estimates; "–" when no level is above), ``col-KEY-beyond-share``
        (their share [%]),
        ``col-KEY-top`` (the largest level in training and in the scored
        window, worst tank) and ``col-KEY-train-s`` (training time [s]).
    """
    out = {}
    for key, run in runs.items():
        ident, res = run[0], run[1]
        record = run[2] if len(run) > 2 else data
        top = ident.h_est[: record.index(ident.fit_stop) + 1].max(0)
        truth, pred = res["h_true"], res["predictions"]["pinn"]
        beyond = truth > top
        err = (pred - truth) ** 2
        out[f"col-{key}-min-vaf"] = cell(worst_vaf(res, "pinn"), 2)
        out[f"col-{key}-in"] = float(np.sqrt(np.mean(err[~beyond])))
        out[f"col-{key}-beyond"] = float(np.sqrt(np.mean(err[beyond]))) if beyond.any() else "–"  # nothing beyond
        out[f"col-{key}-beyond-share"] = float(100.0 * beyond.mean())
        i = int(np.argmax(truth.max(0) - top))
        out[f"col-{key}-top"] = f"{top[i]:.2f} cm in training against {truth[:, i].max():.2f} cm on h{i + 1}"
        h = ident.models["pinn"].history
        out[f"col-{key}-train-s"] = h.adam_seconds + h.lbfgs_seconds
    return out


def collocation_table(findings: dict, labels: dict) -> pd.DataFrame:
    """The PINNs of :func:`collocation_findings`, one row each.

    Parameters
    ----------
    findings : dict
        :func:`collocation_findings`'s result.
    labels : dict
        ``{key: (PINN label, estimates label)}`` in row order.

    Returns
    -------
    pandas.DataFrame
        Formatted cells.
    """
    rows = []
    for key, (net, est) in labels.items():
        f = lambda name, key=key: findings[f"col-{key}-{name}"]  # noqa: E731
        rows.append({"PINN": net, "Estimates": est, "worst VAF [%]": f("min-vaf"),
                     "RMSE in range [cm]": cell(f("in"), 3),
                     "RMSE beyond [cm]": f("beyond") if isinstance(f("beyond"), str) else cell(f("beyond"), 3),
                     "beyond [%]": cell(f("beyond-share"), 1), "training [s]": cell(f("train-s"), 0)})
    return pd.DataFrame(rows)


def identification_checks(data, estimates: dict, runs: dict, ekf_tuned: dict) -> dict:
    """Figures the chapter's summary rests on that no table shows.

    Parameters
    ----------
    data : IdentificationData
        The record.
    estimates : dict
        Level estimates by filter name.
    runs : dict
        ``{key: (Identified, results)}``.
    ekf_tuned : dict
        The tuned bilinear model's hold-out result on EKF data.

    Returns
    -------
    dict
        Findings: the largest oracle free-run RMSE over every run, the
        smoother's error as a fraction of the filter's (worst tank), and the
        free-run mean RMSE of the tuned bilinear model and of the two baselines.
    """
    oracle = max(max(s["rmse"] for s in res["depths"]["free_run"]["oracle"].values()) for _, res in runs.values())
    ratio = metrics.rmse(data.h_true, estimates["rts"]) / metrics.rmse(data.h_true, estimates["random_walk"])
    free = {n: float(np.mean([s["rmse"] for s in t.values()]))
            for n, t in runs["ekf"][1]["depths"]["free_run"].items()}
    tuned = float(np.mean([s["rmse"] for s in ekf_tuned["depths"]["free_run"]["bilinear_tuned"].values()]))
    return {"oracle-free-max": float(oracle), "rts-over-rw-max": float(np.max(ratio)),
            "tuned-free-ekf": tuned, "baseline-free-ekf-min": min(free["linear_koopman"], free["linearization"])}


# ----- NMPC -----------------------------------------------------------------------------------------
def nmpc_settings_findings(config, loop) -> dict:
    """Table IV's horizons and the plant's time constants.

    Parameters
    ----------
    config : NMPCConfig
        The NMPC settings.
    loop : LoopConfig
        The closed-loop settings.

    Returns
    -------
    dict
        Findings.
    """
    T = -1 / np.diag(plant.linearize(plant.P_MINUS.h, plant.P_MINUS.v).A)
    return {"np": config.horizon, "nc": config.control_horizon, "horizon-s": config.horizon * loop.dt,
            "period-s": loop.dt, "T1": float(T[0]), "T2": float(T[1]),
            "frac-5s": f"{100 * (1 - np.exp(-config.horizon * loop.dt / T[0])):.0f}"}


def horizon_errors(fitted: dict, data, h_est, stride: int, horizon: int, setup) -> dict:
    """Each model's error over one NMPC horizon on the hold-out window (mean over h1, h2 of the RMSE).

    Parameters
    ----------
    fitted : dict
        Models by name.
    data : IdentificationData
        The record.
    h_est : array_like, shape (n, 4)
        Level estimates [cm].
    stride : int
        Data samples per model step.
    horizon : int
        Depth [steps].
    setup : Setup
        The identification setting (its Koopman ``m``).

    Returns
    -------
    dict
        Findings ``hz-<model>``, ``koop-m``, ``koop-n``.
    """
    grid = evaluation.on_grid(data, h_est, stride)
    i0 = grid.index(data.split)
    out = {}
    for name, model in fitted.items():
        pred = evaluation.k_step(model, grid.h_est[i0:], grid.u[i0:], horizon)
        sc = evaluation.score(grid.h_true[i0 + horizon:], pred)
        out[f"hz-{name}"] = f"{np.mean([sc[t]['rmse'] for t in ('h1', 'h2')]):.3f}"
    out["koop-m"] = setup.koopman.m
    out["koop-n"] = fitted["bilinear_koopman"].n_state
    return out


def dpid_findings(sweep: dict, tau_c: float, gains) -> dict:
    """The DPID sweep's best time constant, the book's choice and its gains.

    Parameters
    ----------
    sweep : dict
        :func:`quadtank.pid.tune_dpid`'s result.
    tau_c : float
        The book's time constant [s].
    gains : PIDGains
        Its gains.

    Returns
    -------
    dict
        Findings, with ``tau-book-over-best``: the chosen candidate's objective over the best's.
    """
    chosen = sweep["objective"][sweep["tau_c"].index(tau_c)] if tau_c in sweep["tau_c"] else float("nan")
    return {"tau-best": sweep["best"], "tau-book": tau_c, "kp1": gains.kp[0], "kp2": gains.kp[1],
            "ti1": gains.ti[0], "ti2": gains.ti[1], "tau-book-over-best": chosen / min(sweep["objective"])}


def table_v_seed0_findings(perf: dict, violations: dict) -> dict:
    """Every cell of the seed-0 Table V, as ``<scenario>-<controller>-<metric>``, and the totals.

    Parameters
    ----------
    perf : dict
        ``{(scenario, controller): performance}``.
    violations : dict
        ``{(scenario, controller): constraint_violation}``.

    Returns
    -------
    dict
        Findings.
    """
    out = {}
    for (scenario, name), p in perf.items():
        oracle = perf[scenario, "oracle"]["rmse"]
        out.update({f"{scenario}-{name}-rmse": f"{p['rmse']:.4f}", f"{scenario}-{name}-nrmse": f"{p['nrmse']:.4f}",
                    f"{scenario}-{name}-ise": f"{p['ise']:.1f}", f"{scenario}-{name}-rtf": f"{p['rtf']:.0f}",
                    f"{scenario}-{name}-med": f"{p['solve_time_median_ms']:.3f}",
                    f"{scenario}-{name}-p99": f"{p['solve_time_p99_ms']:.3f}",
                    f"{scenario}-{name}-fail": f"{p['solver_failures']}",
                    f"{scenario}-{name}-ratio": f"{p['rmse'] / oracle:.3f}"})
    out["failures"] = int(sum(p["solver_failures"] for p in perf.values()))
    out["n-steps"] = next(iter(perf.values()))["steps"]
    out["bounds-violation-max"] = max(v["bounds"] for v in violations.values())
    out["slew-violation-max"] = max(v["slew"] for v in violations.values())
    return out


def table_v_seed0(findings: dict, scenarios=("steps", "sine"),
                  names=("bilinear_koopman", "linear_koopman", "linearization", "pinn", "oracle", "dpid")):
    """Closed-loop performance on one seed beside the paper's Table V.

    Parameters
    ----------
    findings : dict
        :func:`table_v_seed0_findings`.
    scenarios : sequence of str
        Row groups.
    names : sequence of str
        Controllers.

    Returns
    -------
    pandas.DataFrame
        Formatted cells.
    """
    rows = []
    for s in scenarios:
        for n in names:
            f = lambda m, s=s, n=n: findings[f"{s}-{n}-{m}"]  # noqa: E731
            paper = pipeline.PAPER_TABLE_V[s].get(n)
            rows.append({"Scenario": s, "Controller": "Oracle" if n == "oracle" else short_label(n),
                         "RMSE [cm]": f("rmse"), "NRMSE": f("nrmse"), "ISE [cm² s]": f("ise"),
                         "RMSE / oracle": f("ratio"), "RTF": f("rtf"), "median / p99 solve [ms]": f"{f('med')} / {f('p99')}",
                         "failures": f("fail"), "paper RMSE": f"{paper['rmse']}" if paper else "–",
                         "paper ISE": f"{paper['ise']}" if paper else "–", "paper RTF": f"{paper['rtf']}" if paper else "–"})
    return pd.DataFrame(rows)


def converged_findings(conv: results.ClosedLoopResult, rti: results.ClosedLoopResult) -> dict:
    """A converged-SQP run against the real-time iterations on the same seed.

    Parameters
    ----------
    conv : ClosedLoopResult
        The converged run.
    rti : ClosedLoopResult
        The real-time-iteration run.

    Returns
    -------
    dict
        Findings.
    """
    p = results.performance(conv)
    return {"conv-rmse": f"{p['rmse']:.4f}", "conv-med": f"{p['solve_time_median_ms']:.3f}",
            "conv-rtf": f"{p['rtf']:.0f}", "conv-fail": p["solver_failures"],
            "conv-du": f"{np.abs(conv.u - rti.u).max():.3f}",
            "conv-rmse-gap": abs(p["rmse"] - results.performance(rti)["rmse"])}


def rti_speed_table(speed: dict) -> pd.DataFrame:
    """The real-time iteration's cost per sample, by implementation (:func:`quadtank.pipeline.rti_speed`).

    Parameters
    ----------
    speed : dict
        :func:`quadtank.pipeline.rti_speed`.

    Returns
    -------
    pandas.DataFrame
        Formatted cells: the step's median, p99 and worst time, the rest of
        the loop per sample, the whole sample and the RTF.
    """
    rows = []
    for (name, variant), v in speed.items():
        step = 1e6 * v["step"]
        fused_loop = variant.startswith("fused sample")
        rows.append({"Model": short_label(name), "Implementation": variant,
                     "timed call": "whole sample" if fused_loop else "NMPC step",
                     "median [µs]": f"{np.median(step):.0f}", "p99 [µs]": f"{np.percentile(step, 99):.0f}",
                     "worst [µs]": f"{step.max():.0f}",
                     "rest of the loop [µs]": f"{1e6 * v['per_sample'] - np.mean(step):.0f}",
                     "per sample [µs]": f"{1e6 * v['per_sample']:.0f}", "RTF": f"{v['rtf']:.0f}"})
    return pd.DataFrame(rows)


def rti_speed_findings(speed: dict) -> dict:
    """What the chapter quotes from :func:`rti_speed_table`, as ``speed-<model>-<variant>-<figure>``.

    Parameters
    ----------
    speed : dict
        :func:`quadtank.pipeline.rti_speed`.

    Returns
    -------
    dict
        Median, p99 and worst step time [ms], RTF, the speed-up of each
        implementation over ``sqpmethod``, the worst step as a share of the
        sampling period, and the largest input difference to ``sqpmethod``.
    """
    out = {}
    for (name, variant), v in speed.items():
        key = f"speed-{name}-{variant.replace(',', '').replace(' ', '-')}"
        base = speed[name, "sqpmethod"]
        out.update({f"{key}-p50": f"{1e3 * np.median(v['step']):.3f}",
                    f"{key}-p99": f"{1e3 * np.percentile(v['step'], 99):.3f}",
                    f"{key}-worst": f"{1e3 * v['step'].max():.3f}",
                    f"{key}-rtf": f"{v['rtf']:.0f}",
                    f"{key}-gain": f"{base['per_sample'] / v['per_sample']:.1f}",
                    f"{key}-share": f"{100 * v['step'].max() / v['dt']:.2f}",
                    f"{key}-du": f"{np.abs(v['u'] - base['u']).max():.1e}"})
    return out


def estimator_findings(rmse: dict) -> dict:
    """RMSE with each estimator, as ``est-<estimator>-<scenario>-<controller>``.

    Parameters
    ----------
    rmse : dict
        ``{(estimator, scenario, controller): RMSE}``.

    Returns
    -------
    dict
        Findings.
    """
    return {"est-" + "-".join(key): f"{value:.4f}" for key, value in rmse.items()}


def estimator_table(findings: dict, names=("bilinear_koopman", "linearization", "oracle", "dpid")) -> pd.DataFrame:
    """RMSE [cm] with each estimator in the loop.

    Parameters
    ----------
    findings : dict
        :func:`estimator_findings`.
    names : sequence of str
        Controllers.

    Returns
    -------
    pandas.DataFrame
        Formatted cells.
    """
    rows = []
    for s in ("steps", "sine"):
        for n in names:
            rows.append({"Scenario": s, "Controller": "Oracle" if n == "oracle" else short_label(n),
                         "plant EKF": findings[f"est-ekf-{s}-{n}"],
                         "random walk (paper)": findings[f"est-random_walk-{s}-{n}"],
                         "raw measurements": findings[f"est-none-{s}-{n}"]})
    return pd.DataFrame(rows)


def horizon_findings(horizon_perf: dict, sine10: results.ClosedLoopResult, sine25: results.ClosedLoopResult,
                     dt: float) -> dict:
    """RMSE and solve time per (N_p, N_c), and the sinusoid with a 2 s horizon.

    Parameters
    ----------
    horizon_perf : dict
        ``{(N_p, N_c): performance}`` on the step cascade.
    sine10 : ClosedLoopResult
        The sinusoid with ``N_p = 10``.
    sine25 : ClosedLoopResult
        The sinusoid with Table IV's settings.
    dt : float
        Sampling period [s].

    Returns
    -------
    dict
        Findings.
    """
    out = {}
    for (n_p, n_c), p in horizon_perf.items():
        out[f"hor-{n_p}-{n_c}-rmse"] = f"{p['rmse']:.4f}"
        out[f"hor-{n_p}-{n_c}-med"] = f"{p['solve_time_median_ms']:.3f}"
    out["hor-sine-10-rmse"] = f"{results.performance(sine10)['rmse']:.4f}"
    out["hor-sine-10-var"] = f"{results.input_variation(sine10) / results.input_variation(sine25):.1f}"
    out["hor-50-s"] = 50 * dt
    out["hor-10-s"] = 10 * dt
    return out


# ----- statistics ---------------------------------------------------------------------------------
def batch_findings(batches: dict, controllers, seeds) -> dict:
    """Size, duration and failures of the batches.

    Parameters
    ----------
    batches : dict
        :func:`quadtank.batch.run_batch` results by scenario.
    controllers : sequence of str
        The controllers.
    seeds : sequence of int
        The seeds.

    Returns
    -------
    dict
        Findings.
    """
    failures = sum(int(sum(b["metrics"][c]["solver_failures"])) for b in batches.values() for c in controllers)
    return {"n-runs": len(controllers) * len(seeds) * len(batches), "n-seeds": len(seeds),
            "batch-minutes": f"{sum(b['wall_time'] for b in batches.values()) / 60:.1f}",
            "batch-ran": sum(b["ran"] for b in batches.values()), "n-cores": os.cpu_count(), "failures": failures}


def cluster_findings(timing: dict) -> dict:
    """What the statistics chapter quotes from :func:`quadtank.batch.cluster_speedup`.

    Parameters
    ----------
    timing : dict
        :func:`quadtank.batch.cluster_speedup`.

    Returns
    -------
    dict
        Wall time per worker count [s], the speed-up of the largest cluster
        over one worker, the batch's size, and whether the clusters agreed.
    """
    out = {f"speed-dask-{n}": f"{t:.1f}" for n, t in zip(timing["workers"], timing["wall_time"])}
    out["speed-dask-gain"] = f"{timing['wall_time'][0] / timing['wall_time'][-1]:.2f}"
    out["dask-runs"] = timing["runs"]
    out["dask-identical"] = "yes" if timing["identical"] else "no"
    return out


_DIGITS = {"rmse": 4, "nrmse": 4, "ise": 1, "rtf": 0}


def table_v_findings(tables: dict) -> dict:
    """Every cell of Table V over seeds, as ``<scenario>-<controller>-<metric>-<mean|std|ci>``.

    Parameters
    ----------
    tables : dict
        ``{scenario: quadtank.batch.summarize(...)}``.

    Returns
    -------
    dict
        Findings.
    """
    out = {}
    for scenario, table in tables.items():
        for name, per in table.items():
            for metric, s in per.items():
                d = _DIGITS[metric]
                out[f"{scenario}-{name}-{metric}-mean"] = f"{s['mean']:.{d}f}"
                out[f"{scenario}-{name}-{metric}-std"] = f"{s['std']:.{d + 1}f}"
                out[f"{scenario}-{name}-{metric}-ci"] = f"({s['ci'][0]:.{d}f}, {s['ci'][1]:.{d}f})"
    return out


def table_v(findings: dict, controllers, scenarios=("sine", "steps")) -> pd.DataFrame:
    """Table V over seeds beside the paper's means.

    Parameters
    ----------
    findings : dict
        :func:`table_v_findings`.
    controllers : sequence of str
        Controllers, in row order.
    scenarios : sequence of str
        Row groups.

    Returns
    -------
    pandas.DataFrame
        Formatted cells.
    """
    rows = []
    for s in scenarios:
        for n in controllers:
            f = lambda m, s=s, n=n: findings[f"{s}-{n}-{m}"]  # noqa: E731
            paper = pipeline.PAPER_TABLE_V[s].get(n)
            p = lambda m, paper=paper: f"{paper[m]}" if paper else "–"  # noqa: E731
            rows.append({"Scenario": s, "Controller": "Oracle" if n == "oracle" else short_label(n),
                         "RMSE mean": f("rmse-mean"), "RMSE std": f("rmse-std"), "RMSE 99 % CI": f("rmse-ci"),
                         "NRMSE mean": f("nrmse-mean"), "ISE mean": f("ise-mean"), "ISE 99 % CI": f("ise-ci"),
                         "RTF mean": f("rtf-mean"), "RTF 99 % CI": f("rtf-ci"), "paper RMSE": p("rmse"),
                         "paper NRMSE": p("nrmse"), "paper ISE": p("ise"), "paper RTF": p("rtf")})
    return pd.DataFrame(rows)


#: The pairwise comparisons of the statistics chapter: (key, scenario, first, second, label).
CLAIMS = (("steps-koopman-pinn", "steps", "bilinear_koopman", "pinn", "Koopman vs PINN"),
          ("sine-koopman-pinn", "sine", "bilinear_koopman", "pinn", "Koopman vs PINN"),
          ("steps-koopman-dpid", "steps", "bilinear_koopman", "dpid", "Koopman vs DPID"),
          ("steps-pinn-dpid", "steps", "pinn", "dpid", "PINN vs DPID"),
          ("sine-koopman-dpid", "sine", "bilinear_koopman", "dpid", "Koopman vs DPID"),
          ("sine-pinn-dpid", "sine", "pinn", "dpid", "PINN vs DPID"),
          ("steps-koopman-oracle", "steps", "bilinear_koopman", "oracle", "Koopman vs oracle"),
          ("sine-koopman-oracle", "sine", "bilinear_koopman", "oracle", "Koopman vs oracle"),
          ("steps-pinn-oracle", "steps", "pinn", "oracle", "PINN vs oracle"))


def claims(batches: dict, metric: str = "rmse") -> dict:
    """Every comparison of :data:`CLAIMS` (:func:`quadtank.stats.compare` over the seeds).

    Parameters
    ----------
    batches : dict
        Batch results by scenario.
    metric : str
        Metric compared.

    Returns
    -------
    dict
        ``{key: comparison}``.
    """
    return {key: stats.compare(batches[s]["metrics"][a][metric], batches[s]["metrics"][b][metric])
            for key, s, a, b, _ in CLAIMS}


def claims_findings(comparisons: dict, batches: dict, tables: dict) -> dict:
    """The cells of the comparisons table and the verdicts of the text.

    Parameters
    ----------
    comparisons : dict
        :func:`claims`.
    batches : dict
        Batch results by scenario.
    tables : dict
        Table V summaries by scenario.

    Returns
    -------
    dict
        Findings.
    """
    out = {}
    for key, c in comparisons.items():
        out.update({f"{key}-ratio": f"{c['ratio']:.3f}", f"{key}-pw": f"{c['welch_p']:.2g}",
                    f"{key}-pu": f"{c['mannwhitney_p']:.2g}", f"{key}-g": f"{c['hedges_g']:.2f}",
                    f"{key}-rb": f"{c['rank_biserial']:.2f}", f"{key}-verdict": "yes" if c["a_lower"] else "no"})
    speed = {s: stats.compare(batches[s]["metrics"]["bilinear_koopman"]["rtf"], batches[s]["metrics"]["pinn"]["rtf"])
             for s in ("steps", "sine")}
    for s, c in speed.items():
        out[f"{s}-speed-ratio"] = f"{c['ratio']:.1f}"
        out[f"{s}-speed-pw"] = f"{c['welch_p']:.2g}"
    for name in ("bilinear_koopman", "pinn"):
        factor = tables["sine"][name]["rtf"]["mean"] / pipeline.PAPER_TABLE_V["sine"][name]["rtf"]
        out[f"{name.split('_')[-1]}-vs-paper"] = f"{factor:.0f}"
    doubles = all(c["ratio"] >= 2.0 and c["welch_p"] < 0.01 for c in speed.values())
    out["speed-verdict"] = "supported" if doubles else "not supported"
    out["steps-claim-verdict"] = "supported" if comparisons["steps-koopman-pinn"]["a_lower"] else "not supported"
    return out


def claims_table(findings: dict) -> pd.DataFrame:
    """The pairwise comparisons of RMSE over seeds.

    Parameters
    ----------
    findings : dict
        :func:`claims_findings`.

    Returns
    -------
    pandas.DataFrame
        Formatted cells.
    """
    rows = [{"Scenario": s, "Comparison": label, "mean ratio": findings[f"{key}-ratio"],
             "Welch p": findings[f"{key}-pw"], "Mann–Whitney p": findings[f"{key}-pu"],
             "Hedges' g": findings[f"{key}-g"], "rank-biserial r": findings[f"{key}-rb"],
             "first lower?": findings[f"{key}-verdict"]} for key, s, _, _, label in CLAIMS]
    return pd.DataFrame(rows)


def band_findings(bands: dict, scenario: str) -> dict:
    """Mean band width over h1, h2 per controller, and the input activity around the saturated 600 s step.

    Parameters
    ----------
    bands : dict
        :func:`quadtank.batch.bands` by controller.
    scenario : str
        ``"steps"`` or ``"sine"``.

    Returns
    -------
    dict
        Findings.
    """
    out = {f"{scenario}-{name}-band": f"{float(np.mean(v['h_std'][:, :2])):.4f}" for name, v in bands.items()}
    if scenario == "steps":
        w = (bands["pinn"]["t"] >= 595.0) & (bands["pinn"]["t"] <= 630.0)
        chatter = {name: float(np.abs(np.diff(v["u_mean"][w], axis=0)).sum()) for name, v in bands.items()}
        out["chatter-pinn"] = f"{chatter['pinn']:.1f}"
        out["chatter-koopman"] = f"{chatter['bilinear_koopman']:.1f}"
    return out


# ----- plant ---------------------------------------------------------------------------------------
def params_table() -> dict:
    """Table I's values of both settings, as ``p-<field>`` and ``nmp-<field>``.

    Returns
    -------
    dict
        Findings.
    """
    out = {}
    for f in dataclasses.fields(plant.MINIMUM_PHASE):
        out[f"p-{f.name}"] = getattr(plant.MINIMUM_PHASE, f.name)
        out[f"nmp-{f.name}"] = getattr(plant.NON_MINIMUM_PHASE, f.name)
    return out


def plant_findings() -> dict:
    """Steady states, time constants, zeros and relative gains of both settings.

    Returns
    -------
    dict
        Findings, with ``zeros-closed-form-err`` (largest relative gap to
        Johansson's closed form) and ``mp-consistent`` (the minimum-phase
        test agrees with the zeros' sign, for both settings).
    """
    P, NMP = plant.MINIMUM_PHASE, plant.NON_MINIMUM_PHASE
    hs = {"min": plant.steady_state(plant.P_MINUS.v, P), "nmp": plant.steady_state(plant.P_PLUS.v, NMP)}
    v_12_14 = plant.voltages_for_levels(12.0, 14.0, P)
    out = {"hs-min": "(" + ", ".join(f"{x:.2f}" for x in hs["min"]) + ")",
           "v-12-14": "(" + ", ".join(f"{x:.3f}" for x in v_12_14) + ")",
           "v-12-14-err": float(np.abs(plant.steady_state(v_12_14, P)[:2] - [12.0, 14.0]).max())}
    err, consistent = 0.0, True
    for key, params, op in (("min", P, plant.P_MINUS), ("nmp", NMP, plant.P_PLUS)):
        lin = plant.linearize(hs[key], op.v, params)
        z = plant.transmission_zeros(lin)
        closed = plant.zeros_closed_form(hs[key], params)
        err = max(err, float(np.max(np.abs(np.sort(z.real) - np.sort(closed.real)) / np.abs(closed.real))))
        consistent &= plant.is_minimum_phase(params) == bool(np.all(z.real < 0))
        out.update({f"{key}-gsum": float(params.gamma1 + params.gamma2),
                    f"{key}-T": ", ".join(f"{t:.1f}" for t in -1.0 / np.diag(lin.A)),
                    f"{key}-z": ", ".join(f"{s.real:+.4f}" for s in z),
                    f"{key}-rga": float(plant.relative_gain(params)),
                    f"{key}-mp": "yes" if plant.is_minimum_phase(params) else "no",
                    f"{key}-v": ", ".join(f"{x:.2f}" for x in op.v)})
        if key == "nmp":
            out["nmp-rhp-zero"] = float(z.real.max())
    out["zeros-closed-form-err"] = err
    out["mp-consistent"] = "yes" if consistent else "no"
    return out


def step_responses(dt: float = 1.0, n: int = 600):
    """Responses to a +0.5 V step of pump 1 from the steady states of both settings, nonlinear and linearised.

    Parameters
    ----------
    dt : float
        Sampling period of the responses [s].
    n : int
        Samples after the step.

    Returns
    -------
    t : numpy.ndarray
        Times [s].
    nonlinear, linearised : dict
        Level deviations from the steady state by setting name, shape ``(n + 1, 4)`` [cm].
    """
    t = np.arange(n + 1) * dt
    nonlinear, linearised = {}, {}
    for label, params, op in (("minimum phase", plant.MINIMUM_PHASE, plant.P_MINUS),
                              ("non-minimum phase", plant.NON_MINIMUM_PHASE, plant.P_PLUS)):
        hs = plant.steady_state(op.v, params)
        v = np.tile(np.add(op.v, [0.5, 0.0]), (n, 1))
        dlin = plant.linearize(hs, op.v, params, dt=dt)
        h_lin = [hs]
        for k in range(n):
            h_lin.append(dlin.step(h_lin[-1], v[k]))
        nonlinear[label] = plant.simulate(hs, v, dt=dt, params=params) - hs
        linearised[label] = np.array(h_lin) - hs
    return t, nonlinear, linearised


def filter_findings(errors: dict) -> dict:
    """Per-tank errors of the raw measurements and both filters, as ``err-<raw|rw|ekf>-<tank>``.

    Parameters
    ----------
    errors : dict
        ``{"raw measurement", "random-walk KF (paper)", "plant EKF"}`` -> per-tank RMSE.

    Returns
    -------
    dict
        Findings.
    """
    out = {}
    for key, e in zip(("raw", "rw", "ekf"), errors.values()):
        for i in range(4):
            out[f"err-{key}-{i + 1}"] = float(e[i])
    out["ekf-gain-h1"] = float(errors["random-walk KF (paper)"][0] / errors["plant EKF"][0])
    return out


# ----- theory --------------------------------------------------------------------------------------
def edmd_findings(ev, exact, w, ev_bad) -> dict:
    """EDMD's eigenvalues, their error, the recovered eigenfunction and the non-invariant case.

    Parameters
    ----------
    ev : array_like
        Eigenvalues of the fitted matrix, sorted.
    exact : array_like
        The exact ones, sorted alike.
    w : array_like
        The eigenfunction's coefficients, normalised.
    ev_bad : array_like
        Eigenvalues without the :math:`x_1^2` observable.

    Returns
    -------
    dict
        Findings.
    """
    return {"edmd-ev": ", ".join(f"{v:.6f}" for v in ev), "edmd-err": f"{np.abs(np.subtract(ev, exact)).max():.1e}",
            "edmd-w": "({:.3f}, {:.3f}, {:.3f})".format(*w),
            "edmd-ev-bad": ", ".join(f"{v:.4f}" for v in np.sort(np.real(ev_bad))[::-1]),
            "edmd-w-err": float(np.abs(np.subtract(w, [0.0, 1.0, -1.0])).max())}


def toy_findings(x, fits: dict, runs: dict) -> dict:
    """The linear and bilinear fits of the control-affine toy and their free-run errors.

    Parameters
    ----------
    x : array_like
        The toy's states.
    fits : dict
        ``{"linear": LinearKoopman, "bilinear": BilinearKoopman}``.
    runs : dict
        Their free runs, by the same keys.

    Returns
    -------
    dict
        Findings.
    """
    err = {k: float(np.sqrt(np.mean((run - x) ** 2))) for k, run in runs.items()}
    b, lin = fits["bilinear"], fits["linear"]
    return {"toy-lin": f"{err['linear']:.3f}", "toy-bil": f"{err['bilinear']:.1e}",
            "toy-coef": f"a = {b.A[0, 0]:.4f}, b = {b.B[0][0, 0]:.4f}, c = {b.D[0, 0]:.4f}",
            "toy-lin-coef": f"A = {lin.A[0, 0]:.3f}, B = {lin.B[0, 0]:.3f}",
            "toy-range": f"{np.min(x):.2f} to {np.max(x):.2f}", "toy-bil-err": err["bilinear"],
            "toy-lin-err": err["linear"]}


def one_tank_findings(pinns: dict) -> dict:
    """The one-tank networks' largest error beyond the data and their ODE residuals.

    Parameters
    ----------
    pinns : dict
        :func:`quadtank.examples.one_tank_pinn` results by physics weight (0 and 1).

    Returns
    -------
    dict
        Findings.
    """
    beyond = {w: float(np.max(np.abs(r.h_pred - r.h_true)[r.t > 60.0])) for w, r in pinns.items()}
    return {"pinn-beyond-0": f"{beyond[0.0]:.2f}", "pinn-beyond-1": f"{beyond[1.0]:.3f}",
            "pinn-res-0": f"{pinns[0.0].residual_rms:.3f}", "pinn-res-1": f"{pinns[1.0].residual_rms:.4f}",
            "tank-final": f"{pinns[1.0].h_true[-1]:.2f}"}


def receding_findings(sol, predicted, run) -> dict:
    """The receding-horizon demonstration: first input, final level and predicted end level.

    Parameters
    ----------
    sol : Solution
        The NMPC's solve at t = 0.
    predicted : numpy.ndarray
        Its predicted levels.
    run : ClosedLoopResult
        The closed-loop run.

    Returns
    -------
    dict
        Findings.
    """
    return {"mpc-u0": f"({sol.u[0]:.2f}, {sol.u[1]:.2f})", "mpc-h1-30": f"{run.h[-1, 0]:.2f}",
            "mpc-pred-end": f"{predicted[-1, 0]:.2f}"}


# ----- robustness ------------------------------------------------------------------------------
def _mean_ci(values, digits: int) -> str:
    s = stats.summary(values) if len(values) > 1 else {"mean": float(values[0]), "ci": (float("nan"),) * 2}
    if not np.isfinite(s["ci"][0]):
        return f"{s['mean']:.{digits}f}"
    return f"{s['mean']:.{digits}f} ({s['ci'][0]:.{digits}f}, {s['ci'][1]:.{digits}f})"


def robustness_table(study: dict, formulation: str) -> pd.DataFrame:
    """Steady-state offset per plant and controller: mean over seeds and its 99 % confidence interval [cm].

    Parameters
    ----------
    study : dict
        :func:`quadtank.robustness.run_study`.
    formulation : str
        ``"paper"`` or ``"offset_free"``.

    Returns
    -------
    pandas.DataFrame
        Formatted cells; one row per plant.
    """
    per = study["runs"][formulation]
    rows = []
    for case, label in study["cases"].items():
        row = {"Plant": label}
        for name in study["controllers"]:
            row[short_label(name)] = _mean_ci(per[case][name]["offset"], 4)
        rows.append(row)
    return pd.DataFrame(rows)


def recovery_table(study: dict) -> pd.DataFrame:
    """After pump 1 loses gain: recovery time into the band and the offset, both formulations, per controller.

    Parameters
    ----------
    study : dict
        :func:`quadtank.robustness.run_study`.

    Returns
    -------
    pandas.DataFrame
        Formatted cells; one row per controller.
    """
    rows = []
    for name in study["controllers"]:
        row = {"Controller": short_label(name)}
        for form, label in (("paper", "paper"), ("offset_free", "offset-free")):
            cell_ = study["runs"][form]["disturbance"][name]
            rec = np.asarray(cell_["recovery"], dtype=float)
            row[f"recovery, {label} [s]"] = (_mean_ci(rec, 1) if np.all(np.isfinite(rec))
                                             else f"not back ({int(np.sum(~np.isfinite(rec)))} of {rec.size} seeds)")
            row[f"offset, {label} [cm]"] = _mean_ci(cell_["offset"], 4)
        rows.append(row)
    return pd.DataFrame(rows)


def effort_offset(config=None, point: plant.OperatingPoint = plant.P_MINUS) -> float:
    r"""The offset the paper's :math:`\|u\|_R^2` term alone leaves at a steady state, on a perfect model [cm].

    At a steady state with every prediction at rest, the cost per step is
    :math:`e^\top Q e + u^\top R u` with :math:`e = r - h(u)`; its minimum
    has :math:`K^\top Q e = R u` (``K`` the DC gain of the linearisation),
    so :math:`e = (K^\top Q)^{-1} R u`.

    Parameters
    ----------
    config : NMPCConfig, optional
        The NMPC's weights (Table IV's by default).
    point : OperatingPoint
        Where the gain is taken and ``u`` is.

    Returns
    -------
    float
        The larger of the two tanks' offsets [cm].
    """
    from . import nmpc

    config = nmpc.NMPCConfig() if config is None else config
    K = plant.dc_gain(plant.linearize(point.h, point.v))[:2]
    Q = np.diag(np.asarray(config.q, dtype=float)[:2])
    e = np.linalg.solve(K.T @ Q, config.r * np.asarray(point.v, dtype=float))
    return float(np.max(np.abs(e)))


def robustness_findings(study: dict, cascade: dict, models=("bilinear_koopman", "pinn", "oracle")) -> dict:
    """What the robustness chapter quotes: offsets, recovery, failures, and the cost on the step cascade.

    Parameters
    ----------
    study : dict
        :func:`quadtank.robustness.run_study`.
    cascade : dict
        ``{"paper": run_batch(...), "offset_free": run_batch(...)}`` on the step cascade, nominal plant.
    models : sequence of str
        The NMPCs the headline figures are about (those present).

    Returns
    -------
    dict
        Findings.
    """
    names = study["controllers"]
    nmpcs = [n for n in names if n != "dpid"]
    heads = [n for n in models if n in names]
    paper, free = study["runs"]["paper"], study["runs"]["offset_free"]
    mismatch = [c for c in study["cases"] if c != "nominal"]
    mean = lambda v: float(np.mean(v))  # noqa: E731
    out = {
        "rb-n-seeds": len(study["seeds"]), "rb-n-cases": len(study["cases"]),
        "rb-n-runs": sum(len(names) * len(study["seeds"]) * (len(study["cases"]) + 1) for _ in study["runs"]),
        "rb-minutes": f"{study['wall_time'] / 60:.1f}", "rb-ran": study["ran"],
        "rb-paper-nominal": ", ".join(f"{mean(paper['nominal'][n]['offset']):.3f}" for n in names),
        "rb-paper-mismatch-min": f"{min(mean(paper[c][n]['offset']) for c in mismatch for n in nmpcs):.2f}",
        "rb-paper-mismatch-max": f"{max(mean(paper[c][n]['offset']) for c in mismatch for n in nmpcs):.2f}",
        "rb-dpid-mismatch-max": (f"{max(mean(paper[c]['dpid']['offset']) for c in mismatch):.2f}"
                                 if "dpid" in names else "–"),
        "rb-free-max": f"{max(mean(free[c][n]['offset']) for c in study['cases'] for n in heads):.4f}",
        "rb-free-all-max": f"{max(mean(free[c][n]['offset']) for c in study['cases'] for n in nmpcs):.4f}",
        "rb-free-seed-max": f"{max(max(free[c][n]['offset']) for c in study['cases'] for n in nmpcs):.4f}",
        "rb-free-last-max": f"{max(mean(free[c][n]['offset_last']) for c in study['cases'] for n in heads):.3f}",
        "rb-effort-offset": f"{effort_offset():.1e}",
        "rb-failures": sum(int(sum(per[c][n]["failures"])) for per in study["runs"].values()
                           for c in per for n in names),
        "rb-violation": f"{max(max(per[c][n]['violation']) for per in study['runs'].values() for c in per for n in names):.1e}",
    }
    rec = [r for n in heads for r in free["disturbance"][n]["recovery"]]
    out["rb-recovery-max"] = f"{max(rec):.1f}" if np.all(np.isfinite(rec)) else "inf"
    out["rb-recovery-paper"] = ("never" if not any(np.isfinite(r) for n in nmpcs
                                                   for r in paper["disturbance"][n]["recovery"]) else "sometimes")
    out["rb-change-time"] = f"{study['change'].time:g}"
    for form, b in cascade.items():
        for n in names:
            out[f"rb-steps-{form}-{n}"] = f"{mean(b['metrics'][n]['rmse']):.4f}"
    ratios = [mean(cascade["offset_free"]["metrics"][n]["rmse"]) / mean(cascade["paper"]["metrics"][n]["rmse"])
              for n in nmpcs]
    out["rb-steps-ratio-max"] = f"{max(ratios):.3f}"
    return out


def rim_findings(data, runs: dict, height: float = plant.RIG_HEIGHT) -> dict:
    """Where the identification record would spill over a real rig, and what the soft level limit changes.

    Parameters
    ----------
    data : IdentificationData
        The identification record (simulated without a rim).
    runs : dict
        :func:`quadtank.robustness.rim_runs`.
    height : float
        The rig's tank height [cm].

    Returns
    -------
    dict
        Findings.
    """
    h = data.h_true
    over = h > height
    worst = int(np.argmax(h.max(axis=0)))
    first = float(data.t[np.flatnonzero(over.any(axis=1))[0]]) if over.any() else float("nan")
    out = {"rim-height": f"{height:g}", "rim-record-max": f"{h.max():.1f}", "rim-record-tank": f"h{worst + 1}",
           "rim-record-share": f"{100 * over.any(axis=1).mean():.1f}",
           "rim-record-tanks": ", ".join(f"h{i + 1}" for i in range(4) if over[:, i].any()) or "none",
           "rim-record-first": f"{first:.0f}"}
    for key, res in (("nolimit", runs["no limit"]), ("limit", runs["soft limit"])):
        out[f"rim-{key}-max"] = f"{res.h.max():.2f}"
        out[f"rim-{key}-spill"] = int(np.sum(res.h >= height - 1e-9))
        out[f"rim-{key}-failures"] = res.failures
    return out


def robustness_tests(study: dict, alpha: float = 0.01) -> dict:
    """Offset-free against the paper's formulation, per plant and controller: Table V's tests on the offsets.

    Parameters
    ----------
    study : dict
        :func:`quadtank.robustness.run_study`.
    alpha : float
        Level of the Welch and Mann-Whitney tests.

    Returns
    -------
    dict
        ``{(case, controller): quadtank.stats.compare(offset_free, paper)}``.
    """
    free, paper = study["runs"]["offset_free"], study["runs"]["paper"]
    cases = list(study["cases"]) + ["disturbance"]
    return {(c, n): stats.compare(free[c][n]["offset"], paper[c][n]["offset"], alpha)
            for c in cases for n in study["controllers"]}


def robustness_tests_table(study: dict, tests: dict) -> pd.DataFrame:
    """:func:`robustness_tests` as a table: the ratio of the mean offsets, and whether it is significant.

    Parameters
    ----------
    study : dict
        :func:`quadtank.robustness.run_study`.
    tests : dict
        :func:`robustness_tests`.

    Returns
    -------
    pandas.DataFrame
        One row per plant (and the disturbance), one column per controller.
    """
    labels = dict(study["cases"], disturbance="pump 1 gain step")
    rows = []
    for case, label in labels.items():
        row = {"Plant": label}
        for name in study["controllers"]:
            t = tests[case, name]
            verdict = "lower" if t["a_lower"] else ("higher" if t["mean_a"] > t["mean_b"] and t["welch_p"] < 0.01
                                                    and t["mannwhitney_p"] < 0.01 else "no difference")
            row[short_label(name)] = f"{t['ratio']:.2f} ({verdict})"
        rows.append(row)
    return pd.DataFrame(rows)


def robustness_tests_findings(study: dict, tests: dict) -> dict:
    """How many comparisons :func:`robustness_tests` decides for the offset-free formulation.

    Parameters
    ----------
    study : dict
        :func:`quadtank.robustness.run_study`.
    tests : dict
        :func:`robustness_tests`.

    Returns
    -------
    dict
        Findings.
    """
    changed = [k for k in tests if k[0] != "nominal"]
    nominal = [k for k in tests if k[0] == "nominal"]
    return {"rb-tests-changed": f"{sum(tests[k]['a_lower'] for k in changed)} of {len(changed)}",
            "rb-tests-changed-all": "yes" if all(tests[k]["a_lower"] for k in changed) else "no",
            "rb-tests-nominal-ratio-max": f"{max(tests[k]['ratio'] for k in nominal):.2f}",
            "rb-tests-nominal-ratio-min": f"{min(tests[k]['ratio'] for k in nominal):.2f}"}


# ----- the non-minimum-phase setting ------------------------------------------------------------
def nonminimum_setting(levels) -> dict:
    """The non-minimum-phase plant's zeros and relative gain at P+, and the voltages each set-point needs.

    Parameters
    ----------
    levels : sequence of (float, float)
        Set-points of :math:`h_1, h_2` [cm].

    Returns
    -------
    dict
        Findings: ``nmp-zero`` (the right-half-plane zero [rad/s]), ``nmp-zero-time``
        (its time constant [s]), ``nmp-rga``, ``nmp-v-min``, ``nmp-v-max`` (over the set-points [V]).
    """
    P = plant.NON_MINIMUM_PHASE
    hs = plant.steady_state(plant.P_PLUS.v, P)
    zeros = np.real(plant.transmission_zeros(plant.linearize(hs, plant.P_PLUS.v, P)))
    z = float(zeros.max())
    volts = np.array([plant.voltages_for_levels(r1, r2, P) for r1, r2 in levels])
    return {"nmp-zero": f"{z:.4f}", "nmp-zero-time": f"{1 / z:.0f}", "nmp-rga": f"{plant.relative_gain(P):.2f}",
            "nmp-v-min": f"{volts.min():.2f}", "nmp-v-max": f"{volts.max():.2f}"}


def nonminimum_table(study: dict) -> pd.DataFrame:
    """Steady-state offset per formulation and controller on the non-minimum-phase plant [cm].

    Parameters
    ----------
    study : dict
        :func:`quadtank.robustness.nonminimum_study`.

    Returns
    -------
    pandas.DataFrame
        Formatted cells, mean over seeds with the 99 % confidence interval; one row per formulation.
    """
    from .robustness import NONMINIMUM_FORMULATIONS

    rows = []
    for form in NONMINIMUM_FORMULATIONS:
        per = study["runs"][form.name]["nonminimum"]
        row = {"Formulation": form.label}
        for name in study["controllers"]:
            row[short_label(name)] = _mean_ci(per[name]["offset"], 4)
        rows.append(row)
    return pd.DataFrame(rows)


def nonminimum_tests(study: dict, alpha: float = 0.01) -> dict:
    """Offset-free (with the steady-state term) against the paper's formulation, per controller, on the offsets.

    Parameters
    ----------
    study : dict
        :func:`quadtank.robustness.nonminimum_study`.
    alpha : float
        Level of the Welch and Mann-Whitney tests.

    Returns
    -------
    dict
        ``{controller: quadtank.stats.compare(offset_free, paper)}``.
    """
    free, paper = study["runs"]["offset_free"]["nonminimum"], study["runs"]["paper"]["nonminimum"]
    return {n: stats.compare(free[n]["offset"], paper[n]["offset"], alpha) for n in study["controllers"]}


def horizon_table(runs: dict) -> pd.DataFrame:
    """:func:`quadtank.robustness.horizon_study` as a table.

    Parameters
    ----------
    runs : dict
        ``{label: cell}`` of :func:`quadtank.robustness.horizon_study`.

    Returns
    -------
    pandas.DataFrame
        One row per setting: horizon, steady-state offset, RMSE, solver failures.
    """
    return pd.DataFrame([{"NMPC": label, "horizon [s]": f"{c['horizon_s']:g}", "offset [cm]": f"{c['offset']:.4f}",
                          "RMSE [cm]": f"{c['rmse']:.3f}", "failures": int(c["failures"])} for label, c in runs.items()])


def nonminimum_findings(study: dict, tests: dict, horizons: dict, short: dict,
                        models=("bilinear_koopman", "oracle")) -> dict:
    """What the non-minimum-phase chapter states, computed.

    Parameters
    ----------
    study : dict
        :func:`quadtank.robustness.nonminimum_study`.
    tests : dict
        :func:`nonminimum_tests`.
    horizons : dict
        :func:`quadtank.robustness.horizon_study` on the long steps.
    short : dict
        The same with the chosen NMPC on the step cascade's 200 s steps.
    models : sequence of str
        The NMPCs whose offset the chapter bounds first.

    Returns
    -------
    dict
        Findings.
    """
    free, paper = study["runs"]["offset_free"]["nonminimum"], study["runs"]["paper"]["nonminimum"]
    nmpcs = [n for n in study["controllers"] if n != "dpid"]
    mean = {n: float(np.mean(free[n]["offset"])) for n in study["controllers"]}
    out = {f"nmp-free-{n}": f"{mean[n]:.4f}" for n in study["controllers"]}
    out.update({f"nmp-paper-{n}": f"{np.mean(paper[n]['offset']):.2f}" for n in study["controllers"]})
    out["nmp-free-max"] = f"{max(mean[n] for n in models if n in mean):.4f}"
    out["nmp-free-all-max"] = f"{max(mean[n] for n in nmpcs):.4f}"
    out["nmp-paper-min"] = f"{min(np.mean(paper[n]['offset']) for n in nmpcs):.2f}"
    out["nmp-free-rmse-max"] = f"{max(np.mean(free[n]['rmse']) for n in nmpcs):.3f}"
    out["nmp-tests"] = f"{sum(tests[n]['a_lower'] for n in nmpcs)} of {len(nmpcs)}"
    out["nmp-tests-all"] = "yes" if all(tests[n]["a_lower"] for n in nmpcs) else "no"
    everything = [c for per in study["runs"].values() for cells in per.values() for c in cells.values()]
    out["nmp-failures"] = int(sum(sum(c["failures"]) for c in everything))
    out["nmp-violation"] = f"{max(max(c['violation']) for c in everything):.1e}"
    out["nmp-n-seeds"] = len(study["seeds"])
    out["nmp-n-runs"] = sum(len(c["offset"]) for c in everything)
    for i, c in enumerate(horizons.values()):
        out[f"nmp-hz-{i}-offset"] = f"{c['offset']:.4f}" if c["offset"] < 0.1 else f"{c['offset']:.2f}"
    (c200,) = short.values()
    out["nmp-short-offset"] = f"{c200['offset']:.2f}"
    return out
