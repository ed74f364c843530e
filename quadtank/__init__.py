"""quadtank: data-driven identification and NMPC of the quadruple-tank process.

The package behind the book. Its folders are its layers, and a folder
imports only from its own layer or the ones below it
(``tests/test_architecture.py`` checks this, that there is no cycle, and
that the house is at most ten floors tall). The closed loop it builds::

        reference ──> controller ──u──> plant ──h──> sensors ──z──> estimator
        (data/)       (controllers/,    (plant/)     (loop/)        (estimation/)
                       nmpc/)  ^                                        │
                               └──────────────── h_est ─────────────────┘

    report and CLI       plotting/  report/  cli/  (python -m quadtank)
                              |
    studies and course   sysid/  studies/  course/
                              |
    control and loop     nmpc/  controllers/  loop/  rig/
                              |
    models               models/  koopman/  estimation/
                              |
    data                 data/
                              |
    plant                plant/
                              |
    utilities            core/

- utilities, :mod:`quadtank.core`: validators, atomic files, SIGTERM
  deferral, content hashes and threads; the :class:`~quadtank.core.scales.Scale`
  a run is made at; the model and controller names; the cache; CasADi's
  tools; the roles (Controller and Estimator protocols);
- plant, :mod:`quadtank.plant`: Section III-A and Table I, one ODE
  evaluated from numpy, CasADi and torch; steady states and linear
  analysis; the integrators;
- data, :mod:`quadtank.data`: excitation signals, the closed-loop reference
  scenarios, metrics, the identification record (Section V-B) and the
  :class:`~quadtank.data.setting.Setting` of the rig;
- models: :mod:`quadtank.models` (the interface every prediction model
  shares, scoring; the PINN in :mod:`quadtank.models.pinn`),
  :mod:`quadtank.koopman` (observables + regressor -> realisation, and the
  stability certificate), :mod:`quadtank.estimation` (Kalman filters);
- control and loop: :mod:`quadtank.nmpc` (Table IV), :mod:`quadtank.controllers`
  (the decentralised PI and the registry behind ``make_controller``),
  :mod:`quadtank.loop` (the simulator of Sections V-F and V-G and its result type),
  :mod:`quadtank.rig` (the same loop on a rig over OPC UA, and a simulated
  rig to practise on);
- studies and course: :mod:`quadtank.sysid` (Sections V-C to V-E and the
  Optuna studies), :mod:`quadtank.studies` (the book's models, batches,
  statistics, robustness, the non-minimum-phase plant, the theory chapter's
  small systems), :mod:`quadtank.course` (the graded assignments);
- report and CLI: :mod:`quadtank.plotting` (figures), :mod:`quadtank.report`
  (formats what each chapter quotes: it computes nothing), :mod:`quadtank.cli`
  (``python -m quadtank``).

torch is imported only where a PINN is trained, saved or loaded.
"""

from quadtank import estimation, plant
from quadtank.data import dataset, metrics, signals
from quadtank.plant.ode import MINIMUM_PHASE, NONMINIMUM_PHASE, QuadTankParams, derivatives

__all__ = [
    "dataset",
    "estimation",
    "metrics",
    "plant",
    "signals",
    "QuadTankParams",
    "MINIMUM_PHASE",
    "NONMINIMUM_PHASE",
    "derivatives",
]

__version__ = "0.1.0"
