"""Run-time settings read from the environment.

``QUADTANK_FAST=1`` switches the chapters to short runs. It exists for the
notebook tests (nbval) only: the book itself is always built at paper scale.

``QUADTANK_PINN_SEED=N`` changes the default training seed of every PINN
(:class:`quadtank.pinn.PINNConfig`, 0 when unset). A trained network depends
on its seed, and, in its last digits and then chaotically through L-BFGS, on
the CPU that trains it; ``scripts/pinn_spread.sh`` builds the book with other
seeds to measure how far each PINN-derived figure moves, and the paper-scale
regression tests allow that spread.
"""

from __future__ import annotations

import os

__all__ = ["FAST_ENV", "PINN_SEED_ENV", "fast_mode", "pinn_seed", "progress_disabled"]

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
