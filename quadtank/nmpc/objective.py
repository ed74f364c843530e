"""The closed-loop objective the NMPC minimises, scored on a run."""

from __future__ import annotations

import numpy as np

from quadtank import plant
from quadtank.nmpc.config import NMPCConfig

__all__ = ["objective", "effort_offset"]


def objective(result, config: NMPCConfig | None = None) -> float:
    r"""The NMPC's stage cost summed over a closed-loop run (true levels).

    :math:`\sum_k \|h_k - r_k\|_Q^2 + \|u_k\|_R^2 + \|\Delta u_k\|_{R_d}^2`:
    it scores any controller by the criterion the NMPC is designed for,
    which is how :func:`quadtank.sysid.tuning.tune_dpid` picks the PID baseline.

    Parameters
    ----------
    result : ClosedLoopResult
        The run (its true levels ``h``, references ``r`` and inputs ``u``).
    config : NMPCConfig, optional
        The weights ``q`` (on h1 and h2), ``r`` and ``rd``; Table IV by default.

    Returns
    -------
    float
        The summed cost.
    """
    config = NMPCConfig() if config is None else config
    q = np.asarray(config.q, dtype=float)[:2]
    e = result.h[:, :2] - result.r[:, :2]
    du = np.diff(result.u, axis=0)
    return float(np.sum(q * e ** 2) + config.r * np.sum(result.u ** 2) + config.rd * np.sum(du ** 2))


def effort_offset(config: NMPCConfig | None = None, point: plant.OperatingPoint = plant.P_MINUS) -> float:
    r"""The offset the paper's :math:`\|u\|_R^2` term alone leaves at a steady state, on a perfect model [cm].

    At a steady state with every prediction at rest, the cost per step is
    :math:`e^\top Q e + u^\top R u` with :math:`e = r - h(u)`; its minimum
    has :math:`K^\top Q e = R u` (``K`` the DC gain of the linearisation),
    so :math:`e = (K^\top Q)^{-1} R u`.

    Parameters
    ----------
    config : NMPCConfig, optional
        The NMPC's weights (Table IV's by default).
    point : OperatingPoint
        Where the gain is taken and ``u`` is.

    Returns
    -------
    float
        The larger of the two tanks' offsets [cm].
    """
    config = NMPCConfig() if config is None else config
    K = plant.dc_gain(plant.linearize(point.h, point.v))[:2]
    Q = np.diag(np.asarray(config.q, dtype=float)[:2])
    e = np.linalg.solve(K.T @ Q, config.r * np.asarray(point.v, dtype=float))
    return float(np.max(np.abs(e)))
