"""The offset-free NMPC's disturbance observer."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from quadtank.nmpc.solver import NMPC

__all__ = ["DisturbanceObserver"]


class DisturbanceObserver:
    r"""The offset-free NMPC's disturbance observer: its state, and one update per sample.

    With :math:`G` the model's one-step map in level coordinates,
    :math:`\hat d_k = \hat d_{k-1} + L\,(\hat h_k - G(\hat h_{k-1}, u_{k-1}) - \hat d_{k-1})`
    (:meth:`NMPC.observer_function`): an integrating disturbance estimated
    from the one-step prediction error. The state is the last level estimate
    and the disturbance; :meth:`memory` and :meth:`restore` hand it to a
    fused closed loop and take it back.

    Parameters
    ----------
    mpc : NMPC
        The NMPC whose model and gain ``disturbance_gain`` the observer uses.
    """

    #: Entries of :meth:`memory`: the last estimate (4), the disturbance (4) and whether it has started (1).
    MEMORY = 9

    def __init__(self, mpc: NMPC):
        self.mpc = mpc
        self.reset()

    def reset(self) -> None:
        """Forget the last estimate and start from a zero disturbance."""
        self.h_prev = None  # the last level estimate [cm], None before the first sample
        self.estimate = np.zeros(4)  # the disturbance [cm per sample]

    def update(self, h_est, u_prev) -> np.ndarray:
        """One observer step from the new estimate; a non-finite estimate leaves the state as it is.

        Parameters
        ----------
        h_est : array_like, shape (4,)
            Level estimate [cm].
        u_prev : array_like, shape (2,)
            Input applied over the last sample [V].

        Returns
        -------
        numpy.ndarray, shape (4,)
            The disturbance estimate [cm per sample].
        """
        h_est = np.asarray(h_est, dtype=float)
        if h_est.shape == (4,) and np.all(np.isfinite(h_est)):  # a bad estimate is refused by the solve after
            if self.h_prev is not None:
                observe = self.mpc.observer_function()
                self.estimate = np.asarray(observe(self.h_prev, np.asarray(u_prev, dtype=float), self.estimate,
                                                   h_est)).ravel()
            self.h_prev = h_est.copy()
        return self.estimate

    def memory(self) -> np.ndarray:
        """The state as :data:`MEMORY` numbers, for a fused closed loop.

        Returns
        -------
        numpy.ndarray, shape (9,)
            The last estimate (zeros before the first), the disturbance, and 1 once started.
        """
        started = self.h_prev is not None
        return np.concatenate([self.h_prev if started else np.zeros(4), self.estimate, [float(started)]])

    def restore(self, memory) -> None:
        """Take the state back from a fused closed loop (:meth:`memory`'s layout); unstarted memory changes nothing.

        Parameters
        ----------
        memory : array_like, shape (9,)
            The state.
        """
        memory = np.asarray(memory, dtype=float).ravel()
        if memory.shape != (self.MEMORY,):
            raise ValueError(f"memory must hold {self.MEMORY} numbers, got shape {memory.shape}")
        if memory[-1]:
            self.h_prev, self.estimate = memory[:4].copy(), memory[4:8].copy()
