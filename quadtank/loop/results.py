r"""Results of a closed-loop run: the logged series, Table V's metrics, and save/load.

:class:`ClosedLoopResult` holds every logged series of one run;
:func:`performance` computes Table V's metrics from it,
:func:`constraint_violation` checks the limits it promised, and :func:`save`
and :func:`load` write and read it as ``.npz`` (atomically, no pickles). The
NMPC's own stage cost of a run is :func:`quadtank.nmpc.objective`.
"""

from __future__ import annotations

import hashlib
import zipfile
from dataclasses import dataclass, fields

import numpy as np

from quadtank.core.files import atomic_write, open_regular
from quadtank.core.validate import ESTIMATE_SLACK, LEVEL_MAX, VOLTAGE_MAX, non_negative, positive
from quadtank.data import metrics as _metrics

__all__ = ["ClosedLoopResult", "performance", "steady_offset", "constraint_violation", "input_variation",
           "save", "load", "FORMAT"]

#: Format tag of a saved run: version 2 carries a digest of its fields.
FORMAT = "quadtank-closed-loop-2"
#: The first version's tag, read without a digest (its fields are checked all the same).
_FORMAT_1 = "quadtank-closed-loop-1"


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


def save(result: ClosedLoopResult, path, follow: bool = True) -> None:
    """Write a run to ``path`` (``.npz``) atomically: a partial file never replaces a good one.

    Parameters
    ----------
    result : ClosedLoopResult
        The run.
    path : str or os.PathLike
        File to write.
    follow : bool
        Follow a symbolic link at ``path``, or replace the link (a batch's own folder).
    """
    payload = {f.name: getattr(result, f.name) for f in fields(result)}
    payload["status"] = np.asarray(result.status, dtype=str)
    payload["format"] = np.array(FORMAT)
    payload = {k: np.asarray(v) for k, v in payload.items()}
    payload["digest"] = np.array(_digest(payload))
    with atomic_write(path, follow=follow) as fh:
        np.savez(fh, **payload)


def _digest(payload: dict) -> str:
    """SHA-256 of every stored field but the digest: its name, type, shape and bytes."""
    h = hashlib.sha256()
    for name in sorted(k for k in payload if k != "digest"):
        a = np.ascontiguousarray(payload[name])
        h.update(f"{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def load(path) -> ClosedLoopResult:
    """Read a run written by :func:`save` (no pickles: ``allow_pickle=False``), checked for what it means.

    Every field is checked: its type, shape and finiteness, and its physical
    range (levels and set-points in ``[0, LEVEL_MAX]`` cm, estimates down to
    ``-ESTIMATE_SLACK``, bounds in ``[0, VOLTAGE_MAX]`` V and the inputs
    inside them), that ``t`` is spaced ``dt``, that the seed is a
    non-negative integer and ``success`` booleans, and the format tag. Only a
    regular file is opened.

    Parameters
    ----------
    path : str or os.PathLike
        File written by :func:`save`.

    Returns
    -------
    ClosedLoopResult
        The run.

    Raises
    ------
    ValueError
        Naming the file and the first field that is wrong.
    """
    try:
        with open_regular(path, "path") as fh:
            result = _load(fh)
    except _Refused as exc:
        raise ValueError(f"path: {path} is not a quadtank closed-loop result: {exc}") from None
    except (OSError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise ValueError(f"path: {path} is not a readable quadtank closed-loop result "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
    problem = _inconsistency(result)
    if problem:
        raise ValueError(f"path: {path} is a damaged quadtank closed-loop result: {problem}")
    return result


#: Slack of the recorded inputs on the run's bounds [V].
_INPUT_SLACK = 1e-6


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
    return _time_problem(result) or _scalar_problem(result) or _range_problem(result)


def _time_problem(result: ClosedLoopResult) -> str:
    """What is wrong with the clock of a run (``t``, ``dt``, ``solve_time``, ``wall_time``), or ""."""
    if not (np.isfinite(result.dt) and result.dt > 0):
        return f"dt must be positive and finite, got {result.dt}"
    if not (np.all(np.isfinite(result.t)) and result.t[0] >= 0 and np.all(np.diff(result.t) > 0)):
        return "t must be finite, non-negative and strictly increasing"
    if result.t.shape[0] > 1 and not np.allclose(np.diff(result.t), result.dt, rtol=1e-6, atol=0.0):
        return f"t is not spaced dt = {result.dt:g} s (its steps span {np.diff(result.t).min():g}" \
               f" to {np.diff(result.t).max():g} s)"
    if not (np.all(np.isfinite(result.solve_time)) and np.all(result.solve_time >= 0)):
        return "solve_time must be finite and non-negative"
    if not (np.isfinite(result.wall_time) and result.wall_time >= 0):
        return f"wall_time must be non-negative and finite, got {result.wall_time}"
    return ""


def _scalar_problem(result: ClosedLoopResult) -> str:
    """What is wrong with the bounds and the seed of a run, or ""."""
    if not (np.isfinite(result.u_low) and np.isfinite(result.u_high) and 0 <= result.u_low < result.u_high
            <= VOLTAGE_MAX):
        return (f"u_low and u_high must satisfy 0 <= u_low < u_high <= {VOLTAGE_MAX:g} V, "
                f"got {result.u_low}, {result.u_high}")
    if not result.du_max > 0:
        return f"du_max must be positive, got {result.du_max}"
    if result.seed < 0:
        return f"seed must be a non-negative integer, got {result.seed}"
    return ""


def _range_problem(result: ClosedLoopResult) -> str:
    """Which logged series leaves its physical range, or ""."""
    lows = {"r": 0.0, "h": 0.0, "y": 0.0, "h_est": -ESTIMATE_SLACK}
    for name, low in lows.items():
        a = getattr(result, name)
        if a.min() < low or a.max() > LEVEL_MAX:
            return f"{name} must be levels in [{low:g}, {LEVEL_MAX:g}] cm, got {a.min():.4g} to {a.max():.4g} cm"
    for name in ("u", "v"):
        a = getattr(result, name)
        if a.min() < result.u_low - _INPUT_SLACK or a.max() > result.u_high + _INPUT_SLACK:
            return (f"{name} must stay within the run's bounds [{result.u_low:g}, {result.u_high:g}] V, "
                    f"got {a.min():.4g} to {a.max():.4g} V")
    return ""


#: Text fields added to the format later: absent from older files, read back as "".
_LATER = ("request", "plant", "estimator", "formulation")
_TEXTS = ("controller", "scenario") + _LATER
#: The logged series of real numbers (everything in :data:`_ARRAYS` but ``success`` and ``status``).
_REALS = ("t", "r", "h", "y", "h_est", "u", "v", "solve_time")


class _Refused(Exception):
    """A field of a saved run that has the wrong type or shape (the message names it)."""


def _load(fh) -> ClosedLoopResult:
    try:
        archive = np.load(fh, allow_pickle=False)
    except ValueError:  # numpy's words would advise unpickling: never pass them on
        raise _Refused("it is not a NumPy archive") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise _Refused("it is one array, not an archive of a run")
    try:
        return _fields(archive)
    except ValueError:  # a member that holds Python objects
        raise _Refused("a field holds Python objects, which are never unpickled") from None


def _fields(archive) -> ClosedLoopResult:
    """The run an opened archive holds, every field checked for its type and shape (each member read once)."""
    with archive as f:
        stored = {name: f[name] for name in f.files}
    if "format" not in stored:
        raise _Refused("it has no format tag")
    tag = stored["format"]
    if tag.dtype.kind != "U" or tag.shape != () or str(tag) not in (FORMAT, _FORMAT_1):
        raise _Refused(f"format must be {FORMAT!r}")
    current = str(tag) == FORMAT
    known = {fl.name for fl in fields(ClosedLoopResult)} | {"format"} | ({"digest"} if current else set())
    extra = sorted(set(stored) - known)
    if extra:
        raise _Refused(f"it holds fields no run has: {', '.join(extra)}")
    if current:
        _check_digest(stored)
    kwargs = {}
    for fl in fields(ClosedLoopResult):
        if fl.name in _LATER and fl.name not in stored:
            kwargs[fl.name] = ""  # written before these were recorded
            continue
        kwargs[fl.name] = _field(fl.name, stored[fl.name])
    return ClosedLoopResult(**kwargs)


def _check_digest(stored: dict) -> None:
    """Refuse an archive whose fields are not those its digest was made of (a field changed, added or lost)."""
    if "digest" not in stored:
        raise _Refused("it has no digest")
    digest = stored["digest"]
    if digest.dtype.kind != "U" or digest.shape != ():
        raise _Refused("its digest is not a text")
    if str(digest) != _digest(stored):
        raise _Refused("its fields do not match its digest (the file was changed after it was written)")


def _field(name: str, value: np.ndarray):
    """One stored field as the run holds it, or :class:`_Refused` naming it (wrong type or shape)."""
    kind = value.dtype.kind
    if name in _REALS:
        if kind not in "fiu":
            raise _Refused(f"{name} must hold real numbers, got type {value.dtype}")
        return value.astype(float)
    if name == "success":
        if kind != "b" or value.ndim != 1:
            raise _Refused(f"success must be a series of booleans, got type {value.dtype} shape {value.shape}")
        return value
    if name == "status":
        if kind != "U" or value.ndim != 1:
            raise _Refused(f"status must be a series of texts, got type {value.dtype} shape {value.shape}")
        return value
    if value.shape != ():
        raise _Refused(f"{name} must be one value, got shape {value.shape}")
    if name in _TEXTS:
        if kind != "U":
            raise _Refused(f"{name} must be a text, got type {value.dtype}")
        return str(value)
    if name == "seed":
        if kind not in "iu":
            raise _Refused(f"seed must be an integer, got type {value.dtype}")
        return int(value)
    if kind not in "fiu":
        raise _Refused(f"{name} must be a real number, got type {value.dtype}")
    return float(value)
