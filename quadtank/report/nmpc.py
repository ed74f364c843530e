"""The NMPC chapter's findings: Table IV's settings, the DPID sweep, seed 0's Table V, the RTI's cost, the estimators."""

from __future__ import annotations

import numpy as np
import pandas as pd

from quadtank import plant
from quadtank.core.names import short_label
from quadtank.loop import results

from .glue import metrics_as_rows

__all__ = ["nmpc_settings_findings", "horizon_findings_of", "dpid_findings", "table_v_seed0_findings",
           "table_v_seed0", "converged_findings", "rti_speed_table", "rti_speed_findings", "estimator_findings",
           "estimator_table", "horizon_findings"]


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


def horizon_findings_of(errors: dict, setup, fitted: dict) -> dict:
    """The one-horizon errors of :func:`quadtank.models.evaluation.horizon_errors` and the Koopman model's size.

    Parameters
    ----------
    errors : dict
        ``{model: error}`` [cm].
    setup : Setup
        The identification setting (its Koopman ``m``).
    fitted : dict
        Models by name (one ``"bilinear_koopman"``).

    Returns
    -------
    dict
        Findings ``hz-<model>``, ``koop-m``, ``koop-n``.
    """
    out = {f"hz-{name}": f"{e:.3f}" for name, e in errors.items()}
    out["koop-m"] = setup.koopman.m
    out["koop-n"] = fitted["bilinear_koopman"].n_state
    return out


def dpid_findings(sweep: dict, tau_c: float, gains) -> dict:
    """The DPID sweep's best time constant, the book's choice and its gains.

    Parameters
    ----------
    sweep : dict
        :func:`quadtank.sysid.tuning.tune_dpid`'s result.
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
    """Closed-loop performance on one seed beside the paper's Table V: one row per metric, one column per controller.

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
    metrics = (("RMSE [cm]", "rmse"), ("NRMSE", "nrmse"), ("ISE [cm² s]", "ise"), ("RMSE / oracle", "ratio"),
               ("RTF", "rtf"), ("median / p99 solve [ms]", ("med", "p99")), ("failures", "fail"))
    paper = (("paper RMSE", "rmse"), ("paper ISE", "ise"), ("paper RTF", "rtf"))
    return metrics_as_rows(findings, scenarios, names, metrics, paper)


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
    """The real-time iteration's cost per sample, by implementation (:func:`quadtank.studies.rti_speed.rti_speed`).

    Parameters
    ----------
    speed : dict
        :func:`quadtank.studies.rti_speed.rti_speed`.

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
        :func:`quadtank.studies.rti_speed.rti_speed`.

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
