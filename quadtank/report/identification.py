"""The identification chapter's tables and findings: Table III, errors against depth, the studies, the PINNs."""

from __future__ import annotations

import numpy as np
import pandas as pd

from quadtank import koopman
from quadtank.core.names import short_label
from quadtank.models import evaluation
from quadtank.studies import book_models
from quadtank.sysid import tuning

from .glue import cell, tank_list

__all__ = ["estimate_errors", "dictionary_facts", "spectra_findings",
           "table_iii", "table_iii_findings", "depth_table", "depth_findings", "study_findings",
           "identification_checks"]


def estimate_errors(errors: dict, dt: float, stride: int, horizon: int) -> dict:
    """The filters' errors against the true levels and the sampling facts the chapter quotes.

    Parameters
    ----------
    errors : dict
        Per-tank RMSE of each filter's estimates [cm] (:func:`quadtank.data.metrics.rmse`), by filter name.
    dt : float
        Sampling period of the record [s].
    stride : int
        Data samples per model step.
    horizon : int
        NMPC horizon [steps].

    Returns
    -------
    dict
        Findings.
    """
    out = {"period": dt * stride, "horizon-s": dt * stride * horizon}
    for name, err in errors.items():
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
    rank = koopman.lifted_rank(dictionary, h_train)
    return {"n-obs": dictionary.size, "z-rank": rank}


def spectra_findings(runs: dict, spectra: dict) -> dict:
    """Spectral radii, fit and training times of every identification run.

    Parameters
    ----------
    runs : dict
        ``{key: (Identified, results)}``.
    spectra : dict
        :func:`quadtank.sysid.identification.spectra` of each run's bilinear model, by the same keys.

    Returns
    -------
    dict
        Findings.
    """
    out = {}
    for key, (ident, _) in runs.items():
        bk = ident.models["bilinear_koopman"]
        sp = spectra[key]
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


_ROW = {"bilinear_koopman": "Bilinear Koopman (Table II)", "bilinear_tuned": "Bilinear Koopman (tuned)",
        "bilinear_default": "Bilinear Koopman (default)"}
#: Rows of the paper's Table III a row of ours is compared with, where the names differ.
_PAPER_ROW = {"bilinear_default": "bilinear_koopman"}


def table_iii(columns: dict, paper: bool = False) -> pd.DataFrame:
    """Table III: RMSE [cm] and VAF [%] per model and tank, one pair of columns per fitting.

    Parameters
    ----------
    columns : dict
        ``{column label: {model: {tank: scores}}}`` (see :func:`quadtank.sysid.identification.combine`);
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
        for i, tank in enumerate(evaluation.TANKS):
            row = {"Model": (_ROW.get(name) or short_label(name)) if i == 0 else "", "Tank": f"$h_{i + 1}$"}
            for label, table in columns.items():
                s = table[name][tank] if name in table else None  # a model not fitted for this column
                row[f"RMSE, {label}"] = cell(s["rmse"], 4) if s else "–"
                row[f"VAF, {label}"] = cell(s["vaf"], 2) if s else "–"
            if paper:
                ref = book_models.PAPER_TABLE_III.get(_PAPER_ROW.get(name, name))
                row["paper RMSE"] = f"{ref['rmse'][i]:.4f}" if ref else "–"
                row["paper VAF"] = f"{ref['vaf'][i]:.2f}" if ref else "–"
            rows.append(row)
    return pd.DataFrame(rows)


def table_iii_findings(scores: dict, tuned: dict, configs: dict) -> dict:
    """The statements of the chapter's Table III paragraphs.

    Parameters
    ----------
    scores : dict
        Results by setting: ``"paper"`` and ``"paper_rts"`` (the paper
        protocol on the random-walk filter and on the smoother), ``"rw"``
        and ``"ekf"`` (hold-out on the random-walk filter and on the EKF).
    tuned : dict
        The tuned bilinear model's results, by the same settings.
    configs : dict
        Tuned :class:`~quadtank.sysid.experiment.KoopmanConfig` by filter name.

    Returns
    -------
    dict
        Findings.
    """
    missing = [k for k in ("paper", "paper_rts", "rw", "ekf") if k not in scores or k not in tuned]
    if missing:
        raise ValueError(f"scores: the settings {missing} are missing (from scores or tuned)")
    paper_rw, paper_rts, holdout_ekf = scores["paper"], scores["paper_rts"], scores["ekf"]
    tuned_rw, tuned_rts, tuned_hrw, tuned_hekf = tuned["paper"], tuned["paper_rts"], tuned["rw"], tuned["ekf"]
    out = {}
    for key, name in (("rw", "random_walk"), ("rts", "rts"), ("ekf", "ekf")):
        c = configs[name]
        out[f"tuned-{key}"] = f"M = {c.m}, σ = {c.sigma:.1f}, α = {c.alpha:.1e}"
    out.update({
        "p3-bk-min-vaf": cell(evaluation.worst_vaf(paper_rw, "bilinear_koopman"), 2),
        "p3-pinn-min-vaf": cell(evaluation.worst_vaf(paper_rw, "pinn"), 2),
        "p3-tuned-min-vaf": cell(evaluation.worst_vaf(tuned_rw, "bilinear_tuned"), 2),
        "h3-ekf-tuned-min-vaf": cell(evaluation.worst_vaf(tuned_hekf, "bilinear_tuned"), 2),
        "h3-rw-tuned-min-vaf": cell(evaluation.worst_vaf(tuned_hrw, "bilinear_tuned"), 2),
        "p3-rts-tuned-min-vaf": cell(evaluation.worst_vaf(tuned_rts, "bilinear_tuned"), 2),
        "h3-ekf-pinn-min-vaf": cell(evaluation.worst_vaf(holdout_ekf, "pinn"), 2),
        "pinn-beats": ("below" if book_models.tanks_at_or_below_paper(paper_rw, "pinn", "pinn") == list(evaluation.TANKS)
                       else "not below"),
        "bk-beats": tank_list(book_models.tanks_at_or_below_paper(paper_rw, "bilinear_koopman")),
        "tuned-beats": tank_list(book_models.tanks_at_or_below_paper(tuned_rw, "bilinear_tuned")),
        "rts-tuned-beats": tank_list(book_models.tanks_at_or_below_paper(tuned_rts, "bilinear_tuned")),
        "rts-bk-beats": tank_list(book_models.tanks_at_or_below_paper(paper_rts, "bilinear_koopman")),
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
        s = tuning.summary(study)
        out.update({f"study-{name}-first": s["first"], f"study-{name}-best": s["best"], f"study-{name}-n": s["n"]})
    out["study-pinn-params"] = ", ".join(f"{k} = {v:.3g}" for k, v in studies["pinn"].best_params.items())
    return out


def identification_checks(errors: dict, runs: dict, ekf_tuned: dict) -> dict:
    """Figures the chapter's summary rests on that no table shows.

    Parameters
    ----------
    errors : dict
        Per-tank RMSE of each filter's estimates [cm], by filter name.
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
    ratio = np.asarray(errors["rts"]) / np.asarray(errors["random_walk"])
    free = {n: float(np.mean([s["rmse"] for s in t.values()]))
            for n, t in runs["ekf"][1]["depths"]["free_run"].items()}
    tuned = float(np.mean([s["rmse"] for s in ekf_tuned["depths"]["free_run"]["bilinear_tuned"].values()]))
    return {"oracle-free-max": float(oracle), "rts-over-rw-max": float(np.max(ratio)),
            "tuned-free-ekf": tuned, "baseline-free-ekf-min": min(free["linear_koopman"], free["linearization"])}
