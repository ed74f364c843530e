"""Run-time settings: the scale a chapter runs at, and what is read from the environment.

A :class:`Scale` says how much a chapter computes: :data:`PAPER` is the
paper's (the record, the trial counts, the seeds, the simulated times the
book quotes), :data:`FAST` a short one that only checks that every cell runs.
A chapter asks :func:`scale` once and passes the object on; the modules that
build records, studies and closed loops read it (for example
:meth:`quadtank.data.dataset.ExcitationConfig.at`).

``QUADTANK_FAST=1`` selects :data:`FAST`. It exists for the notebook tests
(nbval) only: the book itself is always built at paper scale.

``QUADTANK_PINN_SEED=N`` changes the default training seed of every PINN
(:class:`quadtank.models.pinn.PINNConfig`, 0 when unset). A trained network depends
on its seed, and, in its last digits and then chaotically through L-BFGS, on
the CPU that trains it; ``scripts/pinn_spread.sh`` builds the book with other
seeds to measure how far each PINN-derived figure moves, and the paper-scale
regression tests allow that spread.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

__all__ = ["Scale", "PAPER", "FAST", "scale", "FAST_ENV", "PINN_SEED_ENV", "fast_mode", "pinn_seed",
           "progress_disabled"]


@dataclass(frozen=True)
class Scale:
    """How much a chapter computes: the paper's scale, or a short one for the notebook tests.

    Examples
    --------
    >>> PAPER.seconds(1500.0), FAST.seconds(1500.0)
    (1500.0, 300.0)
    >>> PAPER.thin((0.5, 1.0, 2.0, 5.0)), FAST.thin((0.5, 1.0, 2.0, 5.0))
    ((0.5, 1.0, 2.0, 5.0), (0.5, 2.0))
    """

    name: str  # "paper" or "fast"
    koopman_trials: int  # Optuna trials of a Koopman study [-]
    pinn_trials: int  # Optuna trials of the PINN study [-]
    pinn_trial_epochs: int  # Adam epochs of each PINN study trial [-]
    pinn_trial_iterations: int  # L-BFGS iterations of each PINN study trial [-]
    seeds: int  # closed-loop noise seeds of a batch that reproduces the paper (Table V) [-]
    study_seeds: int  # closed-loop noise seeds of the book's own studies (robustness, non-minimum phase) [-]
    time_fraction: float  # share of a closed-loop run's paper length that is simulated [-]
    one_tank_epochs: int  # Adam epochs of the theory chapter's one-tank networks [-]
    studied: tuple | None  # the only controllers a study puts in closed loop (None: every one asked for)

    def __post_init__(self):
        if self.name not in ("paper", "fast"):
            raise ValueError(f"name must be 'paper' or 'fast', got {self.name!r}")
        for field in ("koopman_trials", "pinn_trials", "pinn_trial_epochs", "pinn_trial_iterations", "seeds",
                      "study_seeds", "one_tank_epochs"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{field} must be a positive integer, got {value!r}")
        if self.study_seeds > self.seeds:
            raise ValueError(f"study_seeds must be at most seeds ({self.seeds}), got {self.study_seeds!r}")
        if self.studied is not None and not (isinstance(self.studied, tuple) and self.studied
                                             and all(isinstance(n, str) for n in self.studied)):
            raise ValueError(f"studied must be None or a non-empty tuple of names, got {self.studied!r}")
        if not 0.0 < self.time_fraction <= 1.0:
            raise ValueError(f"time_fraction must be in (0, 1], got {self.time_fraction!r}")

    @property
    def fast(self) -> bool:
        """Whether this is the short scale of the notebook tests (never used for a quoted number).

        At it the record is the 600 s test record instead of Section V-B's 5000 s one.
        """
        return self.name == "fast"

    def seconds(self, paper: float) -> float:
        """A simulated time at this scale: the paper's, or its :attr:`time_fraction`, rounded to the second.

        Parameters
        ----------
        paper : float
            The time at paper scale [s].

        Returns
        -------
        float
            The time to simulate [s].
        """
        if not paper > 0:
            raise ValueError(f"paper must be a positive time in seconds, got {paper!r}")
        return float(paper) if self.time_fraction == 1.0 else float(max(1.0, round(paper * self.time_fraction)))

    def seed_range(self) -> range:
        """The closed-loop noise seeds of a batch that reproduces the paper: ``range(seeds)``.

        Returns
        -------
        range
            The seeds.
        """
        return range(self.seeds)

    def study_seed_range(self) -> range:
        """The closed-loop noise seeds of the book's own studies: ``range(study_seeds)``.

        A study compares formulations whose offsets differ by several times
        their spread over seeds; five seeds give each mean its confidence
        interval and let both tests of :func:`quadtank.studies.stats.compare` reject
        at the 1 % level (the Mann-Whitney test can from five against five).

        Returns
        -------
        range
            The seeds, the first of :meth:`seed_range`'s.
        """
        return range(self.study_seeds)

    def controllers(self, names) -> tuple:
        """The controllers a study runs at this scale: all of ``names``, or those of :attr:`studied`.

        Parameters
        ----------
        names : sequence of str
            The controllers at paper scale.

        Returns
        -------
        tuple
            The controllers, in the order given.
        """
        names = tuple(names)
        return names if self.studied is None else tuple(n for n in names if n in self.studied)

    def thin(self, candidates) -> tuple:
        """The candidates of a sweep at this scale: all of them, or every other one.

        Parameters
        ----------
        candidates : sequence
            The paper's candidates.

        Returns
        -------
        tuple
            The candidates swept.
        """
        candidates = tuple(candidates)
        return candidates if not self.fast else candidates[::2]


#: The paper's scale: Section V-B's record, 40 Koopman and 8 PINN trials, 10 seeds for Table V and 5 for the
#: book's own studies, full-length runs.
PAPER = Scale("paper", koopman_trials=40, pinn_trials=8, pinn_trial_epochs=300,
              pinn_trial_iterations=50, seeds=10, study_seeds=5, time_fraction=1.0, one_tank_epochs=4000,
              studied=None)
#: The notebook tests' scale: a 600 s record, a few trials, two seeds, a fifth of each run, three controllers per study.
FAST = Scale("fast", koopman_trials=3, pinn_trials=2, pinn_trial_epochs=10,
             pinn_trial_iterations=2, seeds=2, study_seeds=2, time_fraction=0.2, one_tank_epochs=300,
             studied=("bilinear_koopman", "oracle", "dpid"))

#: Environment variable that selects the fast (test-only) mode.
FAST_ENV = "QUADTANK_FAST"
#: Environment variable that sets the default training seed of every PINN.
PINN_SEED_ENV = "QUADTANK_PINN_SEED"


def _flag(name: str) -> bool:
    value = os.environ.get(name, "").strip().lower()
    if value in ("", "0", "false", "no", "off"):
        return False
    if value in ("1", "true", "yes", "on"):
        return True
    raise ValueError(f"{name} must be 0/1, true/false, yes/no or on/off, got {value!r}")


def fast_mode() -> bool:
    """True when ``QUADTANK_FAST`` is set to a true value.

    Returns
    -------
    bool
        Whether the chapters should run short.

    Examples
    --------
    >>> import os
    >>> os.environ.pop(FAST_ENV, None) and None
    >>> fast_mode()
    False
    """
    return _flag(FAST_ENV)


def scale() -> Scale:
    """The scale the chapters run at: :data:`FAST` when ``QUADTANK_FAST`` is set, :data:`PAPER` otherwise.

    Returns
    -------
    Scale
        The scale.
    """
    return FAST if fast_mode() else PAPER


def progress_disabled() -> bool:
    """True when progress bars should stay silent: in fast mode or with ``TQDM_DISABLE`` set.

    The test suite sets ``TQDM_DISABLE=1`` (``tests/conftest.py``); nothing
    here guesses whether it runs under a test runner.

    Returns
    -------
    bool
        Whether to hide progress bars by default.
    """
    return fast_mode() or _flag("TQDM_DISABLE")


def pinn_seed() -> int:
    """The default PINN training seed: ``QUADTANK_PINN_SEED``, or 0 when it is unset.

    Returns
    -------
    int
        A non-negative seed.

    Raises
    ------
    ValueError
        When the variable is not a non-negative integer (the message names it).

    Examples
    --------
    >>> import os
    >>> os.environ.pop(PINN_SEED_ENV, None) and None
    >>> pinn_seed()
    0
    """
    value = os.environ.get(PINN_SEED_ENV, "").strip()
    if not value:
        return 0
    if not value.isdigit() or len(value) > 9:
        raise ValueError(f"{PINN_SEED_ENV} must be a non-negative integer below 10**9, got {value!r}")
    return int(value)
