"""Figures of the book. Each function returns a matplotlib ``Figure``."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import FancyArrowPatch, Rectangle

from . import plant
from .names import style

__all__ = ["schematic", "excitation", "filtering", "step_responses", "identification_runs", "loss_curves",
           "koopman_spectra", "error_vs_depth", "closed_loop_runs", "dpid_sweep", "closed_loop_bands", "study_histories",
           "study_slice", "receding_horizon", "toy_free_runs", "one_tank", "disturbance_response"]

_WATER = "#6baed6"


def schematic(params: plant.QuadTankParams = plant.MINIMUM_PHASE, levels=plant.P_MINUS.h):
    """Fig. 1: the quadruple-tank process, drawn to the levels ``levels`` [cm].

    Tanks 3 and 4 sit above tanks 1 and 2 and drain into them. Pump 1 sends
    the share ``gamma1`` of its flow to tank 1 and the rest to tank 4; pump 2
    sends ``gamma2`` to tank 2 and the rest to tank 3.

    Parameters
    ----------
    params : QuadTankParams
        The plant (its valve splits are printed).
    levels : sequence of float
        Levels drawn [cm].

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    height = 20.0  # drawn tank height [cm]
    width = 2.0
    pos = {1: (1.0, 1.5), 2: (5.0, 1.5), 3: (1.0, 6.0), 4: (5.0, 6.0)}
    scale = 3.0 / height
    for i, (x, y) in pos.items():
        level = min(max(levels[i - 1], 0.0), height)
        ax.add_patch(Rectangle((x, y), width, level * scale, color=_WATER, zorder=1))
        ax.add_patch(Rectangle((x, y), width, 3.0, fill=False, lw=1.6, zorder=2))
        ax.text(x + width / 2, y + 3.25, f"Tank {i}", ha="center", fontsize=10)
        ax.text(x + width / 2, y + max(level * scale / 2, 0.4), f"$h_{i}$", ha="center", va="center", fontsize=11)
    # outlets: 3 -> 1, 4 -> 2, 1 and 2 -> basin
    for src, dst in ((3, 1), (4, 2)):
        x, y = pos[src]
        ax.add_patch(FancyArrowPatch((x + width / 2, y), (x + width / 2, pos[dst][1] + 3.0),
                                     arrowstyle="-|>", mutation_scale=12, color="C0"))
        ax.text(x + width / 2 + 0.1, y - 0.35, f"$a_{src}$", fontsize=9)
    for i in (1, 2):
        x, y = pos[i]
        ax.add_patch(FancyArrowPatch((x + width / 2, y), (x + width / 2, 0.4), arrowstyle="-|>",
                                     mutation_scale=12, color="C0"))
        ax.text(x + width / 2 + 0.1, y - 0.35, f"$a_{i}$", fontsize=9)
    ax.add_patch(Rectangle((0.5, 0.0), 7.0, 0.4, color=_WATER, alpha=0.5))
    ax.text(4.0, 0.12, "basin", ha="center", fontsize=9)
    # pumps and valves
    pumps = {1: (3.4, 3.6), 2: (4.6, 3.6)}
    for j, (px, py) in pumps.items():
        ax.add_patch(plt.Circle((px, py), 0.3, fill=False, lw=1.5))
        ax.text(px, py, f"P{j}", ha="center", va="center", fontsize=8)
        ax.add_patch(FancyArrowPatch((px, 0.4), (px, py - 0.3), arrowstyle="-|>", mutation_scale=10, color="0.4"))
    g1, g2 = params.gamma1, params.gamma2
    routes = (
        ((3.4, 3.9), (pos[1][0] + 1.5, pos[1][1] + 3.0), f"$\\gamma_1 = {g1:.2f}$", "C3"),
        ((3.4, 3.9), (pos[4][0] + 0.5, pos[4][1] + 3.0), f"$1-\\gamma_1 = {1 - g1:.2f}$", "C3"),
        ((4.6, 3.9), (pos[2][0] + 0.5, pos[2][1] + 3.0), f"$\\gamma_2 = {g2:.2f}$", "C2"),
        ((4.6, 3.9), (pos[3][0] + 1.5, pos[3][1] + 3.0), f"$1-\\gamma_2 = {1 - g2:.2f}$", "C2"),
    )
    for start, end, label, colour in routes:
        ax.add_patch(FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=11, color=colour,
                                     connectionstyle="arc3,rad=-0.15", lw=1.3))
        at = (start[0] + 0.7 * (end[0] - start[0]), start[1] + 0.7 * (end[1] - start[1]))
        ax.text(*at, label, ha="center", fontsize=8, color=colour,
                bbox=dict(facecolor="white", edgecolor="none", alpha=0.8, pad=0.5))
    ax.text(3.0, 2.6, "$v_1$", ha="center", fontsize=10)
    ax.text(4.95, 2.6, "$v_2$", ha="center", fontsize=10)
    ax.set_xlim(0.3, 7.7)
    ax.set_ylim(-0.1, 9.6)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.tight_layout()
    return fig


def excitation(data, t_max: float | None = None):
    """The identification record: commanded and applied inputs, true and measured levels.

    Parameters
    ----------
    data : IdentificationData
        The record.
    t_max : float, optional
        Last time shown [s].

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    mask = slice(None) if t_max is None else data.t <= t_max
    t = data.t[mask]
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for j in range(2):
        axes[0].plot(t, data.v[mask, j], lw=0.4, alpha=0.5, color=f"C{j}")
        axes[0].plot(t, data.v_cmd[mask, j], lw=1.2, color=f"C{j}", label=f"$v_{j + 1}$ commanded")
    axes[0].set_ylabel("voltage [V]")
    axes[0].legend(loc="upper right", ncol=2, fontsize=8)
    for ax, tanks in ((axes[1], (0, 1)), (axes[2], (2, 3))):
        for i in tanks:
            ax.plot(t, data.h[mask, i], lw=0.3, alpha=0.4, color=f"C{i}")
            ax.plot(t, data.h_true[mask, i], lw=1.0, color=f"C{i}", label=f"$h_{i + 1}$")
        ax.set_ylabel("level [cm]")
        ax.legend(loc="upper right", ncol=2, fontsize=8)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("thin: applied inputs and measured levels (noisy); thick: commanded and true", fontsize=9)
    fig.tight_layout()
    return fig


def filtering(t, h_true, h_meas, estimates: dict, tank: int = 0, window=None):
    """Measured, true and filtered levels of one tank, with the estimation error below.

    Parameters
    ----------
    t : array_like, shape (n,)
        Times [s].
    h_true, h_meas : array_like, shape (n, 4)
        True and measured levels [cm].
    estimates : dict
        Filtered levels by name.
    tank : int
        Tank shown (0-based).
    window : tuple of float, optional
        ``(t0, t1)`` shown [s].

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    mask = np.ones_like(t, dtype=bool) if window is None else (t >= window[0]) & (t <= window[1])
    fig, (ax, ax_err) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    ax.plot(t[mask], h_meas[mask, tank], ".", ms=1.5, color="0.65", label="measured")
    ax.plot(t[mask], h_true[mask, tank], color="k", lw=1.2, label="true")
    for k, (name, est) in enumerate(estimates.items()):
        ax.plot(t[mask], est[mask, tank], lw=1.1, color=f"C{k + 1}", label=name)
        ax_err.plot(t[mask], est[mask, tank] - h_true[mask, tank], lw=0.8, color=f"C{k + 1}", label=name)
    ax_err.plot(t[mask], h_meas[mask, tank] - h_true[mask, tank], ".", ms=1.0, color="0.65", zorder=0)
    ax.set_ylabel(f"$h_{tank + 1}$ [cm]")
    ax.legend(fontsize=8, loc="best")
    ax_err.axhline(0, color="k", lw=0.6)
    ax_err.set_ylabel("error [cm]")
    ax_err.set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def step_responses(t, nonlinear: dict, linearised: dict | None = None,
                   tank_labels=("$h_1$", "$h_2$", "$h_3$", "$h_4$")):
    """Level deviations after an input step, one panel per tank.

    ``nonlinear`` maps a configuration name to its ``(n, 4)`` deviations, drawn
    solid; ``linearised``, with the same keys, is drawn dashed in the same colour.

    Parameters
    ----------
    t : array_like, shape (n,)
        Times [s].
    nonlinear : dict
        Deviations ``(n, 4)`` by configuration [cm].
    linearised : dict, optional
        The linearised deviations, same keys.
    tank_labels : sequence of str
        Panel labels.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, axes = plt.subplots(1, 4, figsize=(11, 2.9), sharex=True)
    for k, (name, dh) in enumerate(nonlinear.items()):
        for i, ax in enumerate(axes):
            ax.plot(t, dh[:, i], color=f"C{k}", label=f"{name}, nonlinear")
            if linearised is not None:
                ax.plot(t, linearised[name][:, i], "--", color=f"C{k}", label=f"{name}, linearised")
    for i, ax in enumerate(axes):
        ax.set_title(tank_labels[i])
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel("time [s]")
    axes[0].set_ylabel("level change [cm]")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def identification_runs(t, h_true, predictions: dict, inset=None, ylim_pad: float = 2.0):
    """Fig. 2: free runs of every model against the true levels, one panel per tank.

    ``inset`` is a ``(t0, t1)`` window drawn magnified inside each panel.
    Diverged (non-finite) stretches are simply not drawn.

    Parameters
    ----------
    t : array_like, shape (n,)
        Times [s].
    h_true : array_like, shape (n, 4)
        True levels [cm].
    predictions : dict
        Free runs by model name.
    inset : tuple of float, optional
        Window drawn magnified [s].
    ylim_pad : float
        Margin of the level axes [cm].

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t, h_true[:, i], color="k", lw=1.6, label="true level")
        lo, hi = np.nanmin(h_true[:, i]), np.nanmax(h_true[:, i])
        for name, pred in predictions.items():
            label, color, ls = style(name)
            ax.plot(t, pred[:, i], color=color, ls=ls, lw=1.0, label=label)
        ax.set_ylim(lo - ylim_pad, hi + ylim_pad)
        ax.set_ylabel(f"$h_{i + 1}$ [cm]")
        if inset is not None:
            sub = ax.inset_axes([0.70, 0.55, 0.28, 0.42])
            m = (t >= inset[0]) & (t <= inset[1])
            sub.plot(t[m], h_true[m, i], color="k", lw=1.6)
            for name, pred in predictions.items():
                _, color, ls = style(name)
                sub.plot(t[m], pred[m, i], color=color, ls=ls, lw=1.0)
            ylo, yhi = np.nanmin(h_true[m, i]), np.nanmax(h_true[m, i])
            pad = 0.25 * (yhi - ylo) + 0.05
            sub.set_xlim(*inset)
            sub.set_ylim(ylo - pad, yhi + pad)
            sub.tick_params(labelsize=7)
            ax.indicate_inset_zoom(sub, edgecolor="0.4")
    axes[0].legend(fontsize=8, ncol=3, loc="upper left")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def loss_curves(history):
    """PINN training: total, data, physics and initial-condition losses over Adam then L-BFGS.

    Parameters
    ----------
    history : TrainingHistory
        The PINN's training history.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, ax = plt.subplots(figsize=(9, 3.8))
    n_adam = len(history.adam["total"])
    for k, key in enumerate(("total", "data", "phys", "ic")):
        series = np.concatenate([history.adam[key], history.lbfgs[key]])
        ax.semilogy(np.arange(series.size), series, color=f"C{k}", lw=1.0, label=key)
    ax.axvline(n_adam, color="k", lw=0.7, ls="--")
    ax.text(n_adam, ax.get_ylim()[1], " L-BFGS", va="top", fontsize=8)
    ax.set_xlabel("Adam epoch, then L-BFGS function evaluation")
    ax.set_ylabel("loss (scaled units)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def koopman_spectra(matrices: dict):
    """Eigenvalues of Koopman state matrices, with the unit circle and a zoom near 1.

    Parameters
    ----------
    matrices : dict
        Square matrices by label.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(10, 4.3))
    theta = np.linspace(0, 2 * np.pi, 400)
    for a in (ax, zoom):
        a.plot(np.cos(theta), np.sin(theta), color="k", lw=0.7)
        a.axhline(0, color="0.8", lw=0.5)
        a.axvline(0, color="0.8", lw=0.5)
    for k, (name, M) in enumerate(matrices.items()):
        ev = np.linalg.eigvals(M)
        for a in (ax, zoom):
            a.plot(ev.real, ev.imag, "o", ms=4, mfc="none", color=f"C{k}", label=name)
    ax.set_aspect("equal")
    ax.set_xlabel("Re λ")
    ax.set_ylabel("Im λ")
    ax.legend(fontsize=7, loc="lower left")
    zoom.set_xlim(0.95, 1.02)
    zoom.set_ylim(-0.035, 0.035)
    zoom.set_xlabel("Re λ (near 1)")
    fig.tight_layout()
    return fig


def error_vs_depth(curves: dict, horizon: int | None = None, dt: float = 0.2):
    """Mean RMSE over the tanks against prediction depth, one line per model.

    ``curves`` maps a model name to ``(steps, rmse)``; ``horizon`` marks the NMPC horizon.

    Parameters
    ----------
    curves : dict
        ``(steps, rmse)`` by model name.
    horizon : int, optional
        NMPC horizon to mark [steps].
    dt : float
        Model period [s].

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, ax = plt.subplots(figsize=(8, 4))
    for name, (steps, err) in curves.items():
        label, color, ls = style(name)
        err = np.where(np.isfinite(err), err, np.nan)
        ax.loglog(np.asarray(steps) * dt, err, marker="o", ms=3, color=color, ls=ls, label=label)
    if horizon is not None:
        ax.axvline(horizon * dt, color="k", lw=0.7, ls="--")
        ax.text(horizon * dt, ax.get_ylim()[1], " NMPC horizon", va="top", fontsize=8)
    ax.set_xlabel("prediction depth [s]")
    ax.set_ylabel("mean RMSE over tanks [cm]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def closed_loop_runs(results: dict, inset=None, title: str | None = None):
    """Fig. 3: one scenario, every controller: h1 and h2 with their references, h3 and h4, the inputs.

    ``results`` maps a controller name to a
    :class:`~quadtank.results.ClosedLoopResult`; ``inset`` is a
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
        :func:`quadtank.tuning.tune_dpid`'s result.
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

    ``bands`` maps a controller name to :func:`quadtank.batch.bands` output;
    ``insets`` holds up to two ``(t0, t1)`` windows (those the runs reach) drawn magnified in the
    h1 and h2 panels.

    Parameters
    ----------
    bands : dict
        :func:`quadtank.batch.bands` by controller.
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


def study_histories(studies: dict):
    """Each Optuna study's objective per trial and the best so far, with Table II's first trial starred.

    Parameters
    ----------
    studies : dict
        ``{panel title: optuna.Study}``.

    Returns
    -------
    matplotlib.figure.Figure
        One panel per study.
    """
    fig, axes = plt.subplots(1, len(studies), figsize=(13, 3.8), squeeze=False)
    axes = axes[0]
    for ax, (title, study) in zip(axes, studies.items()):
        vals = np.array([t.value for t in study.trials])
        ax.semilogy(np.arange(vals.size), vals, "o", ms=4, label="trial")
        ax.semilogy(np.arange(vals.size), np.minimum.accumulate(vals), "-", label="best so far")
        ax.semilogy([0], vals[:1], "*", ms=12, color="C3", label="Table II setting")
        ax.set_title(title)
        ax.set_xlabel("trial")
    axes[0].set_ylabel("objective: mean free-run RMSE [cm]")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def study_slice(study):
    """Optuna's slice plot of a study: the objective against each setting.

    Parameters
    ----------
    study : optuna.Study
        The study.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    import optuna

    fig = optuna.visualization.matplotlib.plot_slice(study).flatten()[0].figure
    fig.set_size_inches(11, 3.5)
    return fig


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


def toy_free_runs(x, runs: dict, n: int = 80):
    """Free runs of the linear and bilinear lifts against the toy system (first ``n`` steps).

    Parameters
    ----------
    x : array_like
        The system's states.
    runs : dict
        ``{"linear": run, "bilinear": run}``.
    n : int
        Steps shown.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, ax = plt.subplots(figsize=(9, 3.2))
    ax.plot(x[:n], "k", lw=1.4, label="system")
    ax.plot(runs["linear"][:n], "C3--", label="linear lift (EDMDc)")
    ax.plot(runs["bilinear"][:n], "C0:", lw=2, label="bilinear lift")
    ax.set_xlabel("step $k$")
    ax.set_ylabel("$x_k$")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def one_tank(pinns: dict, data_end: float = 60.0):
    """The one-tank networks with and without the physics residual against the true draining curve.

    Parameters
    ----------
    pinns : dict
        :func:`quadtank.examples.one_tank_pinn` results by physics weight (0 and 1).
    data_end : float
        End of the training data [s], shaded.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, ax = plt.subplots(figsize=(9, 3.6))
    first = pinns[1.0]
    ax.plot(first.t, first.h_true, "k", lw=1.4, label="true level")
    ax.plot(first.t_data, first.h_data, "ko", ms=4, mfc="none", label="training data")
    ax.plot(pinns[0.0].t, pinns[0.0].h_pred, "C3--", label="network, data only ($w_p = 0$)")
    ax.plot(first.t, first.h_pred, "C0", label="PINN ($w_p = 1$)")
    ax.axvspan(0, data_end, color="0.9", zorder=0)
    ax.set_ylim(0, 16)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("$h_1$ [cm]")
    ax.legend(fontsize=8)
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
