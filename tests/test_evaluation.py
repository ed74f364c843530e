"""Scoring at three depths and the hold-out scorer (quadtank.models.evaluation)."""


import numpy as np
import pytest

from quadtank import models, plant
from quadtank.models import evaluation


def test_k_step_of_the_oracle_on_noise_free_data_is_exact():
    v = np.random.default_rng(0).uniform(0, 6, size=(200, 2))
    h = models.PlantModel(dt=0.2).predict([10.0, 10.0, 2.0, 2.0], v)
    pred = evaluation.k_step(models.PlantModel(dt=0.2), h, v, 25)
    np.testing.assert_allclose(pred, h[25:], atol=1e-10)
    np.testing.assert_allclose(evaluation.one_step(models.PlantModel(dt=0.2), h, v), h[1:], atol=1e-10)



def test_score_reports_divergence_instead_of_raising():
    y = np.ones((5, 4)) * np.arange(5.0)[:, None]
    pred = y.copy()
    pred[3, 0] = np.nan
    pred[:, 1] = 1e6
    s = evaluation.score(y, pred)
    assert s["h1"]["diverged"] and s["h1"]["rmse"] == float("inf")
    assert s["h2"]["diverged"] and s["h3"]["rmse"] == 0.0 and s["h3"]["vaf"] == 100.0


def test_depth_curve_scores_every_depth_as_k_step_does():
    rng = np.random.default_rng(1)
    v = rng.uniform(0, 6, size=(300, 2))
    oracle = models.PlantModel(dt=0.2)
    h_true = oracle.predict([10.0, 10.0, 2.0, 2.0], v)
    h_est = h_true + rng.normal(0.0, 0.05, h_true.shape)
    steps = (25, 1, 5, 5, 100)  # any order, repeats allowed
    got_steps, got = evaluation.depth_curve(oracle, h_est, v, h_true, steps)
    want = [np.mean([s["rmse"] for s in evaluation.score(h_true[k:], evaluation.k_step(oracle, h_est, v, k)).values()])
            for k in steps]
    np.testing.assert_array_equal(got_steps, steps)
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_depth_curve_refuses_depths_the_record_cannot_score():
    v = np.ones((50, 2))
    h = models.PlantModel(dt=0.2).predict([10.0, 10.0, 2.0, 2.0], v)
    for steps in ((), (0,), (51,)):
        with pytest.raises(ValueError, match="steps"):
            evaluation.depth_curve(models.PlantModel(dt=0.2), h, v, h, steps)


class _GoesNaNOnce(models.PlantModel):
    """The oracle, except that the first start's state is NaN after the second step, and finite again after."""

    def __init__(self):
        super().__init__(dt=0.2)
        self.calls = 0

    def step(self, z, u):
        out = super().step(z, u)
        self.calls += 1
        if self.calls == 2:
            out = out.copy()
            out[0] = np.nan
        return out


def test_a_start_that_went_non_finite_stays_diverged():
    v = np.full((40, 2), 3.0)
    h = models.PlantModel(dt=0.2).predict([10.0, 10.0, 2.0, 2.0], v)
    pred = evaluation.k_step(_GoesNaNOnce(), h, v, 5)
    assert np.isnan(pred[0]).all() and np.isfinite(pred[1:]).all()  # NaN never turns back into a number
    np.testing.assert_array_equal(pred[1:], evaluation.k_step(models.PlantModel(dt=0.2), h, v, 5)[1:])
    assert evaluation.score(h[5:], pred)["h1"]["diverged"]
    _, rmse = evaluation.depth_curve(_GoesNaNOnce(), h, v, h, (1, 5))
    assert np.isfinite(rmse[0]) and rmse[1] == np.inf


def test_depth_and_horizon_errors_of_the_oracle_on_a_noise_free_record(data):
    # data: the short fast-mode record; its estimates are the true levels, so the oracle predicts them exactly
    oracle = models.PlantModel(dt=data.dt * 4)
    curves = evaluation.depth_curves(data, data.h_true, data.split, {"oracle": oracle}, stride=4)
    steps, rmse = curves["oracle"]
    assert steps[0] == 1 and set(steps) <= set(evaluation.DEPTH_STEPS)
    grid = evaluation.on_grid(data, data.h_true, 4)
    assert steps[-1] < grid.h_est.shape[0] - grid.index(data.split) - 1  # every depth fits in the window
    assert np.all(rmse < 1e-4)  # RK4 at 0.2 s against the record's finer integration
    u0 = np.array(plant.P_MINUS.v)
    linear = models.LinearizedModel(plant.linearize(plant.steady_state(u0), u0, dt=data.dt * 4))
    errors = evaluation.horizon_errors({"oracle": oracle, "linear": linear}, data, data.h_true, 4, 25)
    assert set(errors) == {"oracle", "linear"} and errors["oracle"] < 1e-4 < 1e-2 < errors["linear"]


def test_range_errors_split_the_error_at_the_training_top():
    truth = np.column_stack([np.linspace(10.0, 13.0, 8)] + [np.full(8, 5.0)] * 3)
    pred = truth + np.where(truth > 12.0, 2.0, 0.1)
    split = evaluation.range_errors(truth, pred, top=[12.0, 6.0, 6.0, 6.0])
    beyond = int((truth[:, 0] > 12.0).sum())
    assert split["beyond"] == pytest.approx(2.0) and split["in"] == pytest.approx(0.1)
    assert split["share"] == pytest.approx(100 * beyond / 32) and split["tank"] == 0
    inside = evaluation.range_errors(truth, truth, top=[20.0] * 4)
    assert np.isnan(inside["beyond"]) and inside["share"] == 0.0 and inside["in"] == 0.0
    diverged = evaluation.range_errors(truth, np.full_like(truth, np.inf), top=[12.0, 6.0, 6.0, 6.0])
    assert diverged["beyond"] == np.inf  # a diverged prediction is never reported as a number


def test_worst_vaf_is_the_smallest_over_the_tanks():
    res = {"headline": {"m": {t: {"vaf": v} for t, v in zip(evaluation.TANKS, (99.0, 97.5, 98.0, 100.0))}}}
    assert evaluation.worst_vaf(res, "m") == 97.5
