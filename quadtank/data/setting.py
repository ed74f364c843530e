"""A setting of the rig, in one object: the plant, where it runs, its DPID, its estimators and its record.

As do-mpc's templates gather what defines one control problem, a
:class:`Setting` gathers what the book derives from Johansson's choice of
valves: the plant parameters, the operating point the loops start from and
linearise at, the DPID's pairing and IMC time constant, the estimator that
each NMPC formulation is paired with, and the identification record.
:data:`MINIMUM_PHASE` (Table I at P-) and :data:`NONMINIMUM_PHASE`
(Johansson's P+) are the built-in ones; :func:`of` finds the one a plant
belongs to, and :meth:`Setting.with_params` makes one from changed parameters.

This is the one place that asks whether a plant is minimum phase: the
command line, :mod:`quadtank.studies`, :mod:`quadtank.studies`,
:mod:`quadtank.controllers.pid` and :mod:`quadtank.loop.simulator` read the setting instead.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from quadtank import plant
from quadtank.data import dataset

__all__ = ["Setting", "FORMULATION_ESTIMATORS", "MINIMUM_PHASE", "NONMINIMUM_PHASE", "SETTINGS", "of", "named"]

#: The estimator each NMPC formulation is paired with: the plant EKF for the paper's, the EKF with four
#: integrating disturbances for the offset-free one (its disturbance observer needs them).
FORMULATION_ESTIMATORS = {"paper": "ekf", "offset_free": "ekf_disturbance"}


@dataclass(frozen=True)
class Setting:
    """One setting of the rig (see the module's docstring)."""

    name: str  # "minimum" or "nonminimum": the command line's --plant
    params: plant.QuadTankParams  # the plant
    point: plant.OperatingPoint  # where the DPID and the linearisation are taken, and the pumps' voltages at rest
    loop_h0: tuple  # levels a closed loop starts from [cm]
    dpid_pairing: str  # "diagonal" (h1 <- v1) or "crossed" (h1 <- v2): the pairing with a positive relative gain
    dpid_tau_c: float  # IMC closed-loop time constant of the book's DPID [s]
    record: dataset.ExcitationConfig  # Section V-B's identification experiment, started at point.h

    def __post_init__(self):
        if not isinstance(self.params, plant.QuadTankParams):
            raise ValueError(f"params must be a quadtank.plant.QuadTankParams, got {type(self.params).__name__}")
        if not isinstance(self.point, plant.OperatingPoint):
            raise ValueError(f"point must be a quadtank.plant.OperatingPoint, got {type(self.point).__name__}")
        if self.dpid_pairing not in ("diagonal", "crossed"):
            raise ValueError(f"dpid_pairing must be 'diagonal' or 'crossed', got {self.dpid_pairing!r}")
        if not self.dpid_tau_c > 0:
            raise ValueError(f"dpid_tau_c must be a positive time in seconds, got {self.dpid_tau_c!r}")
        if len(self.loop_h0) != 4 or min(self.loop_h0) < 0:
            raise ValueError(f"loop_h0 must hold four non-negative levels, got {self.loop_h0!r}")

    @property
    def minimum_phase(self) -> bool:
        """Whether the setting's plant is minimum phase (Johansson's test)."""
        return plant.is_minimum_phase(self.params)

    def estimator(self, formulation: str) -> str:
        """The loop's estimator for an NMPC formulation (:data:`FORMULATION_ESTIMATORS`).

        Parameters
        ----------
        formulation : {"paper", "offset_free"}
            The formulation.

        Returns
        -------
        str
            A name of :func:`quadtank.estimation.make_estimator`.
        """
        if formulation not in FORMULATION_ESTIMATORS:
            raise ValueError(f"formulation must be one of {tuple(FORMULATION_ESTIMATORS)}, got {formulation!r}")
        return FORMULATION_ESTIMATORS[formulation]

    def with_params(self, params: plant.QuadTankParams) -> Setting:
        """This setting with other plant parameters (a fouled outlet, a drifted pump), everything else kept.

        Parameters
        ----------
        params : QuadTankParams
            The changed plant; it must stay on the same side of Johansson's
            test, since the pairing and the operating point are this setting's.

        Returns
        -------
        Setting
            The setting.
        """
        if not isinstance(params, plant.QuadTankParams):
            raise ValueError(f"params must be a quadtank.plant.QuadTankParams, got {type(params).__name__}")
        if plant.is_minimum_phase(params) != self.minimum_phase:
            raise ValueError(f"params: gamma1 + gamma2 = {params.gamma1 + params.gamma2:g} leaves the "
                             f"{self.name}-phase setting")
        return dataclasses.replace(self, params=params)


#: Table I's plant at Johansson's P-; loops start at the paper's h0, the record from the same levels.
MINIMUM_PHASE = Setting("minimum", plant.MINIMUM_PHASE, plant.P_MINUS, plant.P_MINUS.h, "diagonal", 0.5,
                        dataset.ExcitationConfig(h0=plant.P_MINUS.h))
#: Johansson's non-minimum-phase plant at P+; loops start at rest at P+'s voltages, the pumps paired crossed.
NONMINIMUM_PHASE = Setting("nonminimum", plant.NONMINIMUM_PHASE, plant.P_PLUS,
                           tuple(float(x) for x in plant.steady_state(plant.P_PLUS.v, plant.NONMINIMUM_PHASE)),
                           "crossed", 35.0, dataset.ExcitationConfig(h0=plant.P_PLUS.h))
#: The built-in settings by their command-line names.
SETTINGS = {s.name: s for s in (MINIMUM_PHASE, NONMINIMUM_PHASE)}


def of(params: plant.QuadTankParams) -> Setting:
    """The built-in setting a plant belongs to, by Johansson's test (its parameters are the nominal ones).

    Parameters
    ----------
    params : QuadTankParams
        A plant, perhaps with changed parameters.

    Returns
    -------
    Setting
        :data:`MINIMUM_PHASE` or :data:`NONMINIMUM_PHASE`.

    Examples
    --------
    >>> of(plant.NONMINIMUM_PHASE).dpid_pairing, of(plant.MINIMUM_PHASE).point.v
    ('crossed', (3.0, 3.0))
    """
    if not isinstance(params, plant.QuadTankParams):
        raise ValueError(f"params must be a quadtank.plant.QuadTankParams, got {type(params).__name__}")
    return MINIMUM_PHASE if plant.is_minimum_phase(params) else NONMINIMUM_PHASE


def named(name: str) -> Setting:
    """A built-in setting by its command-line name.

    Parameters
    ----------
    name : {"minimum", "nonminimum"}
        The setting.

    Returns
    -------
    Setting
        The setting.
    """
    if name not in SETTINGS:
        raise ValueError(f"plant must be one of {tuple(SETTINGS)}, got {name!r}")
    return SETTINGS[name]
