"""How a class's submissions are graded: their limits, how many at once, the checks' scale, the extra outputs."""

from __future__ import annotations

import os
from dataclasses import dataclass

from quadtank.core import scales
from quadtank.core.validate import positive, positive_int
from quadtank.course.catalogue import MEMORY_MB, TIMEOUT

__all__ = ["GradingSettings", "MIN_MEMORY_MB"]


#: Smallest address-space limit of a submission [MiB]: a kernel that imports the package takes about 1 GiB to
#: start (measured with prlimit), and a check needs room beyond that.
MIN_MEMORY_MB = 2048


@dataclass(frozen=True)
class GradingSettings:
    """How a class's submissions are graded: their limits, how many at once, the checks' scale, the extra outputs.

    Examples
    --------
    >>> GradingSettings(jobs=2).timeout
    900.0
    >>> GradingSettings(timeout=0)
    Traceback (most recent call last):
    ...
    ValueError: timeout must be positive and finite, got 0
    """

    timeout: float = TIMEOUT  # wall-clock limit of one submission's execution [s]
    memory_mb: int = MEMORY_MB  # address-space limit of a submission's processes [MiB]
    jobs: int = 1  # submissions run at once [-]
    feedback: str | os.PathLike | None = None  # folder for each submission's feedback (markdown); None: none
    gradescope: str | os.PathLike | None = None  # a Gradescope results.json to write (one submission only)
    scale: scales.Scale | None = None  # of the checks' records and runs; None: quadtank.core.scales.scale()
    sandbox: bool = True  # each kernel in the bubblewrap sandbox; False: not isolated, said in every row
    scheduler: str | None = None  # a dask.distributed scheduler (tcp://HOST:8786) whose workers run them; None: here

    def __post_init__(self):
        positive(self.timeout, "timeout")
        if positive_int(self.memory_mb, "memory_mb") < MIN_MEMORY_MB:
            raise ValueError(f"memory_mb must be at least {MIN_MEMORY_MB} MiB: a kernel with the package needs about "
                             f"1 GiB of address space to start, so every submission would fail; got {self.memory_mb}")
        positive_int(self.jobs, "jobs")
        for name in ("feedback", "gradescope"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, (str, os.PathLike)):
                raise ValueError(f"{name} must be a path or None, got {type(value).__name__}")
        if self.scale is not None and not isinstance(self.scale, scales.Scale):
            raise ValueError(f"scale must be a quadtank.core.scales.Scale or None, got {type(self.scale).__name__}")
        if not isinstance(self.sandbox, bool):
            raise ValueError(f"sandbox must be a bool, got {self.sandbox!r}")
        if self.scheduler is not None and not (isinstance(self.scheduler, str) and "://" in self.scheduler):
            raise ValueError(f"scheduler must be a scheduler's address such as tcp://HOST:8786, got {self.scheduler!r}")
