"""quadtank: data-driven identification and NMPC of the quadruple-tank process.

The package behind the book. Its modules are named after ideas and stacked
in layers; a module imports only from its own layer or the ones below it
(``tests/test_architecture.py`` checks this, that there is no cycle, and
that no chain of imports is more than ten modules tall)::

    report and CLI    plotting  report  __main__
                          |        |       |
    experiments       identification  tuning  pipeline  batch  robustness  examples  grading  assignments
                          |
    controllers       pid  controllers (registry, adapters, make_controller)
                          |
    closed loop       results  simulator
                          |
    methods           estimation  evaluation  koopman  pinn  nmpc  stats
                          |
    models and data   models  dataset  roles  setting
                          |
    plant and signals plant  signals  references  metrics
                          |
    utilities         _checks  settings  cache  casadi_tools  names

- utilities: :mod:`quadtank._checks` (shared validators, the atomic writer,
  the content hash), :mod:`quadtank.settings` (the scale a chapter runs at,
  the environment), :mod:`quadtank.names` (the model and controller names,
  their labels and styles),
  :mod:`quadtank.cache` (where trained models live),
  :mod:`quadtank.casadi_tools` (qpOASES's banner, JIT builds, cached compiled libraries);
- plant and signals: :mod:`quadtank.plant` (Section III-A, Table I; one ODE
  definition evaluated from numpy, CasADi and torch),
  :mod:`quadtank.signals`, :mod:`quadtank.references` (the closed-loop
  scenarios), :mod:`quadtank.metrics`;
- models and data: :mod:`quadtank.models` (the interface every prediction
  model shares), :mod:`quadtank.dataset` (Section V-B),
  :mod:`quadtank.roles` (the Controller and Estimator protocols),
  :mod:`quadtank.setting` (a setting of the rig: plant, operating point,
  DPID, estimators, record; the minimum- and non-minimum-phase ones);
- methods: :mod:`quadtank.estimation` (Kalman filters),
  :mod:`quadtank.evaluation` (scoring, the hold-out scorer),
  :mod:`quadtank.koopman` (observables + regressor -> realisation),
  :mod:`quadtank.pinn`, :mod:`quadtank.nmpc` (Table IV), :mod:`quadtank.stats`
  (Table V's statistics);
- closed loop: :mod:`quadtank.results` (the result type, Table V's
  metrics, save/load), :mod:`quadtank.simulator` (Sections V-F, V-G);
- controllers: :mod:`quadtank.pid` (the decentralised PI and its IMC gains),
  :mod:`quadtank.controllers` (the registry: each name's builder, and the
  NMPC's closed-loop adapter);
- experiments: :mod:`quadtank.identification` (Sections V-C to V-E),
  :mod:`quadtank.tuning` (Optuna studies, the DPID sweep), :mod:`quadtank.pipeline` (the book's
  models and the paper's tables), :mod:`quadtank.batch` (multi-seed runs),
  :mod:`quadtank.robustness` (plants that are not the model, offset-free
  control), :mod:`quadtank.examples`
  (the theory chapter's small systems), :mod:`quadtank.grading` (the
  assignments' checks), :mod:`quadtank.assignments` (release with
  per-student variants, grading out of process);
- report and CLI: :mod:`quadtank.plotting` (figures), :mod:`quadtank.report`
  (formats what each chapter quotes: its tables and findings; it computes
  nothing), ``python -m quadtank``.

torch is imported only where a PINN is trained, saved or loaded.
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
