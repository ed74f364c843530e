"""The rig chapter's findings and tables: a run on the rig beside the simulated one, its deadlines, the watchdog."""

from __future__ import annotations

import pandas as pd

from .glue import cell

__all__ = ["comparison_table", "deadline_table", "rig_findings", "watchdog_findings"]


def comparison_table(compared: dict) -> pd.DataFrame:
    """RMSE on the rig and in the simulator, per controller.

    Parameters
    ----------
    compared : dict
        :func:`quadtank.rig.client.compare` by controller label.

    Returns
    -------
    pandas.DataFrame
        Formatted cells; one row per controller.
    """
    return pd.DataFrame([{"Controller": label, "RMSE on the rig [cm]": cell(c["rmse_rig"], 4),
                          "RMSE simulated [cm]": cell(c["rmse_sim"], 4), "Rig / simulated": cell(c["ratio"], 3)}
                         for label, c in compared.items()])


def deadline_table(compared: dict) -> pd.DataFrame:
    """The real-time record of each run: samples, misses, bad readings, read-to-write latency [ms].

    Parameters
    ----------
    compared : dict
        :func:`quadtank.rig.client.compare` by controller label.

    Returns
    -------
    pandas.DataFrame
        Formatted cells; one row per controller.
    """
    return pd.DataFrame([{"Controller": label, "Samples": c["steps"], "Missed": c["deadline_misses"],
                          "Bad readings": c["bad_readings"], "p50 [ms]": cell(c["latency_p50_ms"], 2),
                          "p99 [ms]": cell(c["latency_p99_ms"], 2), "Max [ms]": cell(c["latency_max_ms"], 2)}
                         for label, c in compared.items()])


def rig_findings(compared: dict, speed: float) -> dict:
    """What the prose quotes of the runs: per controller key, both RMSEs, their ratio, the misses.

    The keys of a run on the rig start with ``rig-run-``: they depend on the
    wall clock, so the regression reference never compares them (the
    chapter's statements about them are checked on their own).

    Parameters
    ----------
    compared : dict
        :func:`quadtank.rig.client.compare` by key (``"dpid"``).
    speed : float
        The rig's speed-up [-].

    Returns
    -------
    dict
        Findings by glue key.
    """
    out = {"rig-speed": f"{speed:g}"}
    for key, c in compared.items():
        out.update({f"rig-sim-{key}-rmse": cell(c["rmse_sim"], 4), f"rig-steps-{key}": int(c["steps"]),
                    f"rig-run-{key}-rmse": cell(c["rmse_rig"], 4), f"rig-run-{key}-ratio": cell(c["ratio"], 3),
                    f"rig-run-{key}-misses": int(c["deadline_misses"]),
                    f"rig-run-{key}-bad": int(c["bad_readings"])})
    return out


def watchdog_findings(trace: pd.DataFrame, watchdog: float) -> dict:
    """When the watchdog tripped in a trace of :meth:`quadtank.rig.local.LocalRig.watch`, and the pumps after it.

    Parameters
    ----------
    trace : pandas.DataFrame
        The trace, begun right after the last pump write.
    watchdog : float
        The rig's watchdog [s].

    Returns
    -------
    dict
        ``rig-watchdog`` [s], ``rig-run-trip-wall`` (the first traced wall
        time the flag was set [s], or "never"), and ``rig-run-pumps-after``
        (the largest pump voltage from then on [V]).
    """
    tripped = trace[trace["watchdog_tripped"].astype(bool)]
    if tripped.empty:
        return {"rig-watchdog": f"{watchdog:g}", "rig-run-trip-wall": "never", "rig-run-pumps-after": "n/a"}
    after = trace.loc[tripped.index[0]:, ["v1", "v2"]].to_numpy().max()
    return {"rig-watchdog": f"{watchdog:g}", "rig-run-trip-wall": cell(float(tripped["wall"].iloc[0]), 2),
            "rig-run-pumps-after": cell(float(after), 1)}
