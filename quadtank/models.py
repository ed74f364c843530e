r"""The one interface every prediction model shares.

A model advances an internal state :math:`z` under a held input :math:`u`
over ``dt`` seconds. The state may be the levels themselves (the plant, its
linearisation, the PINN) or a lifted vector (Koopman). Three maps connect it
to the physical levels:

.. math::

    z_k = \mathrm{lift}(h_k), \qquad z_{k+1} = \mathrm{step}(z_k, u_k),
    \qquad \hat h_k = \mathrm{output}(z_k).

Each map exists twice: as numpy, vectorised over leading axes (for
evaluation over many starting points at once), and as CasADi expressions of
a symbolic column (for the NMPC). :meth:`Model.casadi_function` wraps the
CasADi step in a :class:`casadi.Function`. Tests check that both backends
agree to 1e-9.

A student's own model only needs to subclass :class:`Model` and fill in the
six maps (or the two ``step`` maps when the state is the levels).

Examples
--------
The plant itself as an "oracle" model:

>>> oracle = PlantModel(dt=0.2)
>>> h = oracle.predict([12.4, 12.7, 1.8, 1.4], np.full((5, 2), 3.0))
>>> h.shape
(6, 4)
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from . import plant
from ._checks import as_finite_array, positive

__all__ = ["Model", "PlantModel", "LinearizedModel", "ComposedModel", "check_state"]


def check_state(x, name: str, size: int) -> np.ndarray:
    """Finite float array with last axis ``size``; ``ValueError`` naming ``name`` otherwise."""
    return as_finite_array(x, name, last=size)


class Model:
    """Base class: a discrete-time model ``z+ = step(z, u)`` over ``dt`` seconds.

    Subclasses set ``name``, ``dt`` and ``n_state`` and implement
    :meth:`step` and :meth:`casadi_step`. The default lift and output are the
    identity, for models whose state is the four levels.
    """

    name: str = "model"
    dt: float = 0.05  # prediction period [s]
    n_state: int = 4  # length of the internal state [-]
    n_input: int = 2  # number of inputs [-]
    #: Symbol type the NMPC builds its problem in: "SX" (scalar graph, best
    #: for small non-linear maps) or "MX" (matrix graph, best for dense
    #: matrix products such as a lifted model or a network).
    casadi_graph: str = "SX"

    # ----- numpy ---------------------------------------------------------
    def lift(self, h) -> np.ndarray:
        """Internal state for levels ``h`` (shape ``(..., 4)``)."""
        return check_state(h, "h", 4).copy()

    def output(self, z) -> np.ndarray:
        """Levels ``(..., 4)`` read from internal states ``z``."""
        return check_state(z, "z", self.n_state)[..., :4].copy()

    def step(self, z, u) -> np.ndarray:  # pragma: no cover - abstract
        """Next internal state; ``z`` is ``(..., n_state)``, ``u`` is ``(..., 2)``."""
        raise NotImplementedError

    # ----- CasADi --------------------------------------------------------
    def casadi_lift(self, h):
        """Symbolic lift of a ``(4, 1)`` column."""
        return h

    def casadi_output(self, z):
        """Symbolic levels of a ``(n_state, 1)`` column."""
        return z[:4]

    def casadi_step(self, z, u):  # pragma: no cover - abstract
        """Symbolic next state of columns ``z`` ``(n_state, 1)`` and ``u`` ``(2, 1)``."""
        raise NotImplementedError

    def casadi_function(self) -> ca.Function:
        """``Function('step', [z, u], [z_next])`` built from :meth:`casadi_step` (cached)."""
        fun = self.__dict__.get("_casadi_function")
        if fun is None:
            z = ca.SX.sym("z", self.n_state)
            u = ca.SX.sym("u", self.n_input)
            fun = ca.Function(f"{self.name}_step", [z, u], [self.casadi_step(z, u)], ["z", "u"], ["z_next"])
            self.__dict__["_casadi_function"] = fun
        return fun

    def casadi_rollout(self, z0, moves):
        """Symbolic states over a horizon of held moves.

        Parameters
        ----------
        z0 : casadi.SX or casadi.MX, shape (n_state, 1)
        moves : list of (u, count)
            Input column ``u`` held for ``count`` consecutive steps.

        Returns
        -------
        list
            The states :math:`z_1, \\dots, z_N` (``N`` = total count).
            Subclasses may exploit a held input (see
            :class:`quadtank.koopman.BilinearKoopman`).
        """
        out, z = [], z0
        for u, count in moves:
            for _ in range(count):
                z = self.casadi_step(z, u)
                out.append(z)
        return out

    def __getstate__(self):
        """Pickle without the cached CasADi function (it is rebuilt on demand), e.g. for joblib workers."""
        state = dict(self.__dict__)
        state.pop("_casadi_function", None)
        return state

    # ----- derived -------------------------------------------------------
    def _inputs(self, u):
        u = check_state(u, "u", self.n_input)
        return u

    def predict(self, h0, u) -> np.ndarray:
        """Free run from levels ``h0`` under inputs ``u``.

        Parameters
        ----------
        h0 : array_like, shape (..., 4)
            Initial levels [cm]; leading axes run as independent batches.
        u : array_like, shape (N, ..., 2)
            Inputs [V]; ``u[k]`` is held over step ``k``.

        Returns
        -------
        numpy.ndarray, shape (N + 1, ..., 4)
            Predicted levels, starting with ``output(lift(h0))``.
        """
        u = self._inputs(u)
        z = self.lift(h0)
        out = np.empty((u.shape[0] + 1,) + np.broadcast_shapes(z.shape[:-1], u.shape[1:-1]) + (4,))
        out[0] = self.output(z)
        for k in range(u.shape[0]):
            z = self.step(z, u[k])
            out[k + 1] = self.output(z)
        return out

    def compose(self, n: int) -> "Model":
        """This model applied ``n`` times with the input held: a model over ``n * dt``."""
        return ComposedModel(self, n)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, dt={self.dt}, n_state={self.n_state})"


class PlantModel(Model):
    """The true plant as a model: the "oracle" every surrogate is measured against.

    The numpy step is :func:`quadtank.plant.rk4`; the CasADi step is the same
    map as :func:`quadtank.plant.step_function`.
    """

    def __init__(self, params: plant.QuadTankParams = plant.MINIMUM_PHASE, dt: float = 0.05,
                 substeps: int | None = None, name: str = "oracle"):
        self.params = params
        self.dt = positive(dt, "dt")
        self.substeps = plant._substeps(self.dt, substeps)
        self.name = name

    def step(self, z, u):
        return plant.rk4(check_state(z, "z", 4), check_state(u, "u", 2), self.dt, self.params, self.substeps)

    def casadi_step(self, z, u):
        return plant.step_function(self.params, self.dt, self.substeps)(z, u)


class LinearizedModel(Model):
    """The zero-order-hold linearisation of the plant (the Table III baseline).

    ``h+ = h0 + A (h - h0) + B (u - v0) + d`` from
    :func:`quadtank.plant.linearize`. By default it linearises at the
    equilibrium the centre of the excitation box (3 V, 3 V) holds.
    """

    def __init__(self, lin: plant.Linearization | None = None, name: str = "linearization"):
        if lin is None:
            v0 = np.array([3.0, 3.0])
            lin = plant.linearize(plant.steady_state(v0), v0, dt=0.05)
        if lin.dt is None:
            raise ValueError("lin: LinearizedModel needs a discretised linearisation (pass dt to linearize)")
        self.lin = lin
        self.dt = float(lin.dt)
        self.name = name

    def step(self, z, u):
        return self.lin.step(check_state(z, "z", 4), check_state(u, "u", 2))

    def casadi_step(self, z, u):
        L = self.lin
        return L.h0 + ca.mtimes(L.A, z - L.h0) + ca.mtimes(L.B, u - L.v0) + L.d


class ComposedModel(Model):
    """``inner`` applied ``n`` times with the input held: one step of ``n * inner.dt``.

    This is how a model identified at the 0.05 s data period predicts at the
    controller's 0.2 s period (``n = 4``): the input is held between
    controller samples (zero-order hold), exactly as the plant sees it.
    """

    def __init__(self, inner: Model, n: int):
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        self.inner = inner
        self.n = int(n)
        self.dt = inner.dt * self.n
        self.n_state = inner.n_state
        self.n_input = inner.n_input
        self.name = f"{inner.name}_x{self.n}"

    def lift(self, h):
        return self.inner.lift(h)

    def output(self, z):
        return self.inner.output(z)

    def casadi_lift(self, h):
        return self.inner.casadi_lift(h)

    def casadi_output(self, z):
        return self.inner.casadi_output(z)

    def step(self, z, u):
        for _ in range(self.n):
            z = self.inner.step(z, u)
        return z

    def casadi_step(self, z, u):
        F = self.inner.casadi_function()
        for _ in range(self.n):
            z = F(z, u)
        return z
