"""The book's pipeline: which models the controllers get, and the paper's tables (quadtank.pipeline)."""

import numpy as np
import pytest

from quadtank import cache, models, pipeline, settings


def test_the_papers_tables_are_complete():
    for name in ("pinn", "bilinear_koopman", "linear_koopman", "linearization"):
        assert len(pipeline.PAPER_TABLE_III[name]["rmse"]) == len(pipeline.PAPER_TABLE_III[name]["vaf"]) == 4
    for scenario in ("sine", "steps"):
        assert set(pipeline.PAPER_TABLE_V[scenario]) == {"bilinear_koopman", "pinn", "dpid"}
    assert pipeline.PAPER_TABLE_V["steps"]["bilinear_koopman"]["nrmse"] == pytest.approx(0.4403 / 6, abs=1e-4)


def test_only_the_models_asked_for_are_built(data):
    only = pipeline.control_models(data, scale=settings.FAST, names=["oracle", "linearization"])
    assert set(only) == {"oracle", "linearization"}
    assert isinstance(only["oracle"], models.PlantModel) and only["oracle"].substeps == 4
    assert np.isclose(only["linearization"].dt, 0.2)
    assert not (cache.cache_dir() / "optuna.db").exists() and not (cache.cache_dir() / "pinn").exists()
    with pytest.raises(ValueError, match="names"):
        pipeline.control_models(data, scale=settings.FAST, names=["lqr"])


def test_a_koopman_controller_gets_its_study(data):
    fitted = pipeline.control_models(data, scale=settings.FAST, names=["bilinear_koopman"])
    assert set(fitted) == {"bilinear_koopman"} and np.isclose(fitted["bilinear_koopman"].dt, 0.2)
    assert (cache.cache_dir() / "optuna.db").exists() and not (cache.cache_dir() / "pinn").exists()


def test_the_nonminimum_phase_setting_is_identified_on_its_own_record(tmp_path):
    from quadtank import plant

    NMP = plant.NON_MINIMUM_PHASE
    data = pipeline.control_data(NMP, scale=settings.FAST)
    assert np.allclose(data.h_true[0], plant.P_PLUS.h)
    fitted = pipeline.control_models(data, scale=settings.FAST, names=["oracle", "linearization"], params=NMP)
    assert fitted["oracle"].params == NMP
    # the linearisation is NMP's, at P+: its DC gain is the plant's there
    lin = plant.linearize(plant.steady_state(plant.P_PLUS.v, NMP), plant.P_PLUS.v, NMP, dt=0.2)
    np.testing.assert_allclose(fitted["linearization"].lin.A, lin.A, rtol=1e-9)
    h = fitted["oracle"].casadi_step(plant.steady_state(plant.P_PLUS.v, NMP), plant.P_PLUS.v)
    np.testing.assert_allclose(np.asarray(h).ravel(), plant.steady_state(plant.P_PLUS.v, NMP), atol=1e-6)
    setup = pipeline.Setup(protocol="holdout", filter="ekf")
    with pytest.raises(ValueError, match="params"):
        pipeline.control_models(data, setup=setup, scale=settings.FAST, names=["oracle"], params=NMP)
    with pytest.raises(ValueError, match="params"):
        pipeline.control_data("nonminimum")


def test_the_tanks_at_or_below_the_papers_rmse():
    paper = pipeline.PAPER_TABLE_III["bilinear_koopman"]["rmse"]
    scores = {t: {"rmse": p + (0.0 if i % 2 == 0 else 1e-3)} for i, (t, p) in enumerate(zip(("h1", "h2", "h3", "h4"), paper))}
    assert pipeline.tanks_at_or_below_paper({"headline": {"m": scores}}, "m") == ["h1", "h3"]


def test_every_real_time_iteration_gives_the_sqpmethod_inputs_in_either_formulation(fitted):
    from quadtank import simulator

    loop = simulator.LoopConfig(duration=4.0)
    inputs = {}
    for offset_free in (False, True):
        speed = pipeline.rti_speed(fitted, names=("oracle",), loop=loop, offset_free=offset_free)
        base = speed["oracle", "sqpmethod"]["u"]
        assert base.shape == (20, 2) and {label for _, label in speed} >= {"sqpmethod", "fused step", "fused sample"}
        for (_, label), value in speed.items():
            assert np.abs(value["u"] - base).max() < 1e-9, (offset_free, label)
            assert value["rtf"] > 0 and value["step"].shape == (20,)
        inputs[offset_free] = base
    # the two formulations are two controllers: the offset-free one weighs departures from the last input
    assert np.abs(inputs[True] - inputs[False]).max() > 1e-6


def test_rti_speed_refuses_a_formulation_that_is_not_a_bool(fitted):
    with pytest.raises(ValueError, match="offset_free"):
        pipeline.rti_speed(fitted, names=("oracle",), offset_free="yes")
