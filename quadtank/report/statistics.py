"""The statistics chapter's findings: Table V over seeds, the pairwise comparisons, the bands."""

from __future__ import annotations

import numpy as np
import pandas as pd

from quadtank.studies import book_models

from .glue import metrics_as_rows

__all__ = ["CLAIMS", "SPEED", "batch_findings", "cluster_findings", "table_v_findings", "table_v", "claims_findings",
           "claims_table", "band_findings"]


def batch_findings(batches: dict, controllers, seeds) -> dict:
    """Size, duration and failures of the batches.

    Parameters
    ----------
    batches : dict
        :func:`quadtank.studies.batch.run_batch` results by scenario.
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
            "batch-ran": sum(b["ran"] for b in batches.values()),
            "n-cores": max(b["workers"] or 1 for b in batches.values()), "failures": failures}


def cluster_findings(timing: dict) -> dict:
    """What the statistics chapter quotes from :func:`quadtank.studies.batch.cluster_speedup`.

    Parameters
    ----------
    timing : dict
        :func:`quadtank.studies.batch.cluster_speedup`.

    Returns
    -------
    dict
        Wall time per worker count [s], the speed-up of the largest cluster
        over one worker (as a number, and as words that say a slowdown is
        one), the batch's size, and whether the clusters agreed.
    """
    out = {f"speed-dask-{n}": f"{t:.1f}" for n, t in zip(timing["workers"], timing["wall_time"])}
    gain = timing["wall_time"][0] / timing["wall_time"][-1]
    out["speed-dask-gain"] = f"{gain:.2f}"
    out["speed-dask-verdict"] = (f"a speed-up of {gain:.2f}" if gain >= 1.0 else
                                 f"no speed-up (the larger cluster took {1.0 / gain:.2f} times as long)")
    out["dask-runs"] = timing["runs"]
    out["dask-identical"] = "yes" if timing["identical"] else "no"
    return out


_DIGITS = {"rmse": 4, "nrmse": 4, "ise": 1, "rtf": 0}


def table_v_findings(tables: dict) -> dict:
    """Every cell of Table V over seeds, as ``<scenario>-<controller>-<metric>-<mean|std|ci>``.

    Parameters
    ----------
    tables : dict
        ``{scenario: quadtank.studies.batch.summarize(...)}``.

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
    """Table V over seeds beside the paper's means: one row per metric, one column per controller.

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
    metrics = (("RMSE mean", "rmse-mean"), ("RMSE std", "rmse-std"), ("RMSE 99 % CI", "rmse-ci"),
               ("NRMSE mean", "nrmse-mean"), ("ISE mean", "ise-mean"), ("ISE 99 % CI", "ise-ci"),
               ("RTF mean", "rtf-mean"), ("RTF 99 % CI", "rtf-ci"))
    paper = (("paper RMSE", "rmse"), ("paper NRMSE", "nrmse"), ("paper ISE", "ise"), ("paper RTF", "rtf"))
    return metrics_as_rows(findings, scenarios, controllers, metrics, paper)


#: The speed comparison of the statistics chapter: the bilinear Koopman NMPC against the PINN's, per scenario.
SPEED = (("steps", "steps", "bilinear_koopman", "pinn"), ("sine", "sine", "bilinear_koopman", "pinn"))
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


def claims_findings(comparisons: dict, speed: dict, tables: dict) -> dict:
    """The cells of the comparisons table and the verdicts of the text.

    Parameters
    ----------
    comparisons : dict
        :func:`quadtank.studies.batch.compare` of :data:`CLAIMS`.
    speed : dict
        :func:`quadtank.studies.batch.compare` of :data:`SPEED` (real-time factors).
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
    for s, c in speed.items():
        out[f"{s}-speed-ratio"] = f"{c['ratio']:.1f}"
        out[f"{s}-speed-pw"] = f"{c['welch_p']:.2g}"
    for name in ("bilinear_koopman", "pinn"):
        factor = tables["sine"][name]["rtf"]["mean"] / book_models.PAPER_TABLE_V["sine"][name]["rtf"]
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
        :func:`quadtank.studies.batch.bands` by controller.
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
