"""The plant chapter's findings: Table I, the settings' linear analysis, the filters' errors.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadtank import plant

__all__ = ["params_table", "plant_findings", "filter_findings"]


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
        out[f"nmp-{f.name}"] = getattr(plant.NONMINIMUM_PHASE, f.name)
    return out


def plant_findings(analyses: dict, v_12_14, reached) -> dict:
    """Steady states, time constants, zeros and relative gains of both settings, as the chapter quotes them.

    Parameters
    ----------
    analyses : dict
        :func:`quadtank.plant.analyse` of the minimum-phase setting at P- (key
        ``"min"``) and of the non-minimum-phase one at P+ (``"nmp"``).
    v_12_14 : array_like, shape (2,)
        The voltages that hold h1 = 12 cm and h2 = 14 cm [V].
    reached : array_like, shape (2,)
        The h1 and h2 their steady state reaches [cm].

    Returns
    -------
    dict
        Findings, with ``zeros-closed-form-err`` (largest relative gap to
        Johansson's closed form) and ``mp-consistent`` (the minimum-phase
        test agrees with the zeros' sign, for both settings).
    """
    out = {"hs-min": "(" + ", ".join(f"{x:.2f}" for x in analyses["min"].h) + ")",
           "v-12-14": "(" + ", ".join(f"{x:.3f}" for x in v_12_14) + ")",
           "v-12-14-err": float(np.abs(np.subtract(reached, [12.0, 14.0])).max())}
    err, consistent = 0.0, True
    for key, params, op in (("min", plant.MINIMUM_PHASE, plant.P_MINUS), ("nmp", plant.NONMINIMUM_PHASE, plant.P_PLUS)):
        a = analyses[key]
        z, closed = a.zeros, a.zeros_closed_form
        err = max(err, float(np.max(np.abs(np.sort(z.real) - np.sort(closed.real)) / np.abs(closed.real))))
        consistent &= a.minimum_phase == bool(np.all(z.real < 0))
        out.update({f"{key}-gsum": float(params.gamma1 + params.gamma2),
                    f"{key}-T": ", ".join(f"{t:.1f}" for t in a.time_constants),
                    f"{key}-z": ", ".join(f"{s.real:+.4f}" for s in z),
                    f"{key}-rga": a.relative_gain,
                    f"{key}-mp": "yes" if a.minimum_phase else "no",
                    f"{key}-v": ", ".join(f"{x:.2f}" for x in op.v)})
        if key == "nmp":
            out["nmp-rhp-zero"] = float(z.real.max())
    out["zeros-closed-form-err"] = err
    out["mp-consistent"] = "yes" if consistent else "no"
    return out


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
