"""The book's pipeline: which models the controllers get, and the paper's tables (quadtank.studies)."""

import numpy as np
import pytest

from quadtank import models
from quadtank.core import cache, scales
from quadtank.studies import book_models
from quadtank.sysid import experiment


def test_the_papers_tables_are_complete():
    for name in ("pinn", "bilinear_koopman", "linear_koopman", "linearization"):
        assert len(book_models.PAPER_TABLE_III[name]["rmse"]) == len(book_models.PAPER_TABLE_III[name]["vaf"]) == 4
    for scenario in ("sine", "steps"):
        assert set(book_models.PAPER_TABLE_V[scenario]) == {"bilinear_koopman", "pinn", "dpid"}
    assert book_models.PAPER_TABLE_V["steps"]["bilinear_koopman"]["nrmse"] == pytest.approx(0.4403 / 6, abs=1e-4)


def test_only_the_models_asked_for_are_built(data):
    only = book_models.control_models(data, scale=scales.FAST, names=["oracle", "linearization"])
    assert set(only) == {"oracle", "linearization"}
    assert isinstance(only["oracle"], models.PlantModel) and only["oracle"].substeps == 4
    assert np.isclose(only["linearization"].dt, 0.2)
    assert not (cache.cache_dir() / "optuna.db").exists() and not (cache.cache_dir() / "pinn").exists()
    with pytest.raises(ValueError, match="names"):
        book_models.control_models(data, scale=scales.FAST, names=["lqr"])


def test_a_koopman_controller_gets_its_study(data):
    fitted = book_models.control_models(data, scale=scales.FAST, names=["bilinear_koopman"])
    assert set(fitted) == {"bilinear_koopman"} and np.isclose(fitted["bilinear_koopman"].dt, 0.2)
    assert (cache.cache_dir() / "optuna.db").exists() and not (cache.cache_dir() / "pinn").exists()


def test_the_nonminimum_phase_setting_is_identified_on_its_own_record(tmp_path):
    from quadtank import plant

    NMP = plant.NONMINIMUM_PHASE
    data = book_models.control_data(NMP, scale=scales.FAST)
    assert np.allclose(data.h_true[0], plant.P_PLUS.h)
    fitted = book_models.control_models(data, scale=scales.FAST, names=["oracle", "linearization"], params=NMP)
    assert fitted["oracle"].params == NMP
    # the linearisation is NMP's, at P+: its DC gain is the plant's there
    lin = plant.linearize(plant.steady_state(plant.P_PLUS.v, NMP), plant.P_PLUS.v, NMP, dt=0.2)
    np.testing.assert_allclose(fitted["linearization"].lin.A, lin.A, rtol=1e-9)
    h = fitted["oracle"].casadi_step(plant.steady_state(plant.P_PLUS.v, NMP), plant.P_PLUS.v)
    np.testing.assert_allclose(np.asarray(h).ravel(), plant.steady_state(plant.P_PLUS.v, NMP), atol=1e-6)
    setup = experiment.Setup(protocol="holdout", filter="ekf")
    with pytest.raises(ValueError, match="params"):
        book_models.control_models(data, setup=setup, scale=scales.FAST, names=["oracle"], params=NMP)
    with pytest.raises(ValueError, match="params"):
        book_models.control_data("nonminimum")


def test_the_tanks_at_or_below_the_papers_rmse():
    paper = book_models.PAPER_TABLE_III["bilinear_koopman"]["rmse"]
    scores = {t: {"rmse": p + (0.0 if i % 2 == 0 else 1e-3)} for i, (t, p) in enumerate(zip(("h1", "h2", "h3", "h4"), paper))}
    assert book_models.tanks_at_or_below_paper({"headline": {"m": scores}}, "m") == ["h1", "h3"]




