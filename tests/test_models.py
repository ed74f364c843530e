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


@pytest.mark.parametrize("h0", [[10.0, 12.0, 3.0, 4.0], [-0.02, 12.0, 0.0, 4.0]])
def test_oracle_free_run_equals_its_steps_to_the_last_bit(h0):
    # the CasADi run replaces the numpy step loop only if it changes nothing
    oracle = models.PlantModel(dt=0.2)
    u = np.random.default_rng(3).uniform(0.0, 6.0, (400, 2))
    fast = oracle.free_run(h0, u)
    slow = models.Model.free_run(oracle, h0, u)
    assert fast.shape == slow.shape == (401, 4)
    np.testing.assert_array_equal(fast, slow)
    assert np.all(fast[1:] >= 0.0)


def test_free_run_stops_at_divergence():
    class Exploding(models.Model):
        def step(self, z, u):
            return 1e5 * np.asarray(z)

    run = Exploding().free_run([1.0, 1.0, 1.0, 1.0], np.zeros((5, 2)))
    assert np.all(np.isfinite(run[:3])) and np.all(np.isnan(run[3:]))


def test_free_run_rejects_nan_input():
    with pytest.raises(ValueError, match="u"):
        models.PlantModel(dt=0.2).free_run([1.0, 1.0, 1.0, 1.0], [[np.nan, 1.0]])
