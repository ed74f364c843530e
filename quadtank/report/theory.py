"""The theory chapter's findings: EDMD, the bilinear toy, the one-tank PINN, the receding horizon.
"""

from __future__ import annotations

import numpy as np

__all__ = ["edmd_findings", "toy_findings", "one_tank_findings", "receding_findings"]


def edmd_findings(ev, exact, w, ev_bad) -> dict:
    """EDMD's eigenvalues, their error, the recovered eigenfunction and the non-invariant case.

    Parameters
    ----------
    ev : array_like
        Eigenvalues of the fitted matrix, sorted.
    exact : array_like
        The exact ones, sorted alike.
    w : array_like
        The eigenfunction's coefficients, normalised.
    ev_bad : array_like
        Eigenvalues without the :math:`x_1^2` observable.

    Returns
    -------
    dict
        Findings.
    """
    return {"edmd-ev": ", ".join(f"{v:.6f}" for v in ev), "edmd-err": f"{np.abs(np.subtract(ev, exact)).max():.1e}",
            "edmd-w": "({:.3f}, {:.3f}, {:.3f})".format(*w),
            "edmd-ev-bad": ", ".join(f"{v:.4f}" for v in np.sort(np.real(ev_bad))[::-1]),
            "edmd-w-err": float(np.abs(np.subtract(w, [0.0, 1.0, -1.0])).max())}


def toy_findings(x, fits: dict, runs: dict) -> dict:
    """The linear and bilinear fits of the control-affine toy and their free-run errors.

    Parameters
    ----------
    x : array_like
        The toy's states.
    fits : dict
        ``{"linear": LinearKoopman, "bilinear": BilinearKoopman}``.
    runs : dict
        Their free runs, by the same keys.

    Returns
    -------
    dict
        Findings.
    """
    err = {k: float(np.sqrt(np.mean((run - x) ** 2))) for k, run in runs.items()}
    b, lin = fits["bilinear"], fits["linear"]
    return {"toy-lin": f"{err['linear']:.3f}", "toy-bil": f"{err['bilinear']:.1e}",
            "toy-coef": f"a = {b.A[0, 0]:.4f}, b = {b.B[0][0, 0]:.4f}, c = {b.D[0, 0]:.4f}",
            "toy-lin-coef": f"A = {lin.A[0, 0]:.3f}, B = {lin.B[0, 0]:.3f}",
            "toy-range": f"{np.min(x):.2f} to {np.max(x):.2f}", "toy-bil-err": err["bilinear"],
            "toy-lin-err": err["linear"]}


def one_tank_findings(pinns: dict) -> dict:
    """The one-tank networks' largest error beyond the data and their ODE residuals.

    Parameters
    ----------
    pinns : dict
        :func:`quadtank.studies.toys.one_tank_pinn` results by physics weight (0 and 1).

    Returns
    -------
    dict
        Findings.
    """
    beyond = {w: float(np.max(np.abs(r.h_pred - r.h_true)[r.t > 60.0])) for w, r in pinns.items()}
    return {"pinn-beyond-0": f"{beyond[0.0]:.2f}", "pinn-beyond-1": f"{beyond[1.0]:.3f}",
            "pinn-res-0": f"{pinns[0.0].residual_rms:.3f}", "pinn-res-1": f"{pinns[1.0].residual_rms:.4f}",
            "tank-final": f"{pinns[1.0].h_true[-1]:.2f}"}


def receding_findings(sol, predicted, run) -> dict:
    """The receding-horizon demonstration: first input, final level and predicted end level.

    Parameters
    ----------
    sol : Solution
        The NMPC's solve at t = 0.
    predicted : numpy.ndarray
        Its predicted levels.
    run : ClosedLoopResult
        The closed-loop run.

    Returns
    -------
    dict
        Findings.
    """
    return {"mpc-u0": f"({sol.u[0]:.2f}, {sol.u[1]:.2f})", "mpc-h1-30": f"{run.h[-1, 0]:.2f}",
            "mpc-pred-end": f"{predicted[-1, 0]:.2f}"}
