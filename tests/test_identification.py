"""The identification experiment (Sections V-C to V-E, Table III), its scoring, tuning and CLI."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import optuna
import pytest

from quadtank import cache, dataset, evaluation, identification, models, pinn, tuning
from quadtank.__main__ import main

TINY = pinn.PINNConfig(hidden_layers=2, width=16, adam_epochs=30, lbfgs_iterations=5, learning_rate=1e-2)


@pytest.fixture(scope="module")
def data():
    return dataset.generate(dataset.ExcitationConfig.fast(seed=7))


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "cache"))


def test_transitions_average_the_input_over_each_step():
    h = np.arange(10.0)[:, None] * np.ones((1, 4))
    u = np.arange(9.0)[:, None] * np.ones((1, 2))
    h0, ub, h1 = dataset.transitions(h, u, 4)
    assert h0.shape == (6, 4)
    np.testing.assert_allclose(ub[:, 0], [1.5, 2.5, 3.5, 4.5, 5.5, 6.5])
    np.testing.assert_allclose(h1[:, 0] - h0[:, 0], 4.0)
    with pytest.raises(ValueError, match="stride"):
        dataset.transitions(h, u, 0)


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


def test_identify_fits_and_scores_every_model_under_both_protocols(data):
    for protocol in identification.PROTOCOLS:
        setup = identification.Setup(protocol=protocol, pinn=TINY)
        ident, res = identification.identify(data, setup, progress=False)
        assert set(ident.models) == set(identification.MODEL_NAMES)
        for depth in ("one_step", "horizon", "free_run"):
            assert set(res["depths"][depth]) == set(identification.MODEL_NAMES)
        for name, model in ident.models.items():
            assert model.dt == pytest.approx(0.2), name
        # the oracle is the yardstick: below the sensor noise, and the best free run of all
        free = {m: np.mean([s["rmse"] for s in tanks.values()]) for m, tanks in res["depths"]["free_run"].items()}
        assert free["oracle"] < 0.1 and free["oracle"] == min(free.values())
        expected = "one_step_training" if protocol == "paper" else "free_run"
        assert res["headline_depth"]["pinn"] == expected
        assert ident.fit_stop == (data.t[-1] if protocol == "paper" else data.split)


def test_holdout_protocol_never_fits_on_the_scored_window(data):
    """Changing the levels after the split must not change a hold-out model."""
    setup = identification.Setup(protocol="holdout", pinn=TINY)
    h_est = identification.estimate(data, setup.filter)
    a = identification.fit_models(data, setup, h_est=h_est, progress=False)
    tampered = h_est.copy()
    tampered[data.t > data.split + 1e-9] += 5.0
    b = identification.fit_models(data, setup, h_est=tampered, progress=False)
    np.testing.assert_array_equal(a.models["bilinear_koopman"].A, b.models["bilinear_koopman"].A)
    for wa, wb in zip(a.models["pinn"].weights, b.models["pinn"].weights):
        np.testing.assert_array_equal(wa, wb)


def test_smoothed_training_estimates_never_see_the_scored_window(data):
    """The RTS smoother is not causal: it is run on the training window on its own."""
    est = identification.estimate(data, "rts")
    h = data.h.copy()
    h[data.t > data.split + 1e-9] += 5.0
    again = identification.estimate(dataclasses.replace(data, h=h), "rts")
    train = data.t <= data.split + 1e-9
    np.testing.assert_array_equal(est[train], again[train])
    assert not np.allclose(est[~train], again[~train])
    rw = identification.estimate(data, "random_walk")
    e = lambda x: np.sqrt(np.mean((x - data.h_true) ** 2))  # noqa: E731
    assert e(est) < 0.5 * e(rw)


def test_pinn_is_cached_by_its_settings(data, tmp_path):
    setup = identification.Setup(protocol="holdout", pinn=TINY)
    first = identification.fit_models(data, setup, progress=False)
    files = list((tmp_path / "cache" / "pinn").glob("*.pt"))
    assert len(files) == 1
    second = identification.fit_models(data, setup, progress=False)
    np.testing.assert_array_equal(first.models["pinn"].weights[0], second.models["pinn"].weights[0])
    files[0].write_bytes(b"corrupt")  # a damaged cache entry is retrained, not fatal
    third = identification.fit_models(data, setup, progress=False)
    np.testing.assert_array_equal(first.models["pinn"].weights[0], third.models["pinn"].weights[0])
    other = identification.fit_models(data, identification.Setup(protocol="holdout", pinn=TINY.__class__(
        **{**TINY.__dict__, "seed": 1})), progress=False)
    assert len(list((tmp_path / "cache" / "pinn").glob("*.pt"))) == 2
    assert not np.array_equal(other.models["pinn"].weights[0], first.models["pinn"].weights[0])


def test_setup_validation():
    with pytest.raises(ValueError, match="protocol"):
        identification.Setup(protocol="insample")
    with pytest.raises(ValueError, match="filter"):
        identification.Setup(filter="ukf")
    with pytest.raises(ValueError, match="alpha"):
        identification.KoopmanConfig(alpha=-1.0)
    with pytest.raises(ValueError, match="m must"):
        identification.KoopmanConfig(m=0)


def test_koopman_study_starts_from_table_ii_and_resumes(data, tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    h_est = identification.estimate(data, "random_walk")
    study = tuning.tune_koopman(data, h_est, n_trials=3, storage=storage)
    assert study.trials[0].params == {"m": 8, "sigma": 20.0, "alpha": 8.8e-7}
    # an interrupted or repeated run only adds the missing trials
    again = tuning.tune_koopman(data, h_est, n_trials=5, storage=storage)
    assert again.study_name == study.study_name
    complete = [t for t in again.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 5
    same = tuning.tune_koopman(data, h_est, n_trials=5, storage=storage)
    assert len(same.trials) == len(again.trials)
    cfg = tuning.koopman_config(again)
    assert cfg.m == again.best_params["m"]
    # the objective never looks beyond the training window
    tampered = h_est.copy()
    tampered[data.t > data.split + 1e-9] = 0.0
    other = tuning.tune_koopman(data, tampered, n_trials=1, storage=storage)
    assert other.study_name == study.study_name


def test_pinn_study_runs_with_a_short_schedule(data, tmp_path):
    storage = f"sqlite:///{tmp_path / 'pinn.db'}"
    h_est = identification.estimate(data, "random_walk")
    setup = identification.Setup(pinn=TINY)
    study = tuning.tune_pinn(data, h_est, n_trials=2, setup=setup, adam_epochs=10, lbfgs_iterations=2, storage=storage)
    assert len(study.trials) == 2 and study.trials[0].params["width"] == 16
    cfg = tuning.pinn_config(study, TINY)
    assert cfg.adam_epochs == TINY.adam_epochs


def test_cli_identify_prints_table_iii_json(capsys):
    assert main(["identify", "--fast", "--json", "--seed", "3"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_observables"] == 32 and out["protocol"] == "paper"
    assert set(out["models"]) >= {"bilinear_koopman", "linear_koopman", "linearization", "pinn"}
    assert set(out["models"]["pinn"]) == {"h1", "h2", "h3", "h4"}
    assert set(out["depths"]) == {"one_step", "horizon", "free_run"}
    assert out["headline_depth"]["pinn"] == "one_step_training"


def test_cli_identify_can_tune_the_koopman_settings_first(capsys, tmp_path):
    storage = f"sqlite:///{tmp_path / 'cli.db'}"
    assert main(["identify", "--fast", "--json", "--seed", "3", "--filter", "rts", "--koopman-trials", "2",
                 "--storage", storage]) == 0
    out = json.loads(capsys.readouterr().out)
    study = optuna.load_study(study_name=optuna.get_all_study_names(storage)[0], storage=storage)
    assert len(study.trials) == 2 and out["filter"] == "rts"
    assert out["koopman"]["m"] == study.best_params["m"] and out["koopman"]["alpha"] == study.best_params["alpha"]
    assert main(["identify", "--fast", "--json", "--koopman-trials", "-1"]) != 0
    assert "koopman-trials must be non-negative" in capsys.readouterr().err


def test_cli_reports_bad_arguments_cleanly():
    proc = subprocess.run([sys.executable, "-m", "quadtank", "identify", "--protocol", "bogus"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "invalid choice" in proc.stderr
