"""Run-time settings read from the environment.

``QUADTANK_FAST=1`` switches the chapters to short runs. It exists for the
notebook tests (nbval) only: the book itself is always built at paper scale.
"""

from __future__ import annotations

import os

__all__ = ["FAST_ENV", "fast_mode", "progress_disabled"]

#: Environment variable that selects the fast (test-only) mode.
FAST_ENV = "QUADTANK_FAST"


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
