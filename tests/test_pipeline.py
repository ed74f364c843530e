"""The book's pipeline: which models the controllers get, and the paper's tables (quadtank.pipeline)."""

import numpy as np
import pytest

from quadtank import models, pipeline


def test_the_papers_tables_are_complete():
    for name in ("pinn", "bilinear_koopman", "linear_koopman", "linearization"):
        assert len(pipeline.PAPER_TABLE_III[name]["rmse"]) == len(pipeline.PAPER_TABLE_III[name]["vaf"]) == 4
    for scenario in ("sine", "steps"):
        assert set(pipeline.PAPER_TABLE_V[scenario]) == {"bilinear_koopman", "pinn", "dpid"}
    assert pipeline.PAPER_TABLE_V["steps"]["bilinear_koopman"]["nrmse"] == pytest.approx(0.4403 / 6, abs=1e-4)


def test_only_the_models_asked_for_are_built(data, tmp_path):
    only = pipeline.control_models(data, fast=True, names=["oracle", "linearization"])
    assert set(only) == {"oracle", "linearization"}
    assert isinstance(only["oracle"], models.PlantModel) and only["oracle"].substeps == 4
    assert np.isclose(only["linearization"].dt, 0.2)
    assert not (tmp_path / "cache" / "optuna.db").exists() and not (tmp_path / "cache" / "pinn").exists()
    with pytest.raises(ValueError, match="names"):
        pipeline.control_models(data, fast=True, names=["lqr"])


def test_a_koopman_controller_gets_its_study(data, tmp_path):
    fitted = pipeline.control_models(data, fast=True, names=["bilinear_koopman"])
    assert set(fitted) == {"bilinear_koopman"} and np.isclose(fitted["bilinear_koopman"].dt, 0.2)
    assert (tmp_path / "cache" / "optuna.db").exists() and not (tmp_path / "cache" / "pinn").exists()
