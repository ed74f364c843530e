"""The shared model interface, the oracle and composed models (quadtank.models)."""


import numpy as np
import pytest

from quadtank import models, plant


def test_composed_model_equals_repeated_steps():
    lin = models.LinearizedModel()
    comp = lin.compose(4)
    h = np.array([10.0, 11.0, 2.0, 1.5])
    u = np.array([3.5, 2.5])
    x = h
    for _ in range(4):
        x = lin.step(x, u)
    np.testing.assert_allclose(comp.step(h, u), x, rtol=1e-14)
    assert comp.dt == pytest.approx(0.2)



def test_oracle_matches_the_plant_simulator():
    oracle = models.PlantModel(dt=0.2)
    v = np.tile([3.2, 2.7], (50, 1))
    np.testing.assert_allclose(oracle.predict(plant.P_MINUS.h, v), plant.simulate(plant.P_MINUS.h, v, 0.2), atol=1e-10)
