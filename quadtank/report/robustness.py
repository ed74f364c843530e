"""The robustness and offset-free chapters' findings and tables: offsets per plant and formulation, recovery, the tests."""

from __future__ import annotations

import numpy as np
import pandas as pd

from quadtank import nmpc, plant
from quadtank.core.names import short_label

from .glue import mean_ci

__all__ = ["robustness_table", "recovery_table", "robustness_findings", "offset_free_findings", "rim_findings",
           "robustness_tests_table", "robustness_tests_findings"]


def robustness_table(study: dict, formulation: str) -> pd.DataFrame:
    """Steady-state offset per plant and controller: mean over seeds and its 99 % confidence interval [cm].

    Parameters
    ----------
    study : dict
        :func:`quadtank.studies.robustness.run_study`.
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
            row[short_label(name)] = mean_ci(per[case][name]["offset"], 4)
        rows.append(row)
    return pd.DataFrame(rows)


def recovery_table(study: dict) -> pd.DataFrame:
    """After pump 1 loses gain: recovery time into the band and the offset, both formulations, per controller.

    Parameters
    ----------
    study : dict
        :func:`quadtank.studies.robustness.run_study`.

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
            row[f"recovery, {label} [s]"] = (mean_ci(rec, 1) if np.all(np.isfinite(rec))
                                             else f"not back ({int(np.sum(~np.isfinite(rec)))} of {rec.size} seeds)")
            row[f"offset, {label} [cm]"] = mean_ci(cell_["offset"], 4)
        rows.append(row)
    return pd.DataFrame(rows)


def robustness_findings(study: dict, wall_time: float | None = None) -> dict:
    """What the robustness chapter quotes: the paper formulation's offsets on every plant.

    Parameters
    ----------
    study : dict
        :func:`quadtank.studies.robustness.run_study` with the ``"paper"`` formulation
        (alone or beside others).
    wall_time : float, optional
        Seconds the study took (its own ``wall_time`` by default).

    Returns
    -------
    dict
        Findings.
    """
    if "paper" not in study["runs"]:
        raise ValueError(f"study: it has no 'paper' formulation (it has {sorted(study['runs'])})")
    names = study["controllers"]
    nmpcs = [n for n in names if n != "dpid"]
    paper = study["runs"]["paper"]
    mismatch = [c for c in study["cases"] if c != "nominal"]
    mean = lambda v: float(np.mean(v))  # noqa: E731
    return {
        **_study_facts(study, wall_time),
        "rb-paper-nominal": ", ".join(f"{mean(paper['nominal'][n]['offset']):.3f}" for n in names),
        "rb-paper-mismatch-min": f"{min(mean(paper[c][n]['offset']) for c in mismatch for n in nmpcs):.2f}",
        "rb-paper-mismatch-max": f"{max(mean(paper[c][n]['offset']) for c in mismatch for n in nmpcs):.2f}",
        "rb-dpid-mismatch-max": (f"{max(mean(paper[c]['dpid']['offset']) for c in mismatch):.2f}"
                                 if "dpid" in names else "–"),
        "rb-effort-offset": f"{nmpc.effort_offset():.1e}",
    }


def _study_facts(study: dict, wall_time: float | None) -> dict:
    """The figures both chapters quote about a study: its seeds, plants, time and change."""
    return {"rb-n-seeds": len(study["seeds"]), "rb-n-cases": len(study["cases"]),
            "rb-minutes": f"{(study['wall_time'] if wall_time is None else wall_time) / 60:.1f}",
            "rb-ran": study["ran"], "rb-change-time": f"{study['change'].time:g}"}


def offset_free_findings(study: dict, cascade: dict, models=("bilinear_koopman", "pinn", "oracle"),
                         wall_time: float | None = None) -> dict:
    """What the offset-free chapter quotes: offsets, recovery, failures, and the cost on the step cascade.

    Parameters
    ----------
    study : dict
        :func:`quadtank.studies.robustness.run_study` with both formulations,
        ``"paper"`` and ``"offset_free"``.
    cascade : dict
        ``{"paper": batch, "offset_free": batch}`` (:func:`quadtank.studies.batch.run_batch` results) on the step
        cascade, nominal plant.
    models : sequence of str
        The NMPCs the headline figures are about (those present).
    wall_time : float, optional
        Seconds the study took (its own ``wall_time`` by default).

    Returns
    -------
    dict
        Findings.
    """
    missing = sorted({"paper", "offset_free"} - set(study["runs"]))
    if missing:
        raise ValueError(f"study: it lacks the formulations {missing}: run both (robustness.run_study without formulations)")
    names = study["controllers"]
    nmpcs = [n for n in names if n != "dpid"]
    heads = [n for n in models if n in names]
    paper, free = study["runs"]["paper"], study["runs"]["offset_free"]
    mean = lambda v: float(np.mean(v))  # noqa: E731
    out = {
        **_study_facts(study, wall_time),
        "rb-n-runs": sum(len(names) * len(study["seeds"]) * (len(study["cases"]) + 1) for _ in study["runs"]),
        "rb-free-max": f"{max(mean(free[c][n]['offset']) for c in study['cases'] for n in heads):.4f}",
        "rb-free-all-max": f"{max(mean(free[c][n]['offset']) for c in study['cases'] for n in nmpcs):.4f}",
        "rb-free-seed-max": f"{max(max(free[c][n]['offset']) for c in study['cases'] for n in nmpcs):.4f}",
        "rb-free-last-max": f"{max(mean(free[c][n]['offset_last']) for c in study['cases'] for n in heads):.3f}",
        "rb-failures": sum(int(sum(per[c][n]["failures"])) for per in study["runs"].values()
                           for c in per for n in names),
        "rb-violation": f"{max(max(per[c][n]['violation']) for per in study['runs'].values() for c in per for n in names):.1e}",
    }
    rec = [r for n in heads for r in free["disturbance"][n]["recovery"]]
    out["rb-recovery-max"] = f"{max(rec):.1f}" if np.all(np.isfinite(rec)) else "inf"
    out["rb-recovery-paper"] = ("never" if not any(np.isfinite(r) for n in nmpcs
                                                   for r in paper["disturbance"][n]["recovery"]) else "sometimes")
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
        :func:`quadtank.studies.nonminimum.rim_runs`.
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


def robustness_tests_table(study: dict, tests: dict) -> pd.DataFrame:
    """:func:`quadtank.studies.robustness.compare_formulations` as a table: the ratio of the mean offsets, and its significance.

    Parameters
    ----------
    study : dict
        :func:`quadtank.studies.robustness.run_study`.
    tests : dict
        :func:`quadtank.studies.robustness.compare_formulations`.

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
            row[short_label(name)] = f"{t['ratio']:.2f} ({_verdict(t)})"
        rows.append(row)
    return pd.DataFrame(rows)


def _verdict(test: dict) -> str:
    """A comparison of :func:`quadtank.studies.stats.compare` in words: lower, higher or no difference."""
    return "lower" if test["a_lower"] else ("higher" if test["a_higher"] else "no difference")


def robustness_tests_findings(study: dict, tests: dict) -> dict:
    """How many comparisons :func:`quadtank.studies.robustness.compare_formulations` decides for the offset-free formulation.

    Parameters
    ----------
    study : dict
        :func:`quadtank.studies.robustness.run_study`.
    tests : dict
        :func:`quadtank.studies.robustness.compare_formulations`.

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
            "rb-tests-nominal-ratio-min": f"{min(tests[k]['ratio'] for k in nominal):.2f}",
            "rb-tests-nominal-differ": f"{sum(_verdict(tests[k]) != 'no difference' for k in nominal)} of {len(nominal)}",
            "rb-tests-nominal-which": ", ".join(f"{short_label(k[1])} {_verdict(tests[k])}" for k in nominal
                                                if _verdict(tests[k]) != "no difference") or "none"}
