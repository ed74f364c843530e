r"""Kalman filtering of the level measurements (Section V-C).

Two filters and a smoother, all built on filterpy and all with the paper's
covariances :math:`Q = 10^{-5} I` and :math:`R = 10^{-2} I`:

- :func:`random_walk_filter` is what the paper's code does: each level is
  its own scalar random walk, :math:`x_{k+1} = x_k + w_k`. It knows nothing
  about the pumps, so it lags every step of the excitation.
- :func:`random_walk_smoother` is the same model with a Rauch-Tung-Striebel
  backward pass: offline only, still model-free, and without the lag.
- :class:`PlantEKF` is an extended Kalman filter on the plant model itself,
  :math:`x_{k+1} = F(x_k, v_k) + w_k`, driven by the *commanded* voltages
  (the actuator noise is unknown to it, and is what ``Q`` stands for). It is
  usable step by step, as the closed loop needs.

Modules of quadtank.estimation
------------------------------
- :mod:`quadtank.estimation.offline`: Kalman filtering of a recorded experiment (Section V-C).
- :mod:`quadtank.estimation.online`: The closed loop's estimators, one sample at a time.
"""

from quadtank.estimation.offline import (
    PAPER_Q,
    PAPER_R,
    PlantEKF,
    ekf_filter,
    random_walk_filter,
    random_walk_smoother,
)
from quadtank.estimation.online import DISTURBANCE_Q, ESTIMATORS, LoopEKF, LoopRandomWalk, LoopRaw, make_estimator

__all__ = [
    "PAPER_Q",
    "PAPER_R",
    "random_walk_filter",
    "random_walk_smoother",
    "PlantEKF",
    "ekf_filter",
    "LoopEKF",
    "LoopRandomWalk",
    "LoopRaw",
    "DISTURBANCE_Q",
    "ESTIMATORS",
    "make_estimator",
]
