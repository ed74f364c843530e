"""How fast the book's controllers run: the real-time factor of the compiled loop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from quadtank import controllers, nmpc
from quadtank.core.casadi_tools import compiler
from quadtank.data import references, setting
from quadtank.loop import simulator

__all__ = ["SPEED_VARIANTS", "rti_speed"]

#: The implementations :func:`rti_speed` compares: (label, NMPC settings, fused closed loop).
SPEED_VARIANTS = (
    ("sqpmethod", {"rti": "sqpmethod", "jit": False}, False),
    ("fused step", {"jit": False}, False),
    ("fused sample", {"jit": False}, True),
    ("fused sample, compiled", {"jit": True}, True),
)


def rti_speed(fitted: dict, names=("bilinear_koopman", "pinn"), loop: simulator.LoopConfig = simulator.LoopConfig(),
              reference=references.sinusoid, seed: int = 0, offset_free: bool = False) -> dict:
    """Time every real-time-iteration implementation of :data:`SPEED_VARIANTS` in the same closed loop.

    - ``sqpmethod``: CasADi's ``sqpmethod`` (one iteration), one Python call
      per role and sample (the reference);
    - ``fused step``: the fused real-time iteration, one Python call per role;
    - ``fused sample``: the whole sample (noise, estimator, the fused step,
      plant) in one CasADi call;
    - ``fused sample, compiled``: the same, compiled to C (skipped without a
      C compiler).

    Each variant first runs two samples, so that what is built or compiled
    once (and cached) is not timed.

    Parameters
    ----------
    fitted : dict
        Models by name (:func:`control_models`).
    names : sequence of str
        NMPC controllers to time.
    loop : LoopConfig
        The closed loop (the full 1500 s by default).
    reference : callable
        The reference (the sinusoid by default).
    seed : int
        Noise seed.
    offset_free : bool
        Time the offset-free NMPC with its estimator (the EKF with
        integrating disturbances) instead of the paper's.

    Returns
    -------
    dict
        ``{(name, variant): {"step": per-sample step times [s], "per_sample":
        loop wall time per sample [s], "rtf", "u": inputs, "dt": period [s]}}``. ``step`` is the
        NMPC call in the first two variants and the whole sample's call in
        the fused loops.
    """
    if not isinstance(offset_free, bool):
        raise ValueError(f"offset_free must be a bool, got {offset_free!r}")
    try:
        compiler()
        can_compile = True
    except ValueError:  # no C compiler: the compiled variant is left out
        can_compile = False
    out = {}
    if offset_free:
        loop = replace(loop, estimator=setting.FORMULATION_ESTIMATORS["offset_free"])
    warm = replace(loop, duration=2 * loop.dt)
    for name in names:
        for label, options, fused in SPEED_VARIANTS:
            if options.get("jit") and not can_compile:
                continue
            config = nmpc.NMPCConfig(**options, offset_free=offset_free)
            ctrl = controllers.make_controller(name, fitted, config, loop.dt)
            simulator.run(ctrl, reference, warm, seed=seed, progress=False, fused=fused)
            res = simulator.run(ctrl, reference, loop, seed=seed, progress=False, fused=fused)
            out[name, label] = {"step": np.asarray(res.solve_time), "per_sample": res.wall_time / res.steps,
                                "rtf": loop.duration / res.wall_time, "u": res.u, "dt": loop.dt}
    return out
