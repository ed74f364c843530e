"""Figures of identification: excitation, filtering, predictions, losses, spectra, studies."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from quadtank.core.names import style

__all__ = [
    "excitation", "filtering", "identification_runs", "loss_curves", "koopman_spectra", "error_vs_depth",
    "study_histories", "study_slice", "toy_free_runs", "one_tank",
]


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
    import warnings

    import optuna

    with warnings.catch_warnings():  # optuna marks its matplotlib slice plot experimental
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        fig = optuna.visualization.matplotlib.plot_slice(study).flatten()[0].figure
    fig.set_size_inches(11, 3.5)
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
        :func:`quadtank.studies.toys.one_tank_pinn` results by physics weight (0 and 1).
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
