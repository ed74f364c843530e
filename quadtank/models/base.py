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

from quadtank import plant
from quadtank.core.validate import as_finite_array, positive, positive_int

__all__ = ["Model", "PlantModel", "LinearizedModel", "ComposedModel", "check_state"]


def check_state(x, name: str, size: int) -> np.ndarray:
    """Finite float array with last axis ``size``; ``ValueError`` naming ``name`` otherwise.

    Parameters
    ----------
    x : array_like
        Value to check.
    name : str
        Name used in the error message.
    size : int
        Required size of the last axis.

    Returns
    -------
    numpy.ndarray
        ``x`` as a float array.
    """
    return as_finite_array(x, name, last=size)


class Model:
    """Base class: a discrete-time model ``z+ = step(z, u)`` over ``dt`` seconds.

    Subclasses set ``name``, ``dt`` and ``n_state`` and implement
    :meth:`step` and :meth:`casadi_step`. The default lift and output are the
    identity on the first ``n_output`` entries, for models whose state is the
    measured quantities themselves (the four levels for the quadruple tank;
    one for the theory chapter's scalar examples).
    """

    name: str = "model"
    dt: float = 0.05  # prediction period [s]
    n_state: int = 4  # length of the internal state [-]
    n_input: int = 2  # number of inputs [-]
    n_output: int = 4  # number of outputs: levels, or the states of a small example [-]
    #: Symbol type the NMPC builds its problem in: "SX" (scalar graph, best
    #: for small non-linear maps) or "MX" (matrix graph, best for dense
    #: matrix products such as a lifted model or a network).
    casadi_graph: str = "SX"
    #: The same hint for a compiled NMPC (None: :attr:`casadi_graph`). A step written out in full as
    #: scalars compiles slowly when the horizon repeats it; in a matrix graph it is one C function called
    #: once per step.
    compiled_graph: str | None = None

    # ----- numpy ---------------------------------------------------------
    def lift(self, h) -> np.ndarray:
        """Internal state for outputs ``h``.

        Parameters
        ----------
        h : array_like, shape (..., n_output)
            Levels [cm] (or the outputs of a small example).

        Returns
        -------
        numpy.ndarray, shape (..., n_state)
            The internal state.
        """
        return check_state(h, "h", self.n_output).copy()

    def output(self, z) -> np.ndarray:
        """Outputs read from internal states.

        Parameters
        ----------
        z : array_like, shape (..., n_state)
            Internal states.

        Returns
        -------
        numpy.ndarray, shape (..., n_output)
            The levels.
        """
        return check_state(z, "z", self.n_state)[..., :self.n_output].copy()

    def free_run(self, h0, u) -> np.ndarray:
        """Outputs of a free run from ``h0`` under the inputs ``u``, one :meth:`step` after another.

        Steps after the state leaves the finite range (or exceeds 1e12 in
        magnitude) are NaN. A subclass may compute the same run faster.

        Parameters
        ----------
        h0 : array_like, shape (n_output,)
            Initial outputs (levels [cm]).
        u : array_like, shape (N, n_input)
            Inputs held over each step [V].

        Returns
        -------
        numpy.ndarray, shape (N + 1, n_output)
            The outputs at the N + 1 instants.
        """
        u = as_finite_array(u, "u", last=self.n_input)
        z = self.lift(h0)
        out = np.full((u.shape[0] + 1, self.n_output), np.nan)
        out[0] = self.output(z)
        with np.errstate(all="ignore"):
            for k in range(u.shape[0]):
                z = self.step(z, u[k])
                if not np.all(np.isfinite(z)) or np.max(np.abs(z)) > 1e12:
                    break
                out[k + 1] = self.output(z)
        return out

    def step(self, z, u) -> np.ndarray:  # pragma: no cover - abstract
        """Next internal state.

        Parameters
        ----------
        z : array_like, shape (..., n_state)
            Internal state.
        u : array_like, shape (..., n_input)
            Input held over the step [V].

        Returns
        -------
        numpy.ndarray, shape (..., n_state)
            The state ``dt`` seconds later.
        """
        raise NotImplementedError

    # ----- CasADi --------------------------------------------------------
    def casadi_lift(self, h):
        """Symbolic lift.

        Parameters
        ----------
        h : casadi.SX or casadi.MX, shape (n_output, 1)
            Levels.

        Returns
        -------
        casadi.SX or casadi.MX, shape (n_state, 1)
            The internal state.
        """
        return h

    def casadi_output(self, z):
        """Symbolic outputs.

        Parameters
        ----------
        z : casadi.SX or casadi.MX, shape (n_state, 1)
            Internal state.

        Returns
        -------
        casadi.SX or casadi.MX, shape (n_output, 1)
            The levels.
        """
        return z[:self.n_output]

    def casadi_step(self, z, u):  # pragma: no cover - abstract
        """Symbolic next state.

        Parameters
        ----------
        z : casadi.SX or casadi.MX, shape (n_state, 1)
            Internal state.
        u : casadi.SX or casadi.MX, shape (n_input, 1)
            Input held over the step.

        Returns
        -------
        casadi.SX or casadi.MX, shape (n_state, 1)
            The next state.
        """
        raise NotImplementedError

    def casadi_function(self) -> ca.Function:
        """``Function('step', [z, u], [z_next])`` built from :meth:`casadi_step` (cached).

        Returns
        -------
        casadi.Function
            The step as one CasADi function.
        """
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
            Initial internal state.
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
    def predict(self, h0, u) -> np.ndarray:
        """Free run from levels ``h0`` under inputs ``u``.

        Parameters
        ----------
        h0 : array_like, shape (..., n_output)
            Initial levels [cm]; leading axes run as independent batches.
        u : array_like, shape (N, ..., n_input)
            Inputs [V]; ``u[k]`` is held over step ``k``.

        Returns
        -------
        numpy.ndarray, shape (N + 1, ..., n_output)
            Predicted levels, starting with ``output(lift(h0))``.
        """
        u = check_state(u, "u", self.n_input)
        z = self.lift(h0)
        out = np.empty((u.shape[0] + 1,) + np.broadcast_shapes(z.shape[:-1], u.shape[1:-1]) + (self.n_output,))
        out[0] = self.output(z)
        for k in range(u.shape[0]):
            z = self.step(z, u[k])
            out[k + 1] = self.output(z)
        return out

    def compose(self, n: int) -> Model:
        """This model applied ``n`` times with the input held: a model over ``n * dt``.

        Parameters
        ----------
        n : int
            Steps per composed step.

        Returns
        -------
        ComposedModel
            The composed model.
        """
        return ComposedModel(self, n)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, dt={self.dt}, n_state={self.n_state})"


class PlantModel(Model):
    """The true plant as a model: the "oracle" every surrogate is measured against.

    The numpy step is :func:`quadtank.plant.rk4`; the CasADi step is the same
    map as :func:`quadtank.plant.step_function`.

    Parameters
    ----------
    params : QuadTankParams
        The plant.
    dt : float
        Prediction period [s].
    substeps : int, optional
        RK4 substeps per period (0.01 s each by default).
    name : str
        Name in tables and plots.
    """

    #: Compiled, the horizon calls one C function of the RK4 steps per step: a compile of seconds instead
    #: of one to several minutes for the horizon's steps written out in full as scalars.
    compiled_graph = "MX"

    def __init__(self, params: plant.QuadTankParams = plant.MINIMUM_PHASE, dt: float = 0.05,
                 substeps: int | None = None, name: str = "oracle"):
        self.params = params
        self.dt = positive(dt, "dt")
        self.substeps = plant.substep_count(self.dt, substeps)
        self.name = name

    def step(self, z, u):
        """Levels after one period: :func:`quadtank.plant.rk4`."""
        return plant.rk4(check_state(z, "z", 4), check_state(u, "u", 2), self.dt, self.params, self.substeps)

    def free_run(self, h0, u) -> np.ndarray:
        """Levels of a free run from ``h0``: the same RK4 steps as :meth:`step`, evaluated by CasADi.

        The result equals the step-by-step run of :meth:`Model.free_run` (a
        test checks it to the last bit) and takes well under 1 % of its time
        (``benchmarks/identification_speed.py``).

        Parameters
        ----------
        h0 : array_like, shape (4,)
            Initial levels [cm].
        u : array_like, shape (N, 2)
            Voltages held over each step [V].

        Returns
        -------
        numpy.ndarray, shape (N + 1, 4)
            The levels at the N + 1 instants.
        """
        h0 = check_state(h0, "h0", 4).reshape(4)
        u = as_finite_array(u, "u", last=2)
        if u.ndim != 2:
            raise ValueError(f"u must have shape (N, 2), got {u.shape}")
        if u.shape[0] == 0 or np.all(h0 >= 0):
            return plant.simulate(h0, u, self.dt, self.params, self.substeps)
        # a negative start counts as an empty tank; one numpy step clips it, the rest run in CasADi
        first = self.step(h0, u[0])
        return np.vstack([h0, plant.simulate(first, u[1:], self.dt, self.params, self.substeps)])

    def casadi_step(self, z, u):
        """Symbolic levels after one period: :func:`quadtank.plant.step_function`."""
        return plant.step_function(self.params, self.dt, self.substeps)(z, u)


class LinearizedModel(Model):
    """The zero-order-hold linearisation of the plant (the Table III baseline).

    ``h+ = h0 + A (h - h0) + B (u - v0) + d`` from
    :func:`quadtank.plant.linearize`. By default it linearises at the
    equilibrium the centre of the excitation box (3 V, 3 V) holds.

    Parameters
    ----------
    lin : Linearization, optional
        A discretised linearisation (``dt`` given to :func:`quadtank.plant.linearize`).
    name : str
        Name in tables and plots.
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
        """Levels after one period of the linearisation."""
        return self.lin.step(check_state(z, "z", 4), check_state(u, "u", 2))

    def casadi_step(self, z, u):
        """Symbolic levels after one period of the linearisation."""
        L = self.lin
        return L.h0 + ca.mtimes(L.A, z - L.h0) + ca.mtimes(L.B, u - L.v0) + L.d


class ComposedModel(Model):
    """``inner`` applied ``n`` times with the input held: one step of ``n * inner.dt``.

    This is how a model identified at the 0.05 s data period predicts at the
    controller's 0.2 s period (``n = 4``): the input is held between
    controller samples (zero-order hold), exactly as the plant sees it.

    Parameters
    ----------
    inner : Model
        The model to repeat.
    n : int
        Steps of ``inner`` per step.
    """

    def __init__(self, inner: Model, n: int):
        self.inner = inner
        self.n = positive_int(n, "n")
        self.dt = inner.dt * self.n
        self.n_state = inner.n_state
        self.n_input = inner.n_input
        self.n_output = inner.n_output
        self.name = f"{inner.name}_x{self.n}"

    def lift(self, h):
        """The inner model's lift."""
        return self.inner.lift(h)

    def output(self, z):
        """The inner model's output."""
        return self.inner.output(z)

    def casadi_lift(self, h):
        """The inner model's symbolic lift."""
        return self.inner.casadi_lift(h)

    def casadi_output(self, z):
        """The inner model's symbolic output."""
        return self.inner.casadi_output(z)

    def step(self, z, u):
        """``n`` inner steps with the input held."""
        for _ in range(self.n):
            z = self.inner.step(z, u)
        return z

    def casadi_step(self, z, u):
        """``n`` symbolic inner steps with the input held."""
        F = self.inner.casadi_function()
        for _ in range(self.n):
            z = F(z, u)
        return z
