"""The one interface every prediction model shares, and how models are scored (Section V-E).

:mod:`quadtank.models.pinn` (the physics-informed network) is imported on its own, because it
loads torch: ``from quadtank.models import pinn``.

Modules of quadtank.models
--------------------------
- :mod:`quadtank.models.base`: The one interface every prediction model shares.
- :mod:`quadtank.models.pinn_config`: The PINN's settings, its collocation variant and its training history (no torch).
- :mod:`quadtank.models.evaluation`: Scoring a model's predictions at three depths (Section V-E, Table III).
"""

from quadtank.models.base import ComposedModel, LinearizedModel, Model, PlantModel, check_state
from quadtank.models.evaluation import (
    DEPTH_STEPS,
    DIVERGED,
    TANKS,
    Grid,
    depth_curve,
    depth_curves,
    free_run,
    holdout,
    horizon_errors,
    k_step,
    on_grid,
    one_step,
    range_errors,
    resample,
    score,
    worst_vaf,
)

__all__ = [
    "Model",
    "PlantModel",
    "LinearizedModel",
    "ComposedModel",
    "check_state",
    "resample",
    "Grid",
    "on_grid",
    "holdout",
    "one_step",
    "k_step",
    "free_run",
    "score",
    "depth_curve",
    "depth_curves",
    "horizon_errors",
    "range_errors",
    "worst_vaf",
    "DIVERGED",
    "TANKS",
    "DEPTH_STEPS",
]
