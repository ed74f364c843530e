r"""Small systems for the theory chapter (Section II): each shows one idea in isolation.

- :func:`slow_manifold` and :func:`edmd`: a nonlinear map with a known
  finite Koopman-invariant subspace, and EDMD recovering its eigenvalues
  and eigenfunctions;
- :func:`control_affine_toy`: a system whose input multiplies the state,
  where a linear lifting with input (EDMDc) cannot be exact and a bilinear
  one is; the chapter fits it with :func:`quadtank.koopman.fit_linear` and
  :func:`quadtank.koopman.fit_bilinear` on the dictionary :data:`STATE_ONLY`,
  the same code as the quadruple tank's;
- :func:`one_tank_pinn`: a physics-informed network :math:`h_\theta(t)`
  for the draining of one tank, trained with and without the ODE residual.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadtank import koopman, plant
from quadtank.core.threads import thread_limit
from quadtank.core.validate import as_finite_array, non_negative, non_negative_int, positive
from quadtank.data import signals
from quadtank.models import pinn

__all__ = ["slow_manifold", "slow_manifold_lift", "slow_manifold_koopman", "edmd", "control_affine_toy",
           "STATE_ONLY", "one_tank_pinn", "OneTank", "OneTankResult"]

#: The lifting :math:`z = x` of a scalar state: one observable, the state itself.
STATE_ONLY = koopman.Dictionary([koopman.Elementwise("x", lambda x, lib: x)], n_x=1)


# ----- EDMD on a map with a known Koopman subspace ----------------------------------------
def slow_manifold(x, mu: float = 0.9, lam: float = 0.5, c: float = 1.0) -> np.ndarray:
    r"""The map :math:`x_1^+ = \mu x_1`, :math:`x_2^+ = \lambda x_2 + c(\mu^2 - \lambda) x_1^2`.

    :math:`\psi = (x_1, x_2, x_1^2)` spans a Koopman-invariant subspace:
    :math:`\psi(x^+) = K \psi(x)` exactly (:func:`slow_manifold_koopman`).

    Parameters
    ----------
    x : array_like, shape (..., 2)
        States.
    mu, lam : float
        The map's eigenvalues.
    c : float
        The slow manifold's curvature: :math:`\varphi = x_2 - c x_1^2` is the
        eigenfunction of :math:`\lambda` (1: the theory chapter's map).

    Returns
    -------
    numpy.ndarray, shape (..., 2)
        The next states.
    """
    x = np.asarray(x, dtype=float)
    return np.stack([mu * x[..., 0], lam * x[..., 1] + c * (mu ** 2 - lam) * x[..., 0] ** 2], axis=-1)


def slow_manifold_lift(x) -> np.ndarray:
    """The observables ``(x1, x2, x1^2)`` of states ``x``, on which :func:`slow_manifold` acts linearly.

    Parameters
    ----------
    x : array_like, shape (n, 2)
        States.

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        ``[x1, x2, x1^2]`` per row.

    Examples
    --------
    >>> slow_manifold_lift([[2.0, 3.0]]).tolist()
    [[2.0, 3.0, 4.0]]
    """
    x = as_finite_array(x, "x", last=2).reshape(-1, 2)
    return np.column_stack([x[:, 0], x[:, 1], x[:, 0] ** 2])


def slow_manifold_koopman(mu: float = 0.9, lam: float = 0.5, c: float = 1.0) -> np.ndarray:
    """The exact Koopman matrix of :func:`slow_manifold` on ``(x1, x2, x1^2)``; eigenvalues mu, lam, mu^2.

    Parameters
    ----------
    mu, lam : float
        The map's eigenvalues.
    c : float
        The slow manifold's curvature (:func:`slow_manifold`).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        The matrix.
    """
    return np.array([[mu, 0.0, 0.0], [0.0, lam, c * (mu ** 2 - lam)], [0.0, 0.0, mu ** 2]])


def edmd(psi_x, psi_y, alpha: float = 0.0) -> np.ndarray:
    r"""EDMD: the matrix :math:`K` with :math:`\psi(y) \approx K \psi(x)`, by (ridge) least squares.

    ``psi_x`` and ``psi_y`` are ``(n, p)`` lifted snapshot pairs. Returns
    ``K`` of shape ``(p, p)``; its eigenvalues approximate Koopman
    eigenvalues, and a left eigenvector ``w`` gives the eigenfunction
    :math:`\varphi(x) = w^\top \psi(x)`.

    Parameters
    ----------
    psi_x, psi_y : array_like, shape (n, p)
        Lifted snapshots and their successors.
    alpha : float
        Ridge penalty.

    Returns
    -------
    numpy.ndarray, shape (p, p)
        :math:`K`.

    Examples
    --------
    >>> x = np.random.default_rng(0).uniform(-1, 1, (100, 2))
    >>> lift = lambda x: np.column_stack([x[:, 0], x[:, 1], x[:, 0] ** 2])
    >>> K = edmd(lift(x), lift(slow_manifold(x)))
    >>> bool(np.allclose(K, slow_manifold_koopman()))
    True
    """
    W, _ = koopman.ridge(psi_x, psi_y, alpha)
    return W.T


# ----- linear versus bilinear lifting -----------------------------------------------------
def control_affine_toy(n: int = 400, seed: int = 0, a: float = 0.7, b: float = 0.4, c: float = 0.1):
    r"""Data of :math:`x_{k+1} = a x_k + b\, u_k x_k + c\, u_k`, :math:`u_k \sim U(0, 1)`.

    The input gain depends on the state, as a pump's effect on a level
    depends on the level through the outflow. Returns ``(x, u)`` with
    shapes ``(n + 1,)`` and ``(n,)``.

    Parameters
    ----------
    n : int
        Samples of the input.
    seed : int
        Seed of the input draws.
    a, b, c : float
        The system's coefficients.

    Returns
    -------
    x : numpy.ndarray, shape (n + 1,)
        States.
    u : numpy.ndarray, shape (n,)
        Inputs.
    """
    rng = signals.make_rng(seed)
    u = rng.uniform(0.0, 1.0, n)
    x = np.empty(n + 1)
    x[0] = 1.0
    for k in range(n):
        x[k + 1] = a * x[k] + b * u[k] * x[k] + c * u[k]
    return x, u


# ----- a PINN on one tank ------------------------------------------------------------------
@dataclass
class OneTankResult:
    """A trained one-tank PINN and what it predicts."""

    t: np.ndarray  # evaluation times [s]
    h_true: np.ndarray  # exact draining curve [cm]
    h_pred: np.ndarray  # network prediction [cm]
    t_data: np.ndarray  # times of the (noisy) training points [s]
    h_data: np.ndarray  # the training points [cm]
    residual_rms: float  # RMS of the ODE residual over [0, t_end], in units of h0 / t_end [-]
    w_phys: float  # physics weight used [-]


@dataclass(frozen=True)
class OneTank:
    """The one-tank experiment: tank 1 alone drains from ``h0`` fed by pump 1, observed on ``[0, t_data_end]``."""

    h0: float = 12.4  # initial level [cm]
    v: float = 3.0  # pump voltage [V]
    t_end: float = 300.0  # end of the simulated draining [s]
    t_data_end: float = 60.0  # end of the training data [s]
    n_data: int = 12  # training points [-]
    noise: float = 0.05  # their noise standard deviation [cm]
    params: plant.QuadTankParams = plant.MINIMUM_PHASE  # the plant

    def __post_init__(self):
        positive(self.h0, "h0")
        positive(self.t_end, "t_end")
        non_negative(self.v, "v")
        non_negative(self.noise, "noise")
        if not 0 < self.t_data_end <= self.t_end:
            raise ValueError(f"t_data_end must be in (0, t_end], got {self.t_data_end!r}")
        if isinstance(self.n_data, bool) or not isinstance(self.n_data, int) or self.n_data < 2:
            raise ValueError(f"n_data must be a whole number of at least 2 points, got {self.n_data!r}")
        if not isinstance(self.params, plant.QuadTankParams):
            raise ValueError(f"params must be a quadtank.plant.QuadTankParams, got {type(self.params).__name__}")


def one_tank_pinn(w_phys: float = 1.0, tank: OneTank = OneTank(), epochs: int = 4000, seed: int = 0) -> OneTankResult:
    r"""A continuous-time PINN for tank 1 alone, fed by pump 1 at ``v`` volts.

    The ODE, the first row of :func:`quadtank.plant.derivatives` with pump 2
    off and the other tanks empty, is
    :math:`\dot h = (\gamma_1 k_1 v - a_1\sqrt{2 g h}) / A_1`: from
    :math:`h_0` = 12.4 cm the level settles towards
    :math:`(\gamma_1 k_1 v / a_1)^2 / 2g` over a few minutes. The network
    :math:`h_\theta(t)` (1 -> 20 -> 20 -> 1, tanh) is fitted to ``n_data``
    noisy levels on :math:`[0, t_{data}]` only (``tank``'s). The physics term is the mean
    squared ODE residual :math:`\dot h_\theta - f(h_\theta)` on 100 collocation
    times over the whole :math:`[0, t_{end}]`, with :math:`\dot h_\theta` from
    automatic differentiation. Time and level are scaled by ``t_end`` and
    ``h0``. With ``w_phys = 0`` it is a plain regression and cannot
    extrapolate past the data; with the residual it can.

    Parameters
    ----------
    w_phys : float
        Weight of the ODE residual.
    tank : OneTank
        The experiment: initial level, pump voltage, horizon, data and plant.
    epochs : int
        Adam iterations.
    seed : int
        Seed of the noise and the weights.

    Returns
    -------
    OneTankResult
        The prediction, the data and the residual.
    """
    import torch

    if not isinstance(tank, OneTank):
        raise ValueError(f"tank must be a quadtank.studies.toys.OneTank, got {type(tank).__name__}")
    non_negative_int(epochs, "epochs")
    non_negative_int(seed, "seed")
    h0, v, t_end, params = tank.h0, tank.v, tank.t_end, tank.params
    t_data_end, n_data, noise = tank.t_data_end, tank.n_data, tank.noise
    if w_phys < 0 or not np.isfinite(w_phys):
        raise ValueError(f"w_phys must be non-negative and finite, got {w_phys!r}")
    # Tank 1 alone is the plant with pump 2 off and tanks 2-4 empty: nothing flows into it from
    # tank 3, so its ODE is the first row of plant.derivatives (the one definition of the ODE).
    t = np.linspace(0.0, t_end, 301)
    u = np.tile([v, 0.0], (t.size - 1, 1))
    h_true = plant.simulate([h0, 0.0, 0.0, 0.0], u, dt=float(t[1] - t[0]), params=params)[:, 0]
    rng = signals.make_rng(seed)
    idx = np.round(np.linspace(0, np.searchsorted(t, t_data_end), n_data)).astype(int)
    t_data = t[idx]
    h_data = h_true[idx] + rng.normal(0.0, noise, n_data)
    # on the PINNs' fixed thread count: a second thread only waits on tensors this small, and it stalls the
    # training whenever another process holds the other core
    with torch.random.fork_rng(), thread_limit(pinn.TRAINING_THREADS):
        torch.manual_seed(seed)
        net = torch.nn.Sequential(torch.nn.Linear(1, 20), torch.nn.Tanh(), torch.nn.Linear(20, 20), torch.nn.Tanh(),
                                  torch.nn.Linear(20, 1)).double()
        td = torch.tensor(t_data / t_end)[:, None]
        hd = torch.tensor(h_data / h0)[:, None]
        tc = torch.linspace(0.0, 1.0, 100, dtype=torch.float64)[:, None].requires_grad_(True)
        zeros = torch.zeros((tc.shape[0], 3), dtype=torch.float64)
        v_in = torch.tensor([v, 0.0], dtype=torch.float64)
        opt = torch.optim.Adam(net.parameters(), lr=3e-3)

        def residual():
            # the ODE in scaled units H = h / h0, T = t / t_end: dH/dT = f1(h0 H) t_end / h0
            H = net(tc)
            dH = torch.autograd.grad(H.sum(), tc, create_graph=True)[0]
            f1 = plant.derivatives(torch.cat([h0 * H, zeros], dim=1), v_in, params)[:, :1]
            return dH - f1 * t_end / h0

        for _ in range(int(epochs)):
            opt.zero_grad()
            loss = torch.mean((net(td) - hd) ** 2)
            if w_phys > 0:
                loss = loss + w_phys * torch.mean(residual() ** 2)
            loss.backward()
            opt.step()
        with torch.no_grad():
            h_pred = net(torch.tensor(t / t_end)[:, None]).numpy()[:, 0] * h0
        res_rms = float(torch.sqrt(torch.mean(residual() ** 2)).detach())
    return OneTankResult(t, h_true, h_pred, t_data, h_data, res_rms, float(w_phys))
