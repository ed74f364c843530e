"""Observables: the functions a Koopman model lifts the levels with, and a dictionary of them."""

from __future__ import annotations

import casadi as ca
import numpy as np

from quadtank.core.validate import as_finite_array, positive, positive_int
from quadtank.models.base import check_state

__all__ = [
    "PAPER_SIGMA", "Observable", "Elementwise", "RBF", "PAPER_FAMILIES", "FAMILY_SETS", "Dictionary",
    "FAMILY_NAMES",
]

PAPER_SIGMA = 20.0  # RBF bandwidth sigma (Table II) [cm^2]


class Observable:
    """A family of observables: ``size(n_x)`` functions of the state, in numpy and in CasADi.

    Subclasses implement :meth:`size`, :meth:`numpy`, :meth:`casadi` and
    :meth:`labels`. Families add up: ``family + family`` and
    ``dictionary + family`` give a :class:`Dictionary`.
    """

    name = "observable"

    def size(self, n_x: int) -> int:  # pragma: no cover - abstract
        """Number of observables on ``n_x`` states.

        Parameters
        ----------
        n_x : int
            Length of the state.

        Returns
        -------
        int
            The number of observables.
        """
        raise NotImplementedError

    def numpy(self, h: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        """Evaluate on states ``h`` of shape ``(..., n_x)``.

        Parameters
        ----------
        h : numpy.ndarray, shape (..., n_x)
            States.

        Returns
        -------
        numpy.ndarray, shape (..., size)
            The observables.
        """
        raise NotImplementedError

    def casadi(self, h):  # pragma: no cover - abstract
        """Evaluate on a symbolic column.

        Parameters
        ----------
        h : casadi.SX or casadi.MX, shape (n_x, 1)
            State.

        Returns
        -------
        casadi.SX or casadi.MX, shape (size, 1)
            The observables.
        """
        raise NotImplementedError

    def labels(self, n_x: int) -> list[str]:  # pragma: no cover - abstract
        """One label per observable.

        Parameters
        ----------
        n_x : int
            Length of the state.

        Returns
        -------
        list of str
            The labels.
        """
        raise NotImplementedError

    def __add__(self, other) -> Dictionary:
        """This family followed by ``other`` (a family or a :class:`Dictionary`)."""
        if isinstance(other, Dictionary):
            return Dictionary((self,) + other.families, other.n_x)
        if isinstance(other, Observable):
            return Dictionary((self, other), _n_x(self, other))
        return NotImplemented


def _n_x(*families) -> int:
    """The state length an RBF family fixes, or 4 (the levels) when none does."""
    sizes = {f.centres.shape[1] for f in families if isinstance(f, RBF)}
    if len(sizes) > 1:
        raise ValueError(f"families: RBF centres disagree on the state length ({sorted(sizes)})")
    return sizes.pop() if sizes else 4


class Elementwise(Observable):
    """An observable family applied to each state: ``fn(h, lib)``.

    ``lib`` is :mod:`numpy` or :mod:`casadi`, so ``fn`` should use functions
    both offer under the same name (``sqrt``, ``fabs``, ``sin``, ``cos``,
    ``exp``, ``tanh``, ...) or plain arithmetic.

    Parameters
    ----------
    name : str
        Label stem of the family.
    fn : callable
        ``fn(h, lib)``, elementwise in ``h``.

    Examples
    --------
    >>> Elementwise("sqrt_abs", lambda h, lib: lib.sqrt(lib.fabs(h))).numpy(np.array([4.0, 9.0]))
    array([2., 3.])
    """

    def __init__(self, name: str, fn):
        self.name = name
        self.fn = fn

    def size(self, n_x: int) -> int:
        """Number of observables on ``n_x`` states: one per state.

        Parameters
        ----------
        n_x : int
            Length of the state.

        Returns
        -------
        int
            ``n_x``.
        """
        return n_x

    def numpy(self, h: np.ndarray) -> np.ndarray:
        """Evaluate on states ``h`` of shape ``(..., n_x)``.

        Parameters
        ----------
        h : numpy.ndarray, shape (..., n_x)
            States.

        Returns
        -------
        numpy.ndarray, shape (..., n_x)
            ``fn`` of each state.
        """
        return np.broadcast_to(np.asarray(self.fn(h, np), dtype=float), h.shape)

    def casadi(self, h):
        """Evaluate on a symbolic column.

        Parameters
        ----------
        h : casadi.SX or casadi.MX, shape (n_x, 1)
            State.

        Returns
        -------
        casadi.SX or casadi.MX, shape (n_x, 1)
            ``fn`` of each state.
        """
        return self.fn(h, ca) + ca.DM.zeros(h.shape[0], 1)

    def labels(self, n_x: int) -> list[str]:
        """One label per state, e.g. ``sqrt_abs(h1)``.

        Parameters
        ----------
        n_x : int
            Length of the state.

        Returns
        -------
        list of str
            The labels.
        """
        return [f"{self.name}(h{i + 1})" for i in range(n_x)]

    def __repr__(self) -> str:
        return f"Elementwise({self.name!r})"


class RBF(Observable):
    r"""Gaussian radial basis functions :math:`e^{-\|h - c_j\|^2/\sigma}`, one per centre.

    Parameters
    ----------
    centres : array_like, shape (M, n_x)
        The centres :math:`c_j`.
    sigma : float
        Bandwidth [cm^2], positive.
    """

    name = "rbf"

    def __init__(self, centres, sigma: float = PAPER_SIGMA):
        c = as_finite_array(centres, "centres")
        if c.ndim != 2 or c.shape[0] < 1:
            raise ValueError(f"centres must have shape (M, n_x) with M >= 1, got {c.shape}")
        self.centres = c
        self.sigma = positive(sigma, "sigma")

    def size(self, n_x: int) -> int:
        """Number of observables: one per centre.

        Parameters
        ----------
        n_x : int
            Length of the state; must match the centres.

        Returns
        -------
        int
            ``M``.
        """
        if n_x != self.centres.shape[1]:
            raise ValueError(f"centres: have {self.centres.shape[1]} coordinates, the state has {n_x}")
        return self.centres.shape[0]

    def numpy(self, h: np.ndarray) -> np.ndarray:
        """Evaluate on states ``h`` of shape ``(..., n_x)``.

        Parameters
        ----------
        h : numpy.ndarray, shape (..., n_x)
            States.

        Returns
        -------
        numpy.ndarray, shape (..., M)
            One value per centre.
        """
        d2 = ((h[..., None, :] - self.centres) ** 2).sum(-1)
        return np.exp(-d2 / self.sigma)

    def casadi(self, h):
        """Evaluate on a symbolic column.

        Parameters
        ----------
        h : casadi.SX or casadi.MX, shape (n_x, 1)
            State.

        Returns
        -------
        casadi.SX or casadi.MX, shape (M, 1)
            One value per centre.
        """
        return ca.vertcat(*[ca.exp(-ca.sumsqr(h - c) / self.sigma) for c in self.centres])

    def labels(self, n_x: int) -> list[str]:
        """Labels ``rbf1 .. rbfM``.

        Parameters
        ----------
        n_x : int
            Length of the state.

        Returns
        -------
        list of str
            The labels.
        """
        return [f"rbf{j + 1}" for j in range(self.centres.shape[0])]

    def __repr__(self) -> str:
        return f"RBF(M={self.centres.shape[0]}, sigma={self.sigma})"


#: The elementwise families of Section IV-A, in the paper's order.
PAPER_FAMILIES = (
    Elementwise("h", lambda h, lib: h),
    Elementwise("sqrt_abs", lambda h, lib: lib.sqrt(lib.fabs(h))),
    Elementwise("sin", lambda h, lib: lib.sin(h)),
    Elementwise("cos", lambda h, lib: lib.cos(h)),
    Elementwise("square", lambda h, lib: h ** 2),
    Elementwise("abs", lambda h, lib: lib.fabs(h)),
)

#: Named sets of elementwise families a dictionary starts from (RBFs are added on top):
#: ``"paper"`` is Section IV-A's six; ``"torricelli"`` keeps :math:`h` and :math:`\sqrt{|h|}`,
#: the two terms of the tank's mass balance (Torricelli's outflow goes as :math:`\sqrt{h}`).
FAMILY_SETS = {
    "paper": PAPER_FAMILIES,
    "torricelli": PAPER_FAMILIES[:2],
}


class Dictionary:
    """A lifting :math:`\\psi`: the concatenation of observable families.

    Parameters
    ----------
    families : sequence of Observable
        The families, in order.
    n_x : int
        Length of the state they lift (4 levels by default).

    Examples
    --------
    >>> d = Dictionary(PAPER_FAMILIES + (RBF(np.zeros((8, 4))),))
    >>> d.size, d.numpy(np.ones((3, 4))).shape
    (32, (3, 32))
    >>> (d + Elementwise("tanh", lambda h, lib: lib.tanh(h / 10))).size
    36
    """

    def __init__(self, families, n_x: int = 4):
        self.families = tuple(families)
        if not self.families:
            raise ValueError("families must not be empty")
        self.n_x = positive_int(n_x, "n_x")
        self.sizes = [f.size(self.n_x) for f in self.families]

    def __add__(self, other) -> Dictionary:
        """This dictionary followed by a family or by another dictionary on the same states."""
        if isinstance(other, Dictionary):
            if other.n_x != self.n_x:
                raise ValueError(f"other: lifts {other.n_x} states, this dictionary {self.n_x}")
            return Dictionary(self.families + other.families, self.n_x)
        if isinstance(other, Observable):
            return Dictionary(self.families + (other,), self.n_x)
        return NotImplemented

    @property
    def size(self) -> int:
        """Number of observables ``n_obs``."""
        return int(sum(self.sizes))

    @property
    def labels(self) -> list[str]:
        """One label per observable."""
        return [lab for f in self.families for lab in f.labels(self.n_x)]

    def numpy(self, h) -> np.ndarray:
        """Lift states to observables.

        Parameters
        ----------
        h : array_like, shape (..., n_x)
            States.

        Returns
        -------
        numpy.ndarray, shape (..., n_obs)
            The lifted states.
        """
        h = check_state(h, "h", self.n_x)
        return np.concatenate([f.numpy(h) for f in self.families], axis=-1)

    def casadi(self, h):
        """Lift a symbolic column.

        Parameters
        ----------
        h : casadi.SX or casadi.MX, shape (n_x, 1)
            State.

        Returns
        -------
        casadi.SX or casadi.MX, shape (n_obs, 1)
            The lifted state.
        """
        return ca.vertcat(*[f.casadi(h) for f in self.families])

    def __repr__(self) -> str:
        return f"Dictionary({', '.join(map(repr, self.families))}; n_obs={self.size})"


#: The elementwise families of Section IV-A by name (those of :data:`PAPER_FAMILIES`).
FAMILY_NAMES = tuple(f.name for f in PAPER_FAMILIES)
