"""What a closed-loop run of a batch is asked for, besides its controller and seed: one frozen object.

A :class:`RunSpec` carries the scenario, the loop, the NMPC settings, the
simulated plant, a step in the plant and the DPID's gains through
:func:`quadtank.studies.batch.run_batch`, each run's key
(:func:`quadtank.studies.batch.run_key`), the robustness and
non-minimum-phase studies, and the command line. It is checked when it is
made, so a batch refuses a bad request before any run starts.
"""

from __future__ import annotations

from dataclasses import dataclass

from quadtank import nmpc, plant
from quadtank.controllers import pid
from quadtank.data import references
from quadtank.loop import simulator

__all__ = ["RunSpec"]


@dataclass(frozen=True)
class RunSpec:
    """The request of every run of a batch: what differs between two runs is their controller and seed only.

    Examples
    --------
    >>> RunSpec("steps").loop.duration
    1500.0
    >>> RunSpec("ramp")
    Traceback (most recent call last):
    ...
    ValueError: scenario must be one of ('steps', 'sine', 'plateaus', 'long_steps'), got 'ramp'
    """

    scenario: str  # the reference, a name of quadtank.data.references.scenario
    loop: simulator.LoopConfig = simulator.LoopConfig()  # closed-loop settings of every run
    config: nmpc.NMPCConfig = nmpc.NMPCConfig()  # NMPC settings (the DPID takes its bounds and slew limit from them)
    params: plant.QuadTankParams = plant.MINIMUM_PHASE  # the simulated plant; the estimator keeps the nominal one
    change: simulator.PlantChange | None = None  # a step in the plant during every run (an unmeasured disturbance)
    gains: pid.PIDGains | None = None  # the DPID's gains when not the book's (part of its runs' key then)

    def __post_init__(self):
        references.scenario(self.scenario)
        for field, kind in (("loop", simulator.LoopConfig), ("config", nmpc.NMPCConfig),
                            ("params", plant.QuadTankParams)):
            value = getattr(self, field)
            if not isinstance(value, kind):
                raise ValueError(f"{field} must be a {kind.__module__}.{kind.__name__}, got {type(value).__name__}")
        if self.change is not None and not isinstance(self.change, simulator.PlantChange):
            raise ValueError(f"change must be a quadtank.loop.simulator.PlantChange, got {type(self.change).__name__}")
        if self.gains is not None and not isinstance(self.gains, pid.PIDGains):
            raise ValueError(f"gains must be a quadtank.controllers.pid.PIDGains, got {type(self.gains).__name__}")
