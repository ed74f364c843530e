r"""Results of a closed-loop run: the logged series, Table V's metrics, and save/load.

:class:`ClosedLoopResult` holds every logged series of one run;
:func:`performance` computes Table V's metrics from it,
:func:`constraint_violation` checks the limits it promised, and :func:`save`
and :func:`load` write and read it as ``.npz`` (atomically, no pickles). The
NMPC's own stage cost of a run is :func:`quadtank.nmpc.objective`.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, fields

import numpy as np

from quadtank.core.files import atomic_write
from quadtank.core.validate import non_negative, positive
from quadtank.data import metrics as _metrics

__all__ = ["ClosedLoopResult", "performance", "steady_offset", "constraint_violation", "input_variation",
           "save", "load", "FORMAT"]

#: Format tag of a saved run.
FORMAT = "quadtank-closed-loop-1"


@dataclass
class ClosedLoopResult:
    """The logged time series of one closed-loop run (row ``k`` is sample :math:`t_k`)."""

    t: np.ndarray  # sample times [s]
    r: np.ndarray  # references r_k (h1, h2) [cm]
    h: np.ndarray  # true levels [cm]
    y: np.ndarray  # measurements [cm]
    h_est: np.ndarray  # estimates the controller used [cm]
    u: np.ndarray  # commanded inputs [V]
    v: np.ndarray  # inputs the pumps received (with actuator noise) [V]
    solve_time: np.ndarray  # controller time per sample [s]
    success: np.ndarray  # False where the controller fell back
    status: np.ndarray  # solver status per sample
    wall_time: float  # wall-clock time of the whole loop [s]
    controller: str = ""
    scenario: str = ""
    seed: int = 0
    dt: float = 0.2  # sampling period [s]
    u_low: float = 0.0  # input bounds the run enforced [V]
    u_high: float = 6.0
    du_max: float = float("inf")  # slew limit the run enforced [V]; inf for none
    request: str = ""  # key of the request the run answers (quadtank.studies.batch.run_key); "" when not recorded
    plant: str = ""  # the simulated plant as JSON: its parameters and any mid-run change; "" when not recorded
    estimator: str = ""  # the loop's estimator; "" when not recorded
    formulation: str = ""  # the controller's formulation ("paper", "offset_free"); "" when it has none

    @property
    def steps(self) -> int:
        """Samples in the run."""
        return int(self.t.shape[0])

    @property
    def failures(self) -> int:
        """Samples where the controller fell back."""
        return int(np.count_nonzero(~self.success))


def performance(result: ClosedLoopResult, start: float = 0.0) -> dict:
    r"""Table V's metrics of a run, pooled over :math:`h_1, h_2` against the true levels.

    - ``rmse`` :math:`= \sqrt{\frac{1}{2n}\sum_k (e_{1,k}^2 + e_{2,k}^2)}` [cm];
    - ``nrmse`` = rmse / (max r - min r) [-] (0.4403 / 6 = 0.0734 in Table V);
    - ``ise`` :math:`= \sum_k (e_{1,k}^2 + e_{2,k}^2)\,\Delta t` [cm^2 s];
    - ``rtf`` = simulated time / wall-clock time of the whole loop [-];
    - ``solve_time_median_ms``, ``solve_time_p99_ms`` per sample [ms];
    - ``solver_failures`` and ``steps``.

    Parameters
    ----------
    result : ClosedLoopResult
        The run.
    start : float
        Skip the run before this time for the error metrics [s].

    Returns
    -------
    dict
        The metrics by name.
    """
    keep = result.t >= start - 1e-9
    e = (result.h[keep, :2] - result.r[keep, :2])
    r = result.r[keep, :2]
    rmse = float(_metrics.rmse(r.ravel(), result.h[keep, :2].ravel()))  # pooled over h1 and h2
    span = float(r.max() - r.min())
    return {
        "rmse": rmse,
        "nrmse": rmse / span if span > 0 else float("nan"),
        "ise": float(np.sum(e ** 2) * result.dt),
        "rtf": float(result.steps * result.dt / result.wall_time) if result.wall_time > 0 else float("inf"),
        "solve_time_median_ms": float(np.median(result.solve_time) * 1e3),
        "solve_time_p99_ms": float(np.percentile(result.solve_time, 99) * 1e3),
        "solver_failures": result.failures,
        "steps": result.steps,
    }


def steady_offset(result: ClosedLoopResult, hold: float, tail: float = 50.0, before: float = 0.0) -> dict:
    r"""Steady-state offset of a run on piecewise-constant set-points held ``hold`` seconds each.

    For every segment, the mean of :math:`|r - h|` (true levels, :math:`h_1`
    and :math:`h_2`) over the ``tail`` seconds that end ``before`` seconds
    ahead of the segment's end; the offset is the mean over segments and
    tanks. ``before = 0`` is the last ``tail`` seconds of each segment. A
    controller that sees the reference :math:`N_p` samples ahead starts on
    the next step that long before it: ``before =`` :math:`N_p \Delta t`
    measures the offset before that anticipation begins.

    Parameters
    ----------
    result : ClosedLoopResult
        The run.
    hold : float
        Segment length [s].
    tail : float
        Window per segment [s].
    before : float
        Gap between the window's end and the segment's end [s].

    Returns
    -------
    dict
        ``offset`` [cm], ``per_segment`` (one value per complete segment, the
        mean of the two tanks) [cm] and ``segments``.
    """
    hold, tail, before = positive(hold, "hold"), positive(tail, "tail"), non_negative(before, "before")
    if tail + before > hold:
        raise ValueError(f"tail + before ({tail + before:g} s) must not exceed hold ({hold:g} s)")
    n = int(np.floor((result.t[-1] + result.dt) / hold + 1e-9))
    if n < 1:
        raise ValueError(f"hold: the run ({result.t[-1] + result.dt:g} s) holds no complete segment of {hold:g} s")
    per = []
    for j in range(n):
        end = (j + 1) * hold - before
        window = (result.t >= end - tail - 1e-9) & (result.t < end - 1e-9)
        per.append(float(np.mean(np.abs(result.r[window, :2] - result.h[window, :2]))))
    return {"offset": float(np.mean(per)), "per_segment": per, "segments": n}


def constraint_violation(result: ClosedLoopResult) -> dict:
    """Largest violation of the input bounds and of the slew limit over a run (0 when they hold).

    Parameters
    ----------
    result : ClosedLoopResult
        The run.

    Returns
    -------
    dict
        ``{"bounds": V, "slew": V}``.
    """
    u = result.u
    moves = np.abs(np.diff(u, axis=0))
    return {
        "bounds": float(max(0.0, np.max(result.u_low - u), np.max(u - result.u_high))),
        "slew": float(max(0.0, np.max(moves) - result.du_max)) if np.isfinite(result.du_max) else 0.0,
    }


def input_variation(result: ClosedLoopResult) -> float:
    """Total input variation :math:`\\sum_k |\\Delta u_k|` of a run, over both pumps [V].

    Parameters
    ----------
    result : ClosedLoopResult
        The run.

    Returns
    -------
    float
        The variation.
    """
    return float(np.abs(np.diff(result.u, axis=0)).sum())


_ARRAYS = ("t", "r", "h", "y", "h_est", "u", "v", "solve_time", "success", "status")


def save(result: ClosedLoopResult, path) -> None:
    """Write a run to ``path`` (``.npz``) atomically: a partial file never replaces a good one.

    Parameters
    ----------
    result : ClosedLoopResult
        The run.
    path : str or os.PathLike
        File to write.
    """
    payload = {f.name: getattr(result, f.name) for f in fields(result)}
    payload["status"] = np.asarray(result.status, dtype=str)
    payload["format"] = np.array(FORMAT)
    with atomic_write(path) as fh:
        np.savez(fh, **{k: np.asarray(v) for k, v in payload.items()})


def load(path) -> ClosedLoopResult:
    """Read a run written by :func:`save` (no pickles: ``allow_pickle=False``).

    Parameters
    ----------
    path : str or os.PathLike
        File written by :func:`save`.

    Returns
    -------
    ClosedLoopResult
        The run.
    """
    try:
        result = _load(path)
    except (OSError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise ValueError(f"path: {path} is not a readable quadtank closed-loop result "
                         f"({type(exc).__name__}: {exc})") from None
    problem = _inconsistency(result)
    if problem:
        raise ValueError(f"path: {path} is a damaged quadtank closed-loop result: {problem}")
    return result


def _inconsistency(result: ClosedLoopResult) -> str:
    """What makes a read-back run impossible, or ""."""
    n = result.t.shape[0] if result.t.ndim == 1 else -1
    if n < 1:
        return f"t must be a non-empty series of times, got shape {result.t.shape}"
    widths = {"r": (2, 4), "h": (4,), "y": (4,), "h_est": (4,), "u": (2,), "v": (2,)}
    for name, allowed in widths.items():
        a = getattr(result, name)
        if a.ndim != 2 or a.shape[0] != n or a.shape[1] not in allowed:
            return f"{name} has shape {a.shape}, not ({n}, {' or '.join(map(str, allowed))})"
        if not np.all(np.isfinite(a)):
            return f"{name} holds NaN or infinite values"
    for name in ("solve_time", "success", "status"):
        if getattr(result, name).shape != (n,):
            return f"{name} has shape {getattr(result, name).shape}, not ({n},)"
    if not (np.all(np.isfinite(result.t)) and np.all(np.diff(result.t) > 0)):
        return "t must be finite and strictly increasing"
    if not (np.all(np.isfinite(result.solve_time)) and np.all(result.solve_time >= 0)):
        return "solve_time must be finite and non-negative"
    for name in ("dt", "wall_time"):
        value = getattr(result, name)
        if not (np.isfinite(value) and value >= 0) or (name == "dt" and value == 0):
            return f"{name} must be {'positive' if name == 'dt' else 'non-negative'} and finite, got {value}"
    if not (np.isfinite(result.u_low) and np.isfinite(result.u_high) and result.u_low < result.u_high):
        return f"u_low and u_high must be finite with u_low < u_high, got {result.u_low}, {result.u_high}"
    if not result.du_max > 0:
        return f"du_max must be positive, got {result.du_max}"
    return ""


#: Text fields added to the format later: absent from older files, read back as "".
_LATER = ("request", "plant", "estimator", "formulation")


def _load(path) -> ClosedLoopResult:
    with np.load(os.fspath(path), allow_pickle=False) as f:
        if "format" not in f or str(f["format"]) != FORMAT:
            raise ValueError(f"path: {path} is not a quadtank closed-loop result")
        kwargs = {}
        for fl in fields(ClosedLoopResult):
            if fl.name in _LATER and fl.name not in f:
                kwargs[fl.name] = ""  # written before these were recorded
                continue
            value = f[fl.name]
            if fl.name in _ARRAYS:
                kwargs[fl.name] = value
            elif fl.name in ("controller", "scenario") + _LATER:
                kwargs[fl.name] = str(value)
            elif fl.name == "seed":
                kwargs[fl.name] = int(value)
            else:
                kwargs[fl.name] = float(value)
    return ClosedLoopResult(**kwargs)
