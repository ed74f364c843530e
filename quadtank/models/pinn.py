r"""Physics-informed neural network surrogate (Sections II-D, IV-B, V-C).

A multilayer perceptron maps the scaled state and input
:math:`[x_k, u_k] \in \mathbb{R}^6` to the next state. It predicts the
*increment*: with min-max scaling :math:`s(x) = (x - x_{\min})/(x_{\max} - x_{\min})`
from the training extrema,

.. math::

    s(\hat x_{k+1}) = s(x_k) + \kappa\, \mathcal{N}\bigl(s(x_k), s(u_k); \theta\bigr),

where :math:`\kappa` is the RMS of the scaled training increments, so the
network's output is of order one. Four hidden layers of 48 SiLU units by
default (Table II).

The loss is :math:`w_d L_{data} + w_p L_{phys} + w_{ic} L_{ic}`, all three
mean squares in the scaled units divided by :math:`\kappa`:

- :math:`L_{data}`: the prediction against the next (filtered) sample;
- :math:`L_{phys}`: the residual :math:`R_k = \hat x_{k+1} - \Phi(x_k, u_k)`
  of the discrete mass balance, where :math:`\Phi` advances
  :func:`quadtank.plant.derivatives` (the one ODE definition, evaluated in
  torch) over one period. ``residual="euler"`` is the paper's
  :math:`\Phi = x_k + \Delta t\, f_{phys}(x_k, u_k)`; the default
  ``"rk4"`` is the plant's own RK4 map, whose residual vanishes on true
  trajectories (Euler's does not: it is off by :math:`O(\Delta t^2)`).
  :math:`\Phi` does not depend on :math:`\theta`, so it is evaluated once
  and one forward pass serves both terms;
- :math:`L_{ic}`: the first transition of the record (the initial
  condition). For a one-step map this is one sample among thousands; it is
  kept because the paper's loss has it.

Training is full-batch: Adam, then L-BFGS with a strong-Wolfe line search,
on the CPU, seeded. The network's passes run in float32; the residuals and
the loss sums are formed in float64. The loss is dominated by the noise
left in the data, and in float32 its sum cannot resolve the last
improvements: L-BFGS's line search then fails after a few iterations.
``precision="bfloat16"`` runs the Adam epochs under bfloat16 autocast,
which pays off on large records on CPUs with bfloat16 matrix units; L-BFGS
stays in float32, because with bfloat16 gradients its line search gives up
just as early. The trained weights are exported to float64 numpy arrays;
:class:`PINN` evaluates them in numpy and as a CasADi expression.

Scaling and collocation
    ``scaling="data"`` (the paper's, the default) scales by the training
    extrema and clips predictions to them, so the network cannot follow a
    level beyond the largest one it was trained on. ``scaling="box"``
    scales by an operating box instead (each level from 0 to ``box_margin``
    times its largest training value, inputs :data:`U_BOX`) and does not
    clip. ``collocation=N`` adds ``N`` points
    drawn uniformly over that box (seeded by ``seed``) on which only the
    physics residual is evaluated: the data term stays where there is data,
    and the mass balance constrains the network where there is none.
    :data:`COLLOCATION` is that setting, with 10 000 points, 500 Adam epochs
    (Table II: 4000) and L-BFGS stopped after 2000 iterations (Table II:
    4000). L-BFGS does the work: a longer Adam phase only moves its start.
    Over the hold-out windows of two records and two filters, the worst
    free-run VAF after 500 epochs is no lower than after 4000, and the
    training takes about 40 % of the time. The points are a margin: 5000
    held on the seed-100 EKF hold-out window after 500 Adam epochs, but
    diverged in free run after 4000.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from typing import NamedTuple

import casadi as ca
import numpy as np
from tqdm.auto import tqdm

from quadtank import plant
from quadtank.core import scales
from quadtank.core.files import atomic_write, open_regular
from quadtank.core.threads import keep_freed_memory, thread_limit
from quadtank.core.validate import as_finite_array, positive
from quadtank.data import dataset
from quadtank.models.base import Model, check_state
from quadtank.models.pinn_config import (
    COLLOCATION,
    PRECISIONS,
    RESIDUALS,
    SCALINGS,
    TRAINING_THREADS,
    U_BOX,
    PINNConfig,
    PINNScaling,
    TrainingHistory,
)

#: The PINN's settings live in :mod:`quadtank.models.pinn_config` (no torch there) and are named here too.
__all__ = ["PINNConfig", "PINNScaling", "PINN", "TrainingHistory", "train", "physics_target", "physics_residual", "save", "load",
           "RESIDUALS", "PRECISIONS", "SCALINGS", "U_BOX", "COLLOCATION", "TRAINING_THREADS"]


def _torch():
    """torch, imported on first use: a trained PINN evaluates in numpy and CasADi without it."""
    try:
        import torch
    except ImportError:
        raise ImportError("training, saving or loading a PINN needs torch: pip install torch "
                          "(the Koopman models, the NMPC and the DPID do not)") from None
    return torch

def _silu_np(x):
    return x / (1.0 + np.exp(-x))


class PINN(Model):
    """A trained PINN as a :class:`~quadtank.models.Model` on the levels.

    Parameters
    ----------
    weights, biases : list of arrays
        Layer ``i`` maps ``a -> W_i a + b_i``; SiLU between layers.
    scaling : PINNScaling
        The training extrema of the levels [cm] (scaling and clipping
        range) and of the inputs [V], and the RMS of the scaled increments.
    dt : float
        Prediction period [s].
    config : PINNConfig
        The settings it was trained with.
    history : TrainingHistory, optional
        Its training losses.
    clip : bool
        Clip predictions to ``[x_low, x_high]`` (the training range of a
        ``scaling="data"`` network); a ``"box"`` network is not clipped.
    """

    name = "pinn"
    describe_skip = ("history",)  # how long training took does not change the network

    casadi_graph = "MX"

    def __init__(self, weights, biases, scaling: PINNScaling, dt: float, config: PINNConfig = PINNConfig(),
                 history: TrainingHistory | None = None, clip: bool = True):
        self.weights = [as_finite_array(w, "weights") for w in weights]
        self.biases = [as_finite_array(b, "biases") for b in biases]
        _check_layers(self.weights, self.biases)
        if not isinstance(scaling, PINNScaling):
            raise ValueError(f"scaling must be a quadtank.models.pinn_config.PINNScaling, got {type(scaling).__name__}")
        self.scaling = scaling
        self.dt = positive(dt, "dt")
        self.config = config
        self.history = history or TrainingHistory()
        if not isinstance(clip, bool):
            raise ValueError(f"clip must be a bool, got {clip!r}")
        self.clip = clip

    @property
    def x_low(self) -> np.ndarray:
        """Lower end of the levels' training range [cm]."""
        return self.scaling.x_low

    @property
    def x_high(self) -> np.ndarray:
        """Upper end of the levels' training range [cm]."""
        return self.scaling.x_high

    @property
    def u_low(self) -> np.ndarray:
        """Lower end of the inputs' training range [V]."""
        return self.scaling.u_low

    @property
    def u_high(self) -> np.ndarray:
        """Upper end of the inputs' training range [V]."""
        return self.scaling.u_high

    @property
    def kappa(self) -> float:
        """RMS of the scaled training increments [-]."""
        return self.scaling.kappa

    def raw_step(self, z, u) -> np.ndarray:
        """Network prediction before clipping (numpy).

        Parameters
        ----------
        z : array_like, shape (..., 4)
            Levels [cm].
        u : array_like, shape (..., 2)
            Inputs [V].

        Returns
        -------
        numpy.ndarray, shape (..., 4)
            The unclipped prediction [cm].
        """
        x = check_state(z, "z", 4)
        u = check_state(u, "u", 2)
        xs = (x - self.x_low) / (self.x_high - self.x_low)
        us = (u - self.u_low) / (self.u_high - self.u_low)
        a = np.concatenate(_broadcast_pair(xs, us), axis=-1)
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            a = a @ W.T + b
            if i < len(self.weights) - 1:
                a = _silu_np(a)
        return self.x_low + (xs + self.kappa * a) * (self.x_high - self.x_low)

    def step(self, z, u):
        """The network's prediction, clipped to the training range if ``clip``."""
        x_next = self.raw_step(z, u)
        return np.clip(x_next, self.x_low, self.x_high) if self.clip else x_next

    def casadi_step(self, z, u):
        """Symbolic prediction, clipped to the training range if ``clip``."""
        xs = (z - self.x_low) / (self.x_high - self.x_low)
        us = (u - self.u_low) / (self.u_high - self.u_low)
        a = ca.vertcat(xs, us)
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            a = ca.mtimes(W, a) + b
            if i < len(self.weights) - 1:
                a = a / (1 + ca.exp(-a))
        x_next = self.x_low + (xs + self.kappa * a) * (self.x_high - self.x_low)
        return ca.fmin(ca.fmax(x_next, self.x_low), self.x_high) if self.clip else x_next

    @property
    def n_parameters(self) -> int:
        """Number of weights and biases."""
        return int(sum(w.size + b.size for w, b in zip(self.weights, self.biases)))


def _broadcast_pair(xs, us):
    shape = np.broadcast_shapes(xs.shape[:-1], us.shape[:-1])
    return [np.broadcast_to(xs, shape + (4,)), np.broadcast_to(us, shape + (2,))]


def physics_target(x, u, dt: float, params: plant.QuadTankParams = plant.MINIMUM_PHASE, residual: str = "rk4"):
    r"""The physics prediction :math:`\Phi(x_k, u_k)` of the discrete mass balance (torch or numpy).

    ``"euler"``: :math:`x + \Delta t\, f(x, u)` (the paper's formula).
    ``"rk4"``: the plant's RK4 map with the substeps and clipping of
    :func:`quadtank.plant.step_function`.

    Parameters
    ----------
    x : numpy.ndarray or torch.Tensor, shape (..., 4)
        Levels [cm].
    u : numpy.ndarray or torch.Tensor, shape (..., 2)
        Inputs [V].
    dt : float
        Period [s].
    params : QuadTankParams
        The plant.
    residual : {"rk4", "euler"}
        The discretisation.

    Returns
    -------
    numpy.ndarray or torch.Tensor
        :math:`\Phi(x, u)`.
    """
    if residual not in RESIDUALS:
        raise ValueError(f"residual must be one of {RESIDUALS}, got {residual!r}")
    positive(dt, "dt")
    if residual == "euler":
        return x + dt * plant.derivatives(x, u, params)
    return plant.rk4(x, u, dt, params)


def physics_residual(x, u, x_next, dt: float, params: plant.QuadTankParams = plant.MINIMUM_PHASE,
                     residual: str = "rk4") -> np.ndarray:
    r"""Residual :math:`R_k = x_{k+1} - \Phi(x_k, u_k)` of a trajectory (numpy).

    Parameters
    ----------
    x, x_next : array_like, shape (..., 4)
        Levels and the levels one period later [cm].
    u : array_like, shape (..., 2)
        Inputs [V].
    dt : float
        Period [s].
    params : QuadTankParams
        The plant.
    residual : {"rk4", "euler"}
        The discretisation.

    Returns
    -------
    numpy.ndarray
        :math:`R_k` [cm].
    """
    x = as_finite_array(x, "x", last=4)
    u = as_finite_array(u, "u", last=2)
    x_next = as_finite_array(x_next, "x_next", last=4)
    return x_next - physics_target(x, u, dt, params, residual)


def _network(config: PINNConfig):
    torch = _torch()
    layers, width_in = [], 6
    for _ in range(config.hidden_layers):
        layers += [torch.nn.Linear(width_in, config.width), torch.nn.SiLU()]
        width_in = config.width
    layers.append(torch.nn.Linear(width_in, 4))
    return torch.nn.Sequential(*layers)


def train(h, u, dt: float = 0.05, stride: int = 1, config: PINNConfig = PINNConfig(),
          params: plant.QuadTankParams = plant.MINIMUM_PHASE, progress: bool | None = None) -> PINN:
    """Train a PINN on a record of (filtered) levels ``h`` and inputs ``u``.

    Parameters
    ----------
    h : array_like, shape (n, 4)
        Levels at the data period [cm].
    u : array_like, shape (n, 2) or (n - 1, 2)
        Inputs [V].
    dt : float
        Data period [s]; the PINN predicts over ``stride * dt``.
    stride : int
        Data samples per prediction. The training pairs are taken on the
        coarse grid ``h[0], h[stride], ...`` with block-averaged inputs.
    config : PINNConfig
        Architecture, loss weights and schedule.
    params : QuadTankParams
        Plant parameters of the physics residual.
    progress : bool, optional
        Show a progress bar (off in tests and fast mode by default).

    Notes
    -----
    Training runs on :data:`TRAINING_THREADS` torch and BLAS threads, a
    count fixed by the package: the weights do not depend on the machine's
    cores or its load. (Another count changes them in their last bits, and
    L-BFGS turns that into a different network; two threads that wait on
    each other also stall as soon as another process takes a core.)
    The process keeps the memory a training frees
    (:func:`quadtank.core.threads.keep_freed_memory`), so that an iteration
    does not fault in its tensors' pages again: the weights are the same.
    """
    _torch()
    keep_freed_memory()  # each iteration reuses the last one's memory: faster, the same bits
    with thread_limit(TRAINING_THREADS):
        return _train(h, u, dt, stride, config, params, progress)


class _Record(NamedTuple):
    """A record on the model's grid, its scaling box and the physics targets: what a PINN trains on."""

    x_low: np.ndarray  # lower corner of the level box [cm]
    x_high: np.ndarray  # upper corner [cm]
    u_low: np.ndarray  # lower corner of the input box [V]
    u_high: np.ndarray  # upper corner [V]
    kappa: float  # RMS scaled increment over one step [-]
    period: float  # the model's period [s]
    x0: np.ndarray  # levels at the start of each step [cm]
    x1: np.ndarray  # levels at its end [cm]
    x_phys: np.ndarray  # levels of the physics points: the data's, then the collocation points [cm]
    u_phys: np.ndarray  # their inputs [V]
    phi_phys: np.ndarray  # their physics targets [cm]
    box: bool  # scaled to the operating box (not clipped) rather than to the data


def _training_record(h, u, dt, stride, config, params, torch) -> _Record:
    """The record of :func:`train` on the model's grid, its scaling box, and the physics targets (checked first)."""
    h = as_finite_array(h, "h", last=4)
    u = as_finite_array(u, "u", last=2)
    if h.ndim != 2 or u.shape[0] not in (h.shape[0], h.shape[0] - 1):
        raise ValueError(f"h and u must have shapes (n, 4) and (n or n-1, 2), got {h.shape} and {u.shape}")
    stride = dataset.check_stride(stride)
    period = positive(dt, "dt") * stride
    m = (h.shape[0] - 1) // stride
    if m < 2:
        raise ValueError("h: the record is too short to train on")
    x_grid = h[: m * stride + 1: stride]
    u_grid = dataset.block_average(u[: m * stride], stride)
    x0, uk, x1 = x_grid[:-1], u_grid, x_grid[1:]
    box = config.scaling == "box"
    if box:  # the operating box: levels from empty to box_margin times the largest in training, inputs U_BOX
        x_low, x_high = np.zeros(4), config.box_margin * np.maximum(x_grid.max(0), 1e-3)
        u_low, u_high = np.full(2, U_BOX[0]), np.full(2, U_BOX[1])
    else:
        x_low, x_high = x_grid.min(0), x_grid.max(0)
        x_high = np.where(x_high > x_low, x_high, x_low + 1e-6)
        u_low, u_high = uk.min(0), uk.max(0)
        u_high = np.where(u_high > u_low, u_high, u_low + 1e-6)
    span = x_high - x_low
    inc = (x1 - x0) / span
    kappa = float(np.sqrt(np.mean(inc ** 2))) or 1.0
    phi = physics_target(torch.as_tensor(x0), torch.as_tensor(uk), period, params, config.residual).numpy()
    if config.collocation:  # physics where there is no data: uniform over the box, seeded
        rng = np.random.default_rng(config.seed)
        xc = rng.uniform(x_low, x_high, (config.collocation, 4))
        uc = rng.uniform(u_low, u_high, (config.collocation, 2))
        phic = physics_target(torch.as_tensor(xc), torch.as_tensor(uc), period, params, config.residual).numpy()
        x_phys, u_phys, phi_phys = np.vstack([x0, xc]), np.vstack([uk, uc]), np.vstack([phi, phic])
    else:
        x_phys, u_phys, phi_phys = x0, uk, phi
    return _Record(x_low, x_high, u_low, u_high, kappa, period, x0, x1, x_phys, u_phys, phi_phys, box)


def _train(h, u, dt, stride, config, params, progress) -> PINN:
    torch = _torch()
    rec = _training_record(h, u, dt, stride, config, params, torch)
    x_low, x_high, u_low, u_high, kappa, period, x0, x1, x_phys, u_phys, phi_phys, box = rec
    span = x_high - x_low
    n_data = x0.shape[0]

    dtype = torch.float32
    to = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype)  # noqa: E731
    # the data points first, then the collocation points: one forward pass serves both terms
    inputs = to(np.hstack([(x_phys - x_low) / span, (u_phys - u_low) / (u_high - u_low)]))
    # the network runs in float32; the residuals and the loss sums in float64
    wide = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    xs0 = wide((x_phys - x_low) / span)
    y_data = wide((x1 - x_low) / span)
    y_phys = wide((phi_phys - x_low) / span)
    k = float(kappa)

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        net = _network(config).to(dtype)

    low_precision = config.precision == "bfloat16"

    def losses(low: bool = False):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=low):
            out = net(inputs)
        pred = xs0 + k * out.double()
        l_data = torch.mean(((pred[:n_data] - y_data) / k) ** 2)
        l_phys = torch.mean(((pred - y_phys) / k) ** 2)
        l_ic = torch.mean(((pred[:1] - y_data[:1]) / k) ** 2)
        total = config.w_data * l_data + config.w_phys * l_phys + config.w_ic * l_ic
        return total, l_data, l_phys, l_ic

    history = TrainingHistory()
    show = not scales.progress_disabled() if progress is None else progress

    opt = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
    start = time.perf_counter()
    for _ in tqdm(range(config.adam_epochs), desc="PINN Adam", unit="epoch", disable=not show, mininterval=1.0):
        opt.zero_grad(set_to_none=True)
        values = losses(low_precision)
        values[0].backward()
        opt.step()
        _record(history.adam, [v.detach() for v in values])
    history.adam_seconds = time.perf_counter() - start

    if config.lbfgs_iterations:
        _lbfgs(net, losses, history, config.lbfgs_iterations, show, torch)

    linears = [mod for mod in net if isinstance(mod, torch.nn.Linear)]
    weights = [mod.weight.detach().double().numpy().copy() for mod in linears]
    biases = [mod.bias.detach().double().numpy().copy() for mod in linears]
    return PINN(weights, biases, PINNScaling(x_low, x_high, u_low, u_high, kappa), period, config, history,
                clip=not box)


def _record(part: dict, values) -> None:
    """Append one evaluation's total, data, physics and initial-condition losses to a part of the history."""
    for key, v in zip(("total", "data", "phys", "ic"), values):
        part[key].append(float(v))


def _lbfgs(net, losses, history: TrainingHistory, iterations: int, show: bool, torch) -> None:
    """L-BFGS with a strong Wolfe line search after Adam: at most ``iterations`` steps, each evaluation logged."""
    lbfgs = torch.optim.LBFGS(net.parameters(), lr=1.0, max_iter=iterations, max_eval=int(iterations * 1.25),
                              history_size=50, tolerance_grad=1e-10, tolerance_change=1e-14,
                              line_search_fn="strong_wolfe")
    bar = tqdm(total=int(iterations * 1.25), desc="PINN L-BFGS", unit="eval", disable=not show, mininterval=1.0)

    def closure():
        lbfgs.zero_grad(set_to_none=True)
        values = losses()
        values[0].backward()
        _record(history.lbfgs, [v.detach() for v in values])
        bar.update(1)
        return values[0]

    start = time.perf_counter()
    lbfgs.step(closure)
    bar.close()
    history.lbfgs_seconds = time.perf_counter() - start
    history.lbfgs_iterations = int(lbfgs.state[lbfgs._params[0]].get("n_iter", 0))


def save(model: PINN, path, key: str = "") -> None:
    """Write a trained PINN to ``path`` (a torch file of tensors and plain values), atomically.

    Parameters
    ----------
    model : PINN
        The network.
    path : str or os.PathLike
        File to write.
    key : str
        The request it answers (a cache key); :func:`load` with ``key``
        refuses a file written for another one.
    """
    torch = _torch()
    payload = {
        "format": "quadtank-pinn-1",
        "weights": [torch.from_numpy(w) for w in model.weights],
        "biases": [torch.from_numpy(b) for b in model.biases],
        "x_low": torch.from_numpy(model.x_low), "x_high": torch.from_numpy(model.x_high),
        "u_low": torch.from_numpy(model.u_low), "u_high": torch.from_numpy(model.u_high),
        "kappa": model.kappa, "dt": model.dt,
        "config": asdict(model.config),
        "history": json.dumps(model.history.as_dict()),
        "clip": bool(model.clip),
        "key": str(key),
    }
    with atomic_write(path) as fh:
        torch.save(payload, fh)


def load(path, key: str | None = None) -> PINN:
    """Read a PINN written by :func:`save`, with ``torch.load(..., weights_only=True)``.

    Parameters
    ----------
    path : str or os.PathLike
        File written by :func:`save`.
    key : str, optional
        The request the file must answer: a file saved with another key (or
        none) is refused, so a file copied under another name is never taken
        for that name's network.

    Returns
    -------
    PINN
        The network.
    """
    with open_regular(path, "path") as fh:
        try:
            payload = _torch().load(fh, weights_only=True)
        except Exception as exc:  # torch's own message may suggest unsafe loading: never pass it on
            raise ValueError(f"path: {path} is not a readable quadtank PINN file ({type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != "quadtank-pinn-1":
        raise ValueError(f"path: {path} is not a quadtank PINN file")
    missing = _PINN_FIELDS - set(payload)
    extra = set(payload) - _PINN_FIELDS - {"format", "clip", "key"}
    if missing or extra:
        said = f"it lacks {sorted(missing)}" if missing else f"it holds fields no PINN file has: {sorted(extra)}"
        raise ValueError(f"path: {path} is a damaged PINN file: {said}")
    if key is not None and payload.get("key", "") != key:
        raise ValueError(f"path: {path} holds a PINN trained for another request (key {payload.get('key') or 'none'!s}, "
                         f"not {key})")
    try:
        return _from_payload(payload)
    except (TypeError, ValueError, KeyError, AttributeError, RuntimeError) as exc:
        raise ValueError(f"path: {path} is a damaged PINN file: {str(exc).splitlines()[0] if str(exc) else exc!r}") \
            from None


def _check_layers(weights: list, biases: list) -> None:
    """Refuse layers that do not chain from 6 inputs (levels and voltages) to 4 outputs, naming the first."""
    if not weights or len(weights) != len(biases):
        raise ValueError(f"weights and biases must be as many layers, got {len(weights)} and {len(biases)}")
    width = 6
    for i, (w, b) in enumerate(zip(weights, biases)):
        if w.ndim != 2 or w.shape[1] != width or b.shape != (w.shape[0],):
            raise ValueError(f"weights: layer {i} has shape {w.shape} with bias {b.shape}, "
                             f"not (m, {width}) with (m,)")
        width = w.shape[0]
    if width != 4:
        raise ValueError(f"weights: the last layer gives {width} outputs, not the 4 levels")


_PINN_FIELDS = frozenset({"weights", "biases", "x_low", "x_high", "u_low", "u_high", "kappa", "dt", "config", "history"})


def _from_payload(payload: dict) -> PINN:
    """The network a checked file's payload holds (its shapes and values are checked by PINN itself)."""
    history = TrainingHistory(**json.loads(payload["history"]))
    n = lambda t: t.numpy()  # noqa: E731
    scaling = PINNScaling(n(payload["x_low"]), n(payload["x_high"]), n(payload["u_low"]), n(payload["u_high"]),
                          payload["kappa"])
    return PINN([n(w) for w in payload["weights"]], [n(b) for b in payload["biases"]], scaling, payload["dt"],
                PINNConfig(**payload["config"]), history, clip=bool(payload.get("clip", True)))

