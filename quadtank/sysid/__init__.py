"""System identification, end to end (Sections V-C to V-E): the experiment's setup, the fits,
and the Optuna studies of Table II with the storages they live in.

Modules of quadtank.sysid
-------------------------
- :mod:`quadtank.sysid.experiment`: What an identification experiment is set up with: its protocol, filter and
  models' settings.
- :mod:`quadtank.sysid.storage`: Where Optuna studies live: SQLite, journal or PostgreSQL, one creator at a time.
- :mod:`quadtank.sysid.identification`: The identification experiment of Sections V-C to V-E, end to end.
- :mod:`quadtank.sysid.tuning`: Hyperparameter studies with Optuna (Section V-C, Table II), and the DPID sweep.
"""

from quadtank.sysid.experiment import (
    DEFAULT_FILTER,
    DEFAULT_KOOPMAN,
    FILTERS,
    HORIZON_STEPS,
    PROTOCOLS,
    STABILITY,
    TABLE_II,
    KoopmanConfig,
    Setup,
)
from quadtank.sysid.identification import (
    Identified,
    beyond_training,
    combine,
    estimate,
    evaluate,
    fit_models,
    identify,
    refit,
    spectra,
)
from quadtank.sysid.storage import (
    MAX_TRIALS,
    StudySettings,
    check_storage,
)
from quadtank.sysid.tuning import (
    KOOPMAN_SPACES,
    PENALTY,
    TUNING_SPLIT,
    koopman_config,
    pinn_config,
    summary,
    tune_dpid,
    tune_koopman,
    tune_pinn,
)

__all__ = [
    "PROTOCOLS",
    "FILTERS",
    "STABILITY",
    "HORIZON_STEPS",
    "KoopmanConfig",
    "TABLE_II",
    "DEFAULT_KOOPMAN",
    "DEFAULT_FILTER",
    "Setup",
    "MAX_TRIALS",
    "StudySettings",
    "check_storage",
    "estimate",
    "Identified",
    "fit_models",
    "evaluate",
    "spectra",
    "refit",
    "combine",
    "beyond_training",
    "identify",
    "TUNING_SPLIT",
    "PENALTY",
    "KOOPMAN_SPACES",
    "tune_koopman",
    "tune_pinn",
    "summary",
    "koopman_config",
    "pinn_config",
    "tune_dpid",
]
