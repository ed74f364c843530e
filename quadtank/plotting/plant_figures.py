"""Figures of the plant: the schematic and its step responses."""

from __future__ import annotations

import matplotlib.pyplot as plt
from matplotlib.patches import FancyArrowPatch, Rectangle

from quadtank import plant

__all__ = ["schematic", "step_responses"]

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
