"""The book's controllers by name: the decentralised PI (:mod:`~quadtank.controllers.pid`), the
NMPC's closed-loop adapter and the registry behind :func:`make_controller`.

Modules of quadtank.controllers
-------------------------------
- :mod:`quadtank.controllers.pid`: Decentralised PID baseline (DPID): two loops, v1 -> h1 and v2 -> h2 (or crossed).
- :mod:`quadtank.controllers.registry`: The book's controllers by name: one registry, the closed-loop adapters
  and :func:`make_controller`.
"""

from quadtank.controllers.pid import (
    BOOK_TAU_C,
    BOOK_TAU_C_CROSSED,
    PAIRINGS,
    TUNING_STEPS,
    TUNING_STEPS_CROSSED,
    DecentralizedPID,
    PIDGains,
    book_gains,
    imc_tuning,
    pairing_for,
)
from quadtank.controllers.registry import (
    CONTROLLER_NAMES,
    MODEL_NAMES,
    REGISTRY,
    Entry,
    NMPCController,
    label,
    make_controller,
    short_label,
)

__all__ = [
    "CONTROLLER_NAMES",
    "MODEL_NAMES",
    "label",
    "short_label",
    "PIDGains",
    "DecentralizedPID",
    "imc_tuning",
    "pairing_for",
    "book_gains",
    "BOOK_TAU_C",
    "BOOK_TAU_C_CROSSED",
    "TUNING_STEPS",
    "TUNING_STEPS_CROSSED",
    "PAIRINGS",
    "Entry",
    "REGISTRY",
    "NMPCController",
    "make_controller",
]
