"""The experiment's data: excitation signals, closed-loop reference scenarios, metrics, the
identification record (Section V-B) and the settings of the rig.

Modules of quadtank.data
------------------------
- :mod:`quadtank.data.signals`: Excitation and noise signals (Section V-B).
- :mod:`quadtank.data.references`: Reference trajectories for the closed-loop scenarios (Section V-G).
- :mod:`quadtank.data.metrics`: Prediction and tracking error metrics, defined once for the whole book.
- :mod:`quadtank.data.dataset`: The identification dataset (Section V-B).
- :mod:`quadtank.data.setting`: A setting of the rig, in one object: the plant, where it runs, its DPID, its
  estimators and its record.
"""

from quadtank.data.dataset import (
    COLUMNS,
    ExcitationConfig,
    IdentificationData,
    block_average,
    check_stride,
    generate,
    transitions,
)
from quadtank.data.metrics import mae, nrmse, rmse, vaf
from quadtank.data.references import SCENARIOS, Sinusoid, Steps, evaluate, long_steps, plateaus, scenario, sinusoid, step_cascade
from quadtank.data.setting import FORMULATION_ESTIMATORS, MINIMUM_PHASE, NONMINIMUM_PHASE, SETTINGS, Setting, named, of
from quadtank.data.signals import add_noise, make_rng, random_steps

__all__ = [
    "make_rng",
    "random_steps",
    "add_noise",
    "Steps",
    "Sinusoid",
    "step_cascade",
    "sinusoid",
    "plateaus",
    "long_steps",
    "SCENARIOS",
    "scenario",
    "evaluate",
    "rmse",
    "mae",
    "nrmse",
    "vaf",
    "ExcitationConfig",
    "IdentificationData",
    "generate",
    "COLUMNS",
    "transitions",
    "block_average",
    "check_stride",
    "Setting",
    "FORMULATION_ESTIMATORS",
    "MINIMUM_PHASE",
    "NONMINIMUM_PHASE",
    "SETTINGS",
    "of",
    "named",
]
