"""The non-minimum-phase chapters' findings: the setting, the horizons, the offsets per formulation."""

from __future__ import annotations

import numpy as np
import pandas as pd

from quadtank.controllers import pid
from quadtank.core.names import short_label
from quadtank.studies import nonminimum

from .glue import mean_ci

__all__ = ["nonminimum_setting", "nonminimum_table", "horizon_table", "horizon_findings", "nonminimum_findings"]


def nonminimum_setting(analysis, volts) -> dict:
    """The non-minimum-phase plant's zeros and relative gain at P+, and the voltages its set-points need.

    Parameters
    ----------
    analysis : Analysis
        :func:`quadtank.plant.analyse` of the non-minimum-phase plant at P+.
    volts : dict
        The voltages of each set-point of :math:`h_1, h_2` [V], by set-point.

    Returns
    -------
    dict
        Findings: ``nmp-zero`` (the right-half-plane zero [rad/s]), ``nmp-zero-time``
        (its time constant [s]), ``nmp-rga``, ``nmp-v-min``, ``nmp-v-max`` (over the set-points [V]).
    """
    z = float(np.real(analysis.zeros).max())
    volts = np.array(list(volts.values()))
    return {"nmp-zero": f"{z:.4f}", "nmp-zero-time": f"{1 / z:.0f}", "nmp-rga": f"{analysis.relative_gain:.2f}",
            "nmp-v-min": f"{volts.min():.2f}", "nmp-v-max": f"{volts.max():.2f}"}


def nonminimum_table(study: dict) -> pd.DataFrame:
    """Steady-state offset per formulation and controller on the non-minimum-phase plant [cm].

    Parameters
    ----------
    study : dict
        :func:`quadtank.studies.nonminimum.nonminimum_study`.

    Returns
    -------
    pandas.DataFrame
        Formatted cells, mean over seeds with the 99 % confidence interval; one row per formulation.
    """
    rows = []
    for form in nonminimum.NONMINIMUM_FORMULATIONS:
        per = study["runs"][form.name]["nonminimum"]
        row = {"Formulation": form.label}
        for name in study["controllers"]:
            row[short_label(name)] = mean_ci(per[name]["offset"], 4)
        rows.append(row)
    return pd.DataFrame(rows)


def horizon_table(runs: dict) -> pd.DataFrame:
    """:func:`quadtank.studies.nonminimum.horizon_study` as a table.

    Parameters
    ----------
    runs : dict
        ``{label: cell}`` of :func:`quadtank.studies.nonminimum.horizon_study`.

    Returns
    -------
    pandas.DataFrame
        One row per setting: horizon, steady-state offset, RMSE, solver failures.
    """
    return pd.DataFrame([{"NMPC": label, "horizon [s]": f"{c['horizon_s']:g}", "offset [cm]": f"{c['offset']:.4f}",
                          "RMSE [cm]": f"{c['rmse']:.3f}", "failures": int(c["failures"])} for label, c in runs.items()])


def horizon_findings(horizons: dict, short: dict) -> dict:
    """What the non-minimum-phase chapter states about the NMPC's settings: the offset of each variant.

    Parameters
    ----------
    horizons : dict
        :func:`quadtank.studies.nonminimum.horizon_study` on the long steps.
    short : dict
        The same with the chosen NMPC on the step cascade's 200 s steps (one variant).

    Returns
    -------
    dict
        Findings: ``nmp-hz-<i>-offset`` per variant in order, and ``nmp-short-offset``.
    """
    if len(short) != 1:
        raise ValueError(f"short: one variant on the 200 s steps, got {len(short)}")
    out = {f"nmp-hz-{i}-offset": f"{c['offset']:.4f}" if c["offset"] < 0.1 else f"{c['offset']:.2f}"
           for i, c in enumerate(horizons.values())}
    (c200,) = short.values()
    out["nmp-short-offset"] = f"{c200['offset']:.2f}"
    return out


def nonminimum_findings(study: dict, tests: dict, models=("bilinear_koopman", "oracle")) -> dict:
    """What the chapter on every controller over seeds on the non-minimum-phase plant states, computed.

    Parameters
    ----------
    study : dict
        :func:`quadtank.studies.nonminimum.nonminimum_study`.
    tests : dict
        :func:`quadtank.studies.robustness.compare_formulations` on the study.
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
    out["nmp-tests"] = f"{sum(tests['nonminimum', n]['a_lower'] for n in nmpcs)} of {len(nmpcs)}"
    out["nmp-tests-all"] = "yes" if all(tests["nonminimum", n]["a_lower"] for n in nmpcs) else "no"
    everything = [c for per in study["runs"].values() for cells in per.values() for c in cells.values()]
    out["nmp-failures"] = int(sum(sum(c["failures"]) for c in everything))
    out["nmp-violation"] = f"{max(max(c['violation']) for c in everything):.1e}"
    out["nmp-n-seeds"] = len(study["seeds"])
    out["nmp-n-runs"] = sum(len(c["offset"]) for c in everything)
    out["nmp-tau-book"] = f"{pid.BOOK_TAU_C_CROSSED:g}"  # the crossed DPID's time constant [s]
    return out
