"""The roles of a closed loop, as small protocols: what a controller and an estimator must offer.

Following do-mpc's roles, each has one step verb:

- a :class:`Controller` maps the estimate, the last input and the reference
  window to a :class:`Decision` (``control``);
- an :class:`Estimator` maps a measurement and the last input to a level
  estimate (``step``);
- a model is a :class:`quadtank.models.Model` (``step``);
- the simulator is :func:`quadtank.loop.simulator.run`, and its result a
  :class:`quadtank.loop.results.ClosedLoopResult`.

The protocols are structural (:class:`typing.Protocol`): a student's own
controller needs only the members, not a base class. ``isinstance`` checks
the members' presence, and :func:`quadtank.loop.simulator.run` checks it before
a run starts.

A controller may also offer its decision as one CasADi function, a
:class:`Policy` (the book's NMPCs do): the simulator then fuses the whole
sample (sensor noise, estimator, decision, actuator noise and plant step)
into one call. A controller written in Python takes the general path.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Decision", "Controller", "Estimator", "Policy"]


@dataclass
class Decision:
    """What a controller returns at one sample."""

    u: np.ndarray  # input to apply [V]
    success: bool = True  # False when the controller fell back
    status: str = "ok"  # solver status or fallback reason
    solve_time: float = 0.0  # wall-clock time of the decision [s]
    iterations: int = 0  # solver iterations [-]


@dataclass(frozen=True)
class Policy:
    """A controller's decision as one CasADi function, offered by ``controller.policy(width)``.

    ``function`` maps one packed input ``[h_est (4), u_prev (2), r_window
    ((preview + 1) * width, row by row), memory (n)]`` to one packed output
    ``[u (2), code (1), memory (n)]``. ``code`` indexes ``status``; 0 is
    success, and any other code means the controller fell back to an input
    within its limits. ``memory`` is what the controller carries from one
    sample to the next (the NMPC's plan); ``finish`` receives the last one.
    When ``compiled`` is set, the simulator compiles the estimator and the
    plant step as well (see :func:`quadtank.core.casadi_tools.compiled`).
    """

    function: object  # casadi.Function, one packed input and one packed output
    memory: np.ndarray  # memory at the start of the run
    status: tuple  # status text of each code
    finish: object  # callable taking the memory after the last sample
    compiled: bool = False  # the function is compiled C: the simulator then compiles its own parts too


@runtime_checkable
class Controller(Protocol):
    """A closed-loop controller.

    ``preview`` is how many future reference samples it needs. A controller
    may also set ``du_max``, the slew limit it promises per sample [V]; the
    result records it and :func:`quadtank.loop.results.constraint_violation`
    checks it (``inf``, no promise, when it is missing).
    """

    name: str
    dt: float
    preview: int

    def reset(self, h, u) -> None:
        """Start a new run.

        Parameters
        ----------
        h : numpy.ndarray, shape (4,)
            Initial levels [cm].
        u : numpy.ndarray, shape (2,)
            Input applied before the start [V].
        """

    def control(self, h_est, u_prev, r_window) -> Decision:
        """The input for this sample.

        Parameters
        ----------
        h_est : numpy.ndarray, shape (4,)
            Level estimate [cm].
        u_prev : numpy.ndarray, shape (2,)
            Input applied over the last sample [V].
        r_window : numpy.ndarray, shape (preview + 1, 2)
            ``r_window[i]`` is :math:`r_{k+i}` [cm].

        Returns
        -------
        Decision
            The input and how it was found.
        """


@runtime_checkable
class Estimator(Protocol):
    """A closed-loop level estimator; ``x`` is its current estimate [cm]."""

    name: str
    x: np.ndarray

    def step(self, z, u) -> np.ndarray:
        """Update with a measurement.

        Parameters
        ----------
        z : numpy.ndarray, shape (4,)
            Measured levels [cm].
        u : numpy.ndarray, shape (2,)
            Input commanded over the last sample [V].

        Returns
        -------
        numpy.ndarray, shape (4,)
            The new estimate [cm].
        """
