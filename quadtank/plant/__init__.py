r"""The quadruple-tank process (Section III-A, Table I).

The four mass balances are written **once**, in :func:`~quadtank.plant.ode.balances`, with the
arithmetic left to the caller's backend. :func:`derivatives` evaluates them
on numpy arrays, CasADi symbols or torch tensors:

.. math::

    \dot h_1 &= -\tfrac{a_1}{A_1}\sqrt{2 g h_1} + \tfrac{a_3}{A_1}\sqrt{2 g h_3}
               + \tfrac{\gamma_1 k_1}{A_1} v_1, \\
    \dot h_2 &= -\tfrac{a_2}{A_2}\sqrt{2 g h_2} + \tfrac{a_4}{A_2}\sqrt{2 g h_4}
               + \tfrac{\gamma_2 k_2}{A_2} v_2, \\
    \dot h_3 &= -\tfrac{a_3}{A_3}\sqrt{2 g h_3} + \tfrac{(1-\gamma_2) k_2}{A_3} v_2, \\
    \dot h_4 &= -\tfrac{a_4}{A_4}\sqrt{2 g h_4} + \tfrac{(1-\gamma_1) k_1}{A_4} v_1.

Everything else in this package (steady states, linearisation, zeros and the
simulator) is derived from that one definition.

Modules of quadtank.plant
-------------------------
- :mod:`quadtank.plant.ode`: The plant's parameters and its ODE (Section III-A, Table I), written once for
  numpy, CasADi and torch.
- :mod:`quadtank.plant.analysis`: Steady states, linearisation, zeros, gains and step responses of the plant.
- :mod:`quadtank.plant.integrate`: Integrators of the plant: the checked sub-step, RK4 in numpy and CasADi,
  and the reference solver.
"""

from quadtank.plant.analysis import (
    Analysis,
    Linearization,
    analyse,
    dc_gain,
    is_minimum_phase,
    linearize,
    relative_gain,
    steady_state,
    step_responses,
    transmission_zeros,
    voltages_for_levels,
    zeros_closed_form,
)
from quadtank.plant.integrate import (
    MAX_SUBSTEP,
    MAX_SUBSTEPS,
    STIFF_LEVEL,
    check_integrable,
    rk4,
    simulate,
    simulate_reference,
    step_function,
    substep_count,
)
from quadtank.plant.ode import (
    LEVEL_FLOOR,
    MINIMUM_PHASE,
    NONMINIMUM_PHASE,
    P_MINUS,
    P_PLUS,
    RIG_HEIGHT,
    OperatingPoint,
    QuadTankParams,
    derivatives,
)

__all__ = [
    "rk4",
    "LEVEL_FLOOR",
    "QuadTankParams",
    "MINIMUM_PHASE",
    "NONMINIMUM_PHASE",
    "RIG_HEIGHT",
    "OperatingPoint",
    "P_MINUS",
    "P_PLUS",
    "derivatives",
    "steady_state",
    "voltages_for_levels",
    "Linearization",
    "linearize",
    "transmission_zeros",
    "zeros_closed_form",
    "dc_gain",
    "relative_gain",
    "is_minimum_phase",
    "Analysis",
    "analyse",
    "step_responses",
    "MAX_SUBSTEP",
    "MAX_SUBSTEPS",
    "STIFF_LEVEL",
    "check_integrable",
    "substep_count",
    "step_function",
    "simulate",
    "simulate_reference",
]
