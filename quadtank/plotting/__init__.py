"""Figures of the book. Each function returns a matplotlib ``Figure``.

Modules of quadtank.plotting
----------------------------
- :mod:`quadtank.plotting.plant_figures`: Figures of the plant: the schematic and its step responses.
- :mod:`quadtank.plotting.identification_figures`: Figures of identification: excitation, filtering,
  predictions, losses, spectra, studies.
- :mod:`quadtank.plotting.loop_figures`: Figures of closed loops: runs, bands, the DPID sweep, the horizon, a
  disturbance.
"""

from quadtank.core.names import style  # every figure draws a name in the registry's style
from quadtank.plotting.identification_figures import (
    error_vs_depth,
    excitation,
    filtering,
    identification_runs,
    koopman_spectra,
    loss_curves,
    one_tank,
    study_histories,
    study_slice,
    toy_free_runs,
)
from quadtank.plotting.loop_figures import closed_loop_bands, closed_loop_runs, disturbance_response, dpid_sweep, receding_horizon
from quadtank.plotting.plant_figures import schematic, step_responses

__all__ = [
    "style",
    "schematic",
    "step_responses",
    "excitation",
    "filtering",
    "identification_runs",
    "loss_curves",
    "koopman_spectra",
    "error_vs_depth",
    "study_histories",
    "study_slice",
    "toy_free_runs",
    "one_tank",
    "closed_loop_runs",
    "dpid_sweep",
    "closed_loop_bands",
    "receding_horizon",
    "disturbance_response",
]
