"""quadtank: data-driven identification and NMPC of the quadruple-tank process.

The package behind the book. Its modules are named after ideas:

- :mod:`quadtank.plant` -- the process model (Section III-A, Table I), with
  numpy, CasADi and torch backends of one ODE definition;
- :mod:`quadtank.signals` -- excitation and noise;
- :mod:`quadtank.dataset` -- the identification record (Section V-B);
- :mod:`quadtank.estimation` -- Kalman filtering (Section V-C);
- :mod:`quadtank.metrics` -- RMSE, MAE, NRMSE and VAF;
- :mod:`quadtank.plotting` -- the book's figures;
- :mod:`quadtank.settings` -- the test-only fast mode.
"""

from . import dataset, estimation, metrics, plant, settings, signals
from .plant import MINIMUM_PHASE, NON_MINIMUM_PHASE, QuadTankParams, derivatives

__all__ = [
    "dataset",
    "estimation",
    "metrics",
    "plant",
    "settings",
    "signals",
    "QuadTankParams",
    "MINIMUM_PHASE",
    "NON_MINIMUM_PHASE",
    "derivatives",
]

__version__ = "0.1.0"
