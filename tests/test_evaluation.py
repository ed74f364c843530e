"""Scoring at three depths and the hold-out scorer (quadtank.evaluation)."""


import numpy as np

from quadtank import evaluation, models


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
