"""quadtank: data-driven identification and NMPC of the quadruple-tank process.

The package behind the book. Its modules are named after ideas:

- :mod:`quadtank.plant` -- the process model (Section III-A, Table I), with
  numpy, CasADi and torch backends of one ODE definition;
- :mod:`quadtank.signals` -- excitation and noise;
- :mod:`quadtank.dataset` -- the identification record (Section V-B);
- :mod:`quadtank.estimation` -- Kalman filtering (Section V-C);
- :mod:`quadtank.metrics` -- RMSE, MAE, NRMSE and VAF;
- :mod:`quadtank.models` -- the interface every prediction model shares
  (numpy and CasADi steps), the plant as an oracle, the linearisation;
- :mod:`quadtank.koopman` -- lifting dictionaries, bilinear and linear
  Koopman realisations (Section IV-A);
- :mod:`quadtank.pinn` -- the physics-informed network (Section IV-B);
- :mod:`quadtank.evaluation` -- scoring at one step, one horizon, free run;
- :mod:`quadtank.identification` -- the experiment of Sections V-C to V-E;
- :mod:`quadtank.tuning` -- Optuna studies (Table II);
- :mod:`quadtank.cache` -- trained models on disk;
- :mod:`quadtank.references` -- the closed-loop scenarios (Section V-G);
- :mod:`quadtank.nmpc` -- the NMPC of Sections II-A and IV-C (Table IV);
- :mod:`quadtank.pid` -- the decentralised PI baseline;
- :mod:`quadtank.closed_loop` -- plant, sensors, estimator and controller in
  closed loop, with Table V's metrics;
- :mod:`quadtank.stats` -- Table V's statistics and the tests of the claims;
- :mod:`quadtank.batch` -- parallel, resumable multi-seed batches;
- :mod:`quadtank.examples` -- the small systems of the theory chapter;
- :mod:`quadtank.grading` -- the checks of the assignments;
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
