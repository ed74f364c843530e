r"""Scoring a model's predictions at three depths (Section V-E, Table III).

All functions work on a record resampled to the model's period (see
:func:`resample`): estimates ``h_est`` (what a controller would know),
inputs ``u`` held over each step, and the true levels ``h_true`` the
predictions are scored against.

- :func:`one_step`: from every estimate, one step ahead;
- :func:`k_step`: from every estimate, ``k`` steps ahead (``k = 25`` at
  0.2 s is the NMPC horizon of 5 s);
- :func:`free_run`: from the first estimate, through the whole record.

:func:`score` turns predictions into per-tank RMSE, MAE, NRMSE and VAF. A
prediction that diverges (non-finite, or beyond :data:`DIVERGED` cm) is
reported as diverged rather than raising.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadtank.core.validate import as_finite_array, nearest_index, positive_int
from quadtank.data import dataset, metrics
from quadtank.models.base import Model

__all__ = ["resample", "Grid", "on_grid", "holdout", "one_step", "k_step", "free_run", "score", "depth_curve",
           "depth_curves", "horizon_errors", "range_errors", "worst_vaf", "DIVERGED", "TANKS", "DEPTH_STEPS"]

#: Level beyond which a prediction counts as diverged [cm].
DIVERGED = 1e3
TANKS = ("h1", "h2", "h3", "h4")


def resample(h_est, u, h_true, stride: int):
    """Every ``stride``-th sample of the levels and the block means of the inputs.

    Parameters
    ----------
    h_est : array_like, shape (n, 4)
        Level estimates at the data period [cm].
    u : array_like, shape (n or n - 1, 2)
        Inputs [V].
    h_true : array_like, shape (n, 4)
        True levels [cm].
    stride : int
        Data samples per model step.

    Returns
    -------
    h_est, u_bar, h_true : numpy.ndarray
        ``(h_est[::stride], u_bar, h_true[::stride])`` trimmed to whole
        blocks, with ``u_bar[k]`` the mean input over step ``k``.
    """
    h_est = as_finite_array(h_est, "h_est", last=4)
    h_true = as_finite_array(h_true, "h_true", last=4)
    u = as_finite_array(u, "u", last=2)
    if h_est.shape != h_true.shape or h_est.ndim != 2:
        raise ValueError(f"h_true must have the shape of h_est {h_est.shape}, got {h_true.shape}")
    m = min((h_est.shape[0] - 1) // stride, u.shape[0] // stride)
    if m < 1:
        raise ValueError("stride: the record holds no whole step")
    return h_est[: m * stride + 1: stride], dataset.block_average(u[: m * stride], stride), h_true[: m * stride + 1: stride]


@dataclass(frozen=True)
class Grid:
    """A record on a model's period: estimates, held inputs and true levels every ``stride`` samples."""

    t: np.ndarray  # sample times [s], shape (n,)
    h_est: np.ndarray  # level estimates [cm], shape (n, 4)
    u: np.ndarray  # inputs held over each step [V], shape (n - 1, 2)
    h_true: np.ndarray  # true levels [cm], shape (n, 4)

    def index(self, time_s: float) -> int:
        """Index of the grid sample nearest to ``time_s``.

        Parameters
        ----------
        time_s : float
            Time [s].

        Returns
        -------
        int
            The index.
        """
        return nearest_index(self.t, time_s)


def on_grid(data: dataset.IdentificationData, h_est, stride: int) -> Grid:
    """A record resampled to the model period ``stride * data.dt`` (:func:`resample`).

    Parameters
    ----------
    data : IdentificationData
        The record.
    h_est : array_like, shape (n, 4)
        Level estimates at the data period [cm].
    stride : int
        Data samples per model step.

    Returns
    -------
    Grid
        The resampled record.
    """
    stride = dataset.check_stride(stride)
    he, u, ht = resample(h_est, data.v, data.h_true, stride)
    return Grid(data.t[: he.shape[0] * stride: stride], he, u, ht)


def holdout(model: Model, grid: Grid, start: float) -> tuple[np.ndarray, dict]:
    """The hold-out score: a free run from the estimate at ``start`` to the end of the grid.

    This is the one out-of-sample scorer of the package: the identification
    experiment, the Optuna studies and the assignment checks all call it.

    Parameters
    ----------
    model : Model
        The model, at the grid's period.
    grid : Grid
        The record on the model's period (:func:`on_grid`).
    start : float
        First scored time [s]; the run starts from the estimate there.

    Returns
    -------
    prediction : numpy.ndarray, shape (m, 4)
        The free run, aligned with ``grid.h_true[grid.index(start):]``.
    scores : dict
        Per-tank :func:`score` against the true levels.
    """
    i0 = grid.index(start)
    run = free_run(model, grid.h_est[i0], grid.u[i0:])
    return run, score(grid.h_true[i0:], run)


def k_step(model: Model, h_est, u, k: int) -> np.ndarray:
    """Predictions of sample ``j + k`` from the estimate at ``j``, for every ``j``.

    Parameters
    ----------
    model : Model
        The model, at the grid's period.
    h_est : array_like, shape (n, 4)
        Level estimates on the model's grid [cm].
    u : array_like, shape (n - 1, 2)
        Inputs held over each step [V].
    k : int
        Prediction depth [steps].

    Returns
    -------
    numpy.ndarray, shape (n - k, 4)
        Predictions aligned with ``h_true[k:]``. A start whose state is
        non-finite after any step is NaN (and :func:`score` reports it as
        diverged); a state beyond 1e12 in magnitude is clipped there.
    """
    return _predictions(model, h_est, u, (k,), "k")[positive_int(k, "k")]


def _predictions(model: Model, h_est, u, depths, name: str) -> dict:
    """``{k: predictions aligned with h_true[k:]}`` for every depth, each start run forward once.

    A start whose state is non-finite after any step is lost: it steps on
    from zero only to keep the batch going, and its predictions are NaN.
    Arguments are checked first; ``name`` is the depth argument's name in
    the messages.
    """
    h_est = as_finite_array(h_est, "h_est", last=4)
    u = as_finite_array(u, "u", last=2)
    ks = sorted({positive_int(k, name) for k in depths})
    if not ks:
        raise ValueError(f"{name}: give at least one depth")
    n_all = h_est.shape[0]
    if n_all - ks[-1] < 1 or u.shape[0] < n_all - 1:
        raise ValueError(f"{name}: the record of {n_all} samples is too short for {ks[-1]} steps")
    z = model.lift(h_est[: n_all - ks[0]])
    lost = np.zeros(z.shape[0], dtype=bool)
    out, done = {}, 0
    with np.errstate(all="ignore"):
        for k in ks:
            n = n_all - k  # the starts that have a true level k steps on
            z, lost = z[:n], lost[:n]
            for i in range(done, k):
                z = model.step(np.where(lost[:, None], 0.0, z), u[i: i + n])
                lost = lost | ~np.all(np.isfinite(z), axis=-1)
                z = np.clip(np.where(lost[:, None], 0.0, z), -1e12, 1e12)
            done = k
            out[k] = np.where(lost[:, None], np.nan, model.output(z))
    return out


def one_step(model: Model, h_est, u) -> np.ndarray:
    """One-step-ahead predictions, aligned with ``h_true[1:]``.

    Parameters
    ----------
    model : Model
        The model.
    h_est : array_like, shape (n, 4)
        Level estimates on the model's grid [cm].
    u : array_like, shape (n - 1, 2)
        Inputs held over each step [V].

    Returns
    -------
    numpy.ndarray, shape (n - 1, 4)
        The predictions.
    """
    return k_step(model, h_est, u, 1)


def free_run(model: Model, h0, u) -> np.ndarray:
    """Free-run simulation from ``h0``, aligned with ``h_true``: :meth:`quadtank.models.Model.free_run`.

    Steps after the prediction leaves the finite range are NaN.

    Parameters
    ----------
    model : Model
        The model.
    h0 : array_like, shape (4,)
        Initial levels [cm].
    u : array_like, shape (N, 2)
        Inputs held over each step [V].

    Returns
    -------
    numpy.ndarray, shape (N + 1, 4)
        The run.
    """
    return model.free_run(h0, u)


def score(h_true, pred) -> dict:
    """Per-tank ``{"rmse", "mae", "nrmse", "vaf", "diverged"}`` of a prediction.

    A prediction with non-finite values or levels beyond :data:`DIVERGED`
    is scored as diverged: errors ``inf``, VAF ``-inf``.

    Parameters
    ----------
    h_true : array_like, shape (n, 4)
        True levels [cm].
    pred : array_like, shape (n, 4)
        Predicted levels [cm].

    Returns
    -------
    dict
        ``{tank: {"rmse", "mae", "nrmse", "vaf", "diverged"}}``.

    Examples
    --------
    >>> y = np.column_stack([np.arange(5.0)] * 4)
    >>> round(score(y, y + 0.1)["h1"]["rmse"], 9)
    0.1
    """
    h_true = as_finite_array(h_true, "h_true", last=4)
    pred = np.asarray(pred, dtype=float)
    if pred.shape != h_true.shape:
        raise ValueError(f"pred must have the shape of h_true {h_true.shape}, got {pred.shape}")
    out = {}
    for i, tank in enumerate(TANKS):
        p = pred[:, i]
        if not np.all(np.isfinite(p)) or np.max(np.abs(p)) > DIVERGED:
            out[tank] = {"rmse": float("inf"), "mae": float("inf"), "nrmse": float("inf"),
                         "vaf": float("-inf"), "diverged": True}
            continue
        y = h_true[:, i]
        out[tank] = {"rmse": float(metrics.rmse(y, p)), "mae": float(metrics.mae(y, p)),
                     "nrmse": float(metrics.nrmse(y, p)), "vaf": float(metrics.vaf(y, p)), "diverged": False}
    return out


#: Prediction depths of the error-against-depth curve [steps].
DEPTH_STEPS = (1, 2, 5, 10, 25, 50, 100, 250, 500)


def depth_curve(model: Model, h_est, u, h_true, steps=DEPTH_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """Mean RMSE over the tanks of ``k``-step predictions, for each ``k`` in ``steps``.

    Diverged depths are ``inf``. Each start is run forward once, to the
    deepest ``k``, and scored on the way: the predictions are those of
    :func:`k_step` at every depth (to rounding; a test checks it), in about
    half the steps of calling it once per depth.

    Parameters
    ----------
    model : Model
        The model.
    h_est : array_like, shape (n, 4)
        Level estimates on the model's grid [cm].
    u : array_like, shape (n - 1, 2)
        Inputs held over each step [V].
    h_true : array_like, shape (n, 4)
        True levels [cm].
    steps : sequence of int
        Depths [steps], each at least 1.

    Returns
    -------
    steps, rmse : numpy.ndarray
        The depths and the mean RMSE at each [cm].
    """
    steps = list(steps)
    h_true = as_finite_array(h_true, "h_true", last=4)
    if h_true.shape[0] != np.shape(h_est)[0]:
        raise ValueError(f"h_true must have {np.shape(h_est)[0]} rows like h_est, got {h_true.shape[0]}")
    preds = _predictions(model, h_est, u, steps, "steps")
    rmse = {k: float(np.mean([v["rmse"] for v in score(h_true[k:], p).values()])) for k, p in preds.items()}
    return np.asarray(steps, dtype=int), np.asarray([rmse[k] for k in steps])


def depth_curves(data: dataset.IdentificationData, h_est, start: float, models: dict, stride: int) -> dict:
    """:func:`depth_curve` of every model, from ``start`` to the end of the record.

    Parameters
    ----------
    data : IdentificationData
        The record.
    h_est : array_like, shape (n, 4)
        Level estimates on the record's grid [cm].
    start : float
        First scored time [s] (an identification run's ``score_start``).
    models : dict
        Models by name.
    stride : int
        Data samples per model step.

    Returns
    -------
    dict
        ``{name: (steps, mean RMSE)}``; depths that do not fit in the window are left out.
    """
    grid = on_grid(data, h_est, stride)
    i0 = grid.index(start)
    steps = tuple(k for k in DEPTH_STEPS if k < grid.h_est.shape[0] - i0 - 1)
    return {name: depth_curve(m, grid.h_est[i0:], grid.u[i0:], grid.h_true[i0:], steps)
            for name, m in models.items()}


def horizon_errors(models: dict, data: dataset.IdentificationData, h_est, stride: int, horizon: int) -> dict:
    """Each model's error over one prediction horizon on the hold-out window (after ``data.split``).

    Parameters
    ----------
    models : dict
        Models by name.
    data : IdentificationData
        The record.
    h_est : array_like, shape (n, 4)
        Level estimates [cm].
    stride : int
        Data samples per model step.
    horizon : int
        Depth [steps].

    Returns
    -------
    dict
        ``{name: mean over h1 and h2 of the horizon-deep RMSE}`` [cm].
    """
    grid = on_grid(data, h_est, stride)
    i0 = grid.index(data.split)
    out = {}
    for name, model in models.items():
        pred = k_step(model, grid.h_est[i0:], grid.u[i0:], horizon)
        sc = score(grid.h_true[i0 + horizon:], pred)
        out[name] = float(np.mean([sc[t]["rmse"] for t in ("h1", "h2")]))
    return out


def range_errors(h_true, pred, top) -> dict:
    """Prediction error split by whether the true level is within the training range or above it.

    Parameters
    ----------
    h_true, pred : array_like, shape (n, 4)
        True and predicted levels [cm].
    top : array_like, shape (4,)
        Largest level of each tank in the training data [cm].

    Returns
    -------
    dict
        ``in`` and ``beyond`` (RMSE [cm] over the (sample, tank) pairs whose
        true level is within, or above, ``top``; ``beyond`` is NaN when no
        level is above), ``share`` (the share beyond [%]) and ``tank`` (the
        index of the tank whose scored levels rise furthest above its top).
    """
    truth, pred, top = np.asarray(h_true, float), np.asarray(pred, float), np.asarray(top, float)
    beyond = truth > top
    err = (pred - truth) ** 2
    return {"in": float(np.sqrt(np.mean(err[~beyond]))),
            "beyond": float(np.sqrt(np.mean(err[beyond]))) if beyond.any() else float("nan"),
            "share": float(100.0 * beyond.mean()), "tank": int(np.argmax(truth.max(0) - top))}


def worst_vaf(res: dict, name: str) -> float:
    """Worst-tank headline VAF of a model in an identification result [%].

    Parameters
    ----------
    res : dict
        :func:`quadtank.sysid.identification.evaluate`'s result.
    name : str
        Model name.

    Returns
    -------
    float
        The smallest VAF over the tanks.
    """
    return min(s["vaf"] for s in res["headline"][name].values())
