"""Figures of closed loops: runs, bands, the DPID sweep, the horizon, a disturbance."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from quadtank.core.names import style

__all__ = ["closed_loop_runs", "dpid_sweep", "closed_loop_bands", "receding_horizon", "disturbance_response"]


def closed_loop_runs(results: dict, inset=None, title: str | None = None):
    """Fig. 3: one scenario, every controller: h1 and h2 with their references, h3 and h4, the inputs.

    ``results`` maps a controller name to a
    :class:`~quadtank.loop.results.ClosedLoopResult`; ``inset`` is a
    ``(t0, t1)`` window drawn magnified in the h1 and h2 panels (left out
    when the runs end before it does).

    Parameters
    ----------
    results : dict
        Runs by controller name.
    inset : tuple of float, optional
        Window drawn magnified [s].
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, axes = plt.subplots(5, 1, figsize=(10, 12), sharex=True)
    first = next(iter(results.values()))
    for i in range(2):
        axes[i].plot(first.t, first.r[:, i], color="k", lw=1.2, ls="--", label="reference")
    for name, res in results.items():
        label, color, ls = style(name)
        for i in range(2):
            axes[i].plot(res.t, res.h[:, i], color=color, ls=ls, lw=0.9, label=label)
        axes[2].plot(res.t, res.h[:, 2], color=color, ls=ls, lw=0.9)
        axes[2].plot(res.t, res.h[:, 3], color=color, ls=ls, lw=0.9, alpha=0.5)
        axes[3].plot(res.t, res.u[:, 0], color=color, ls=ls, lw=0.8)
        axes[4].plot(res.t, res.u[:, 1], color=color, ls=ls, lw=0.8)
    axes[0].set_ylabel("$h_1$ [cm]")
    axes[1].set_ylabel("$h_2$ [cm]")
    axes[2].set_ylabel("$h_3$, $h_4$ (pale) [cm]")
    axes[3].set_ylabel("$u_1$ [V]")
    axes[4].set_ylabel("$u_2$ [V]")
    for ax in axes[3:]:
        ax.set_ylim(-0.3, 6.3)
    if inset is not None and inset[1] <= first.t[-1]:  # a window past the end of a short run is not drawn
        m = (first.t >= inset[0]) & (first.t <= inset[1])
        for i in range(2):
            sub = axes[i].inset_axes([0.72, 0.08, 0.26, 0.5])
            sub.plot(first.t[m], first.r[m, i], color="k", lw=1.2, ls="--")
            lo, hi = np.inf, -np.inf
            for name, res in results.items():
                _, color, ls = style(name)
                sub.plot(res.t[m], res.h[m, i], color=color, ls=ls, lw=0.9)
                lo, hi = min(lo, res.h[m, i].min()), max(hi, res.h[m, i].max())
            _zoom(axes[i], sub, inset, lo, hi, 0.02)
    return _finish(fig, axes, title, ncol=4)


def _zoom(ax, sub, window, lo, hi, margin):
    """Frame an inset on ``window`` and ``[lo, hi]`` and mark it on its parent axes."""
    pad = 0.1 * (hi - lo) + margin
    sub.set_xlim(*window)
    sub.set_ylim(lo - pad, hi + pad)
    sub.tick_params(labelsize=7)
    ax.indicate_inset_zoom(sub, edgecolor="0.4")


def _finish(fig, axes, title, ncol):
    axes[0].legend(fontsize=8, ncol=ncol, loc="upper left")
    axes[-1].set_xlabel("time [s]")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    return fig


def dpid_sweep(sweep: dict, chosen: float | None = None):
    """The DPID tuning sweep: the NMPC objective and the RMSE against the IMC time constant.

    Parameters
    ----------
    sweep : dict
        :func:`quadtank.sysid.tuning.tune_dpid`'s result.
    chosen : float, optional
        The time constant to mark [s].

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    a.loglog(sweep["tau_c"], sweep["objective"], "o-")
    b.loglog(sweep["tau_c"], sweep["rmse"], "o-", color="C1")
    for ax in (a, b):
        ax.set_xlabel("IMC closed-loop time constant $\\tau_c$ [s]")
        if chosen is not None:
            ax.axvline(chosen, color="k", lw=0.7, ls="--")
    a.set_ylabel("closed-loop NMPC objective [-]")
    b.set_ylabel("RMSE on $h_1$, $h_2$ [cm]")
    fig.tight_layout()
    return fig


def closed_loop_bands(bands: dict, insets=(), title: str | None = None):
    """Fig. 3 with bands: mean +- std over seeds of h1, h2 and the inputs, one line per controller.

    ``bands`` maps a controller name to :func:`quadtank.studies.batch.bands` output;
    ``insets`` holds up to two ``(t0, t1)`` windows (those the runs reach) drawn magnified in the
    h1 and h2 panels.

    Parameters
    ----------
    bands : dict
        :func:`quadtank.studies.batch.bands` by controller.
    insets : sequence of tuple
        Up to two windows drawn magnified [s].
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, axes = plt.subplots(4, 1, figsize=(10, 10.5), sharex=True)
    first = next(iter(bands.values()))
    t = first["t"]
    for i in range(2):
        axes[i].plot(t, first["r"][:, i], color="k", lw=1.1, ls="--", label="reference")
    for name, b in bands.items():
        label, color, ls = style(name)
        for i in range(2):
            m, s = b["h_mean"][:, i], b["h_std"][:, i]
            axes[i].plot(t, m, color=color, ls=ls, lw=0.9, label=label)
            axes[i].fill_between(t, m - s, m + s, color=color, alpha=0.25, lw=0)
            m, s = b["u_mean"][:, i], b["u_std"][:, i]
            axes[2 + i].plot(t, m, color=color, ls=ls, lw=0.8)
            axes[2 + i].fill_between(t, m - s, m + s, color=color, alpha=0.2, lw=0)
    for i, name in enumerate(("$h_1$ [cm]", "$h_2$ [cm]", "$u_1$ [V]", "$u_2$ [V]")):
        axes[i].set_ylabel(name)
    for ax in axes[2:]:
        ax.set_ylim(-0.3, 6.3)
    for j, window in enumerate([w for w in insets[:2] if w[1] <= t[-1]]):  # windows past the end are not drawn
        m = (t >= window[0]) & (t <= window[1])
        for i in range(2):
            sub = axes[i].inset_axes([0.42 + 0.29 * j, 0.06, 0.27, 0.5])
            sub.plot(t[m], first["r"][m, i], color="k", lw=1.1, ls="--")
            lo, hi = np.inf, -np.inf
            for name, b in bands.items():
                _, color, ls = style(name)
                mean, std = b["h_mean"][m, i], b["h_std"][m, i]
                sub.plot(t[m], mean, color=color, ls=ls, lw=0.9)
                sub.fill_between(t[m], mean - std, mean + std, color=color, alpha=0.25, lw=0)
                lo, hi = min(lo, (mean - std).min()), max(hi, (mean + std).max())
            _zoom(axes[i], sub, window, lo, hi, 0.01)
    return _finish(fig, axes, title, ncol=3)


def receding_horizon(run, t_pred, predicted, u_first):
    """What the receding horizon did against what the controller predicted at t = 0.

    Parameters
    ----------
    run : ClosedLoopResult
        The closed-loop run.
    t_pred : array_like
        Times of the prediction [s].
    predicted : array_like, shape (N_p, 4)
        Levels predicted at t = 0 [cm].
    u_first : array_like, shape (2,)
        The input planned at t = 0 [V].

    Returns
    -------
    matplotlib.figure.Figure
        Levels (left) and inputs (right).
    """
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    for i, color in ((0, "C0"), (1, "C1")):
        a.plot(run.t, run.h[:, i], color=color, label=f"$h_{i + 1}$, receding horizon")
        a.plot(t_pred, predicted[:, i], color=color, ls="--", label=f"$h_{i + 1}$ predicted at $t = 0$")
    a.axhline(float(run.r[0, 0]), color="k", lw=0.7, ls=":")
    a.set_xlabel("time [s]")
    a.set_ylabel("level [cm]")
    a.legend(fontsize=7)
    for i, color in ((0, "C0"), (1, "C1")):
        b.step(run.t, run.u[:, i], where="post", label=f"$u_{i + 1}$")
        b.axhline(u_first[i], color=color, ls="--", lw=0.8)
    b.set_xlabel("time [s]")
    b.set_ylabel("input [V]")
    b.legend(fontsize=7)
    fig.tight_layout()
    return fig


def disturbance_response(runs: dict, start: float, before: float = 30.0, after: float = 65.0,
                         tolerance: float = 0.05):
    """The tracking errors around an unmeasured disturbance, one line per run, with the tolerance band.

    Parameters
    ----------
    runs : dict
        ``{label: (ClosedLoopResult, controller name, dashed)}``; the name sets the colour, ``dashed`` the line.
    start : float
        When the disturbance happened [s].
    before, after : float
        Window drawn around it [s].
    tolerance : float
        Half-width of the band drawn [cm].

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for label, (res, name, dashed) in runs.items():
        keep = (res.t >= start - before) & (res.t <= start + after)
        _, color, _ = style(name)
        for i, ax in enumerate(axes):
            ax.plot(res.t[keep] - start, res.h[keep, i] - res.r[keep, i], color=color, ls="--" if dashed else "-",
                    lw=1.0, label=label)
    for i, ax in enumerate(axes):
        ax.axhspan(-tolerance, tolerance, color="0.85", zorder=0)
        ax.axvline(0.0, color="k", lw=0.8, ls=":")
        ax.set_ylabel(f"$h_{i + 1} - r_{i + 1}$ [cm]")
    axes[-1].set_xlabel("time since pump 1 lost 10 % of its gain [s]")
    axes[0].legend(loc="upper right", fontsize=8, ncol=2)
    fig.tight_layout()
    return fig
