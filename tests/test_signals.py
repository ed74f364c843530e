"""Excitation and noise (quadtank.data.signals)."""


import numpy as np
import pytest

from quadtank.data import signals


def test_signals_validation():
    rng = signals.make_rng(0)
    with pytest.raises(ValueError, match="hold"):
        signals.random_steps(rng, 10, dt=0.3, hold=1.0)
    with pytest.raises(ValueError, match="high"):
        signals.random_steps(rng, 10, dt=0.1, low=6.0, high=0.0)
    with pytest.raises(ValueError, match="sigma"):
        signals.add_noise(rng, np.zeros(3), -1.0)
    with pytest.raises(ValueError, match="seed"):
        signals.make_rng(1.5)
