"""The tables and findings of the generalisation chapter (the default identification, its certificate) and of
the collocation chapter (the collocation PINN)."""

from __future__ import annotations

import pandas as pd

from quadtank import koopman
from quadtank.models import evaluation
from quadtank.studies import book_models
from quadtank.sysid import experiment, tuning

from .glue import cell, tank_list
from .identification import table_iii

__all__ = ["default_findings", "certificate_findings", "default_table", "collocation_findings", "collocation_table"]


def default_findings(study, runs: dict) -> dict:
    """The statements of the default-identification section.

    Parameters
    ----------
    study : optuna.Study
        The Koopman study over dictionaries (``space="dictionary"``) on the
        paper's record.
    runs : dict
        ``{key: (Identified, evaluate's result)}`` fitted with
        :meth:`quadtank.sysid.experiment.Setup.defaults`; a key ``"paper"``
        is the paper protocol.

    Returns
    -------
    dict
        Findings: the study's pick and whether it is the default
        (``default-matches``), its trial counts, and per run the worst VAF
        of the bilinear model (``def-KEY-min-vaf``), its worst spectral
        radius (``def-KEY-worst``), the stability action
        (``def-KEY-action``), the decay rate its certificate proves
        (``def-KEY-cert-rho``; ``"not sought"`` with ``stability="off"``) and
        the linear model's spectral radius (``def-KEY-linear-rho``); for ``"paper"`` also the tanks at or below
        the paper's RMSE (``def-paper-beats``) and, with a PINN, the same and
        its worst VAF (``def-paper-pinn-beats``, ``def-paper-pinn-min-vaf``).
    """
    pick, s = tuning.koopman_config(study), tuning.summary(study)
    default = experiment.DEFAULT_KOOPMAN
    out = {"default-koopman": default.describe(), "default-study-pick": pick.describe(),
           "default-matches": "yes" if (pick.families, pick.m) == (default.families, default.m) else "no",
           "default-study-n": s["n"], "default-study-best": s["best"], "default-study-unstable": s["unstable"],
           "default-table2-worst": float(study.trials[0].user_attrs["worst_spectral_radius"])}
    for key, (ident, res) in runs.items():
        out[f"def-{key}-min-vaf"] = cell(evaluation.worst_vaf(res, "bilinear_koopman"), 2)
        out[f"def-{key}-worst"] = float(ident.stability["worst_spectral_radius"])
        out[f"def-{key}-action"] = ident.stability["action"]
        out[f"def-{key}-n-obs"] = int(ident.models["bilinear_koopman"].n_state)
        out[f"def-{key}-linear-rho"] = koopman.spectral_radius(ident.models["linear_koopman"].A)
        rate = ident.stability["rate"]
        out[f"def-{key}-cert-rho"] = "not sought" if rate is None else float(rate)
    if "paper" in runs:
        res = runs["paper"][1]
        out["def-paper-beats"] = tank_list(book_models.tanks_at_or_below_paper(res, "bilinear_koopman"))
        if "pinn" in res["headline"]:
            out["def-paper-pinn-beats"] = tank_list(book_models.tanks_at_or_below_paper(res, "pinn", "pinn"))
            out["def-paper-pinn-min-vaf"] = cell(evaluation.worst_vaf(res, "pinn"), 2)
    return out


def certificate_findings(checked, proven, certificate: koopman.Certificate, scores: dict) -> dict:
    """What the frozen-input grid checks and what a certificate proves, on one record.

    Parameters
    ----------
    checked : Identified
        The fit with ``stability="off"``: the ridge regression as it is.
    proven : Identified
        The same record and settings with ``stability="enforce"``.
    certificate : quadtank.koopman.Certificate
        :func:`quadtank.koopman.certify` of ``checked``'s bilinear model.
    scores : dict
        ``{"checked": evaluate's result, "proven": evaluate's result}``.

    Returns
    -------
    dict
        ``cert-free-worst`` (the grid's worst spectral radius of the ridge
        fit), ``cert-free-corner-rho`` (the largest at the box's corners),
        ``cert-free-certified`` (``"yes"`` or ``"no"``), ``cert-free-min-vaf``;
        for the enforced fit ``cert-action``, ``cert-regressor``,
        ``cert-rho`` (the proven rate per step), ``cert-worst``,
        ``cert-n-obs`` and ``cert-min-vaf``.
    """
    return {"cert-free-worst": float(checked.stability["worst_spectral_radius"]),
            "cert-free-corner-rho": float(certificate.corner_radius),
            "cert-free-certified": "yes" if certificate.certified else "no",
            "cert-free-min-vaf": cell(evaluation.worst_vaf(scores["checked"], "bilinear_koopman"), 2),
            "cert-action": proven.stability["action"], "cert-regressor": proven.stability["regressor"],
            "cert-rho": float(proven.stability["rate"]), "cert-worst": float(proven.stability["worst_spectral_radius"]),
            "cert-n-obs": int(proven.models["bilinear_koopman"].n_state),
            "cert-min-vaf": cell(evaluation.worst_vaf(scores["proven"], "bilinear_koopman"), 2)}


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


def collocation_findings(runs: dict, splits: dict) -> dict:
    """Hold-out free-run errors of PINNs inside and beyond the range of levels they were trained on.

    Parameters
    ----------
    runs : dict
        ``{key: (Identified, evaluate's result, ...)}``, hold-out protocol, each with a ``"pinn"``.
    splits : dict
        :func:`quadtank.sysid.identification.beyond_training` of each run's PINN, by the same keys.

    Returns
    -------
    dict
        Per key: ``col-KEY-min-vaf`` (worst tank), ``col-KEY-in`` and
        ``col-KEY-beyond`` (RMSE [cm] within, or above, the training range;
        "–" when no level is above), ``col-KEY-beyond-share`` (their share
        [%]), ``col-KEY-top`` (the largest level in training and in the
        scored window, worst tank) and ``col-KEY-train-s`` (training time [s]).
    """
    out = {}
    for key, run in runs.items():
        ident, res, split = run[0], run[1], splits[key]
        out[f"col-{key}-min-vaf"] = cell(evaluation.worst_vaf(res, "pinn"), 2)
        out[f"col-{key}-in"] = split["in"]
        out[f"col-{key}-beyond"] = split["beyond"] if split["share"] > 0 else "–"  # nothing beyond
        out[f"col-{key}-beyond-share"] = split["share"]
        out[f"col-{key}-top"] = (f"{split['top']:.2f} cm in training against {split['reached']:.2f} cm "
                                 f"on h{split['tank'] + 1}")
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
