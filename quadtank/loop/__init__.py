"""The closed loop: the simulator of Sections V-F and V-G and the result type it returns.

Modules of quadtank.loop
------------------------
- :mod:`quadtank.loop.results`: Results of a closed-loop run: the logged series, Table V's metrics, and save/load.
- :mod:`quadtank.loop.simulator`: The simulator of Sections V-F and V-G: plant, sensors, estimator and a
  controller in closed loop.
"""

from quadtank.loop.results import (
    FORMAT,
    ClosedLoopResult,
    constraint_violation,
    input_variation,
    load,
    performance,
    save,
    steady_offset,
)
from quadtank.loop.simulator import MAX_PREVIEW, MAX_STEPS, OUTPUT_TOL, LoopConfig, PlantChange, nominal_params, run

__all__ = [
    "ClosedLoopResult",
    "performance",
    "steady_offset",
    "constraint_violation",
    "input_variation",
    "save",
    "load",
    "FORMAT",
    "LoopConfig",
    "PlantChange",
    "run",
    "nominal_params",
    "OUTPUT_TOL",
    "MAX_STEPS",
    "MAX_PREVIEW",
]
