"""The identification experiment of Sections V-C to V-E, Table III (quadtank.sysid)."""

import dataclasses

import numpy as np
import pytest

from quadtank import koopman, plant
from quadtank.core import cache
from quadtank.core.names import MODEL_NAMES
from quadtank.models import evaluation, pinn
from quadtank.sysid import experiment, identification

TINY = pinn.PINNConfig(hidden_layers=2, width=16, adam_epochs=30, lbfgs_iterations=5, learning_rate=1e-2)








def test_identify_fits_and_scores_every_model_under_both_protocols(data):
    for protocol in experiment.PROTOCOLS:
        setup = experiment.Setup(protocol=protocol, pinn=TINY)
        ident, res = identification.identify(data, setup, progress=False)
        assert set(ident.models) == set(MODEL_NAMES)
        for depth in ("one_step", "horizon", "free_run"):
            assert set(res["depths"][depth]) == set(MODEL_NAMES)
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
    setup = experiment.Setup(protocol="holdout", pinn=TINY)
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


def test_pinn_is_cached_by_its_settings(data, capsys):
    from quadtank.core import cache

    setup = experiment.Setup(protocol="holdout", pinn=TINY)
    first = identification.fit_models(data, setup, progress=False)
    files = list((cache.cache_dir() / "pinn").glob("*.pt"))
    assert len(files) == 1
    second = identification.fit_models(data, setup, progress=False)
    np.testing.assert_array_equal(first.models["pinn"].weights[0], second.models["pinn"].weights[0])
    files[0].write_bytes(b"corrupt")  # a damaged cache entry is retrained, not fatal
    third = identification.fit_models(data, setup, progress=False)
    assert "the cached PINN is trained again: path: " in capsys.readouterr().err
    np.testing.assert_array_equal(first.models["pinn"].weights[0], third.models["pinn"].weights[0])
    seed1 = experiment.Setup(protocol="holdout", pinn=TINY.__class__(**{**TINY.__dict__, "seed": 1}))
    other = identification.fit_models(data, seed1, progress=False)
    assert len(list((cache.cache_dir() / "pinn").glob("*.pt"))) == 2
    assert not np.array_equal(other.models["pinn"].weights[0], first.models["pinn"].weights[0])
    # a file copied under another setting's name is never taken for that setting's network
    [mine] = [f for f in (cache.cache_dir() / "pinn").glob("*.pt") if f.name == files[0].name]
    [theirs] = [f for f in (cache.cache_dir() / "pinn").glob("*.pt") if f != mine]
    capsys.readouterr()
    theirs.write_bytes(mine.read_bytes())
    retrained = identification.fit_models(data, seed1, progress=False)
    assert "trained for another request" in capsys.readouterr().err
    np.testing.assert_array_equal(retrained.models["pinn"].weights[0], other.models["pinn"].weights[0])






@pytest.fixture(scope="module")
def paper_record():
    """The paper's record (seed 100, 5000 s) and its RTS estimates."""
    from quadtank.data import dataset

    rec = dataset.generate(dataset.ExcitationConfig())
    return rec, identification.estimate(rec, "rts")


def test_an_unstable_bilinear_model_is_replaced_only_when_stability_is_enforced(paper_record):
    rec, h_est = paper_record
    kept = identification.fit_models(rec, experiment.Setup(protocol="holdout", filter="rts"), h_est=h_est,
                                     with_pinn=False)
    worst = identification.spectra(kept.models["bilinear_koopman"])["worst_spectral_radius"]
    assert worst > 1.0 and kept.stability["action"] == "kept" and kept.stability["requested"] == pytest.approx(worst)
    assert kept.stability["certified"] is None and kept.stability["rate"] is None  # nothing is proven with "off"
    enforced = identification.fit_models(rec, experiment.Setup(protocol="holdout", filter="rts", stability="enforce"),
                                         h_est=h_est, with_pinn=False)
    # Table II's 32 observables are too many for the constrained fit: the default settings, certified as they are
    assert enforced.stability["action"] == "fallback" and enforced.stability["requested"] == pytest.approx(worst)
    assert enforced.stability["regressor"] == "ridge" and enforced.stability["certified"] is True
    assert enforced.setup.koopman == experiment.DEFAULT_KOOPMAN
    again = identification.spectra(enforced.models["bilinear_koopman"])["worst_spectral_radius"]
    assert again < 1.0 and enforced.stability["worst_spectral_radius"] == pytest.approx(again)
    cert = koopman.certify(enforced.models["bilinear_koopman"])
    assert cert.certified and enforced.stability["rate"] == pytest.approx(cert.rho) and again <= cert.rho < 1.0
    # the linear model is fitted on the dictionary actually used
    assert enforced.models["linear_koopman"].n_state == enforced.models["bilinear_koopman"].n_state == 8


UNSTABLE = experiment.KoopmanConfig(m=2, sigma=29.1, alpha=1e-7, families="torricelli")  # worst radius ~1.002


def test_enforced_stability_fits_an_unstable_setting_again_under_the_certificate(paper_record):
    rec, h_est = paper_record
    setup = experiment.Setup(protocol="holdout", filter="rts", koopman=UNSTABLE)
    free = identification.fit_models(rec, setup, h_est=h_est, with_pinn=False)
    assert free.stability["worst_spectral_radius"] > 1.0
    ident = identification.fit_models(rec, dataclasses.replace(setup, stability="enforce"), h_est=h_est, with_pinn=False)
    st = ident.stability
    assert st["action"] == "constrained" and st["regressor"] == "stable_ridge" and ident.setup.koopman == UNSTABLE
    assert st["certified"] is True and st["worst_spectral_radius"] <= st["rate"] < 1.0
    assert koopman.certify(ident.models["bilinear_koopman"]).rho == pytest.approx(st["rate"])
    assert ident.models["bilinear_koopman"].n_state == 10  # the settings asked for, not the default's 8
    # the certified model predicts the hold-out half at least as well as the unconstrained one
    vaf = {name: evaluation.worst_vaf(identification.evaluate(i, rec), "bilinear_koopman")
           for name, i in (("free", free), ("certified", ident))}
    assert vaf["certified"] >= vaf["free"] - 0.1 and vaf["certified"] > 98.0, vaf


def test_enforced_stability_refuses_a_record_on_which_no_certified_model_is_found(paper_record, monkeypatch):
    rec, h_est = paper_record

    class Failing(koopman.StableRidge):
        def fit(self, X, Y):
            raise koopman.StableRidgeError("StableRidge: the constrained regression failed to solve")

    monkeypatch.setattr(identification, "DEFAULT_KOOPMAN", UNSTABLE)
    monkeypatch.setattr(koopman, "StableRidge", Failing)
    setup = experiment.Setup(protocol="holdout", filter="rts", stability="enforce")
    with pytest.raises(ValueError, match="koopman: no stable bilinear model on this record: no certificate"):
        identification.fit_models(rec, setup, h_est=h_est, with_pinn=False)
    with pytest.raises(ValueError, match="koopman: no stable bilinear model"):
        identification.fit_models(rec, dataclasses.replace(setup, koopman=UNSTABLE), h_est=h_est, with_pinn=False)


def test_a_record_whose_grid_says_stable_but_that_has_no_certificate_gets_a_certified_model():
    """Record seed 8: every frozen matrix of the default fit is stable, yet no Lyapunov function proves it."""
    from quadtank.data import dataset

    rec = dataset.generate(dataset.ExcitationConfig(seed=8))
    h_est = identification.estimate(rec, "rts")
    free = identification.fit_models(rec, experiment.Setup.defaults(stability="off"), h_est=h_est, with_pinn=False)
    assert free.stability["worst_spectral_radius"] < 1.0
    assert not koopman.certify(free.models["bilinear_koopman"]).certified
    ident = identification.fit_models(rec, experiment.Setup.defaults(), h_est=h_est, with_pinn=False)
    assert ident.stability["action"] == "constrained" and ident.stability["certified"] and ident.stability["rate"] < 1.0
    assert evaluation.worst_vaf(identification.evaluate(ident, rec), "bilinear_koopman") >= 99.0


@pytest.mark.parametrize("seed", [100, 7])
def test_the_default_koopman_model_generalises_out_of_sample(seed):
    """Paper-scale regression: the defaults give a stable model with hold-out VAF >= 99 % on every tank."""
    from quadtank.data import dataset

    rec = dataset.generate(dataset.ExcitationConfig(seed=seed))
    ident = identification.fit_models(rec, experiment.Setup.defaults(), with_pinn=False)
    res = identification.evaluate(ident, rec)
    assert ident.stability["action"] == "kept" and ident.stability["worst_spectral_radius"] < 1.0
    vaf = [s["vaf"] for s in res["headline"]["bilinear_koopman"].values()]
    assert min(vaf) >= 99.0, vaf


def test_the_defaults_reproduce_table_iii_under_the_paper_protocol(paper_record):
    """Paper-scale regression: with no options the bilinear free run is at or below the paper's RMSE on every tank."""
    from quadtank.studies import book_models

    rec, h_est = paper_record
    ident = identification.fit_models(rec, experiment.Setup.defaults("paper"), h_est=h_est, with_pinn=False)
    res = identification.evaluate(ident, rec)
    rmse = [s["rmse"] for s in res["headline"]["bilinear_koopman"].values()]
    assert all(r <= p for r, p in zip(rmse, book_models.PAPER_TABLE_III["bilinear_koopman"]["rmse"])), rmse


def test_refit_scores_the_refitted_model_alone_and_combine_puts_it_beside_the_rest(data):
    setup = experiment.Setup(protocol="holdout", pinn=TINY)
    h_est = identification.estimate(data, setup.filter)
    ident = identification.fit_models(data, setup, h_est=h_est, with_pinn=False, progress=False)
    res = identification.evaluate(ident, data)
    config = dataclasses.replace(setup.koopman, alpha=setup.koopman.alpha * 10)
    model, tuned = identification.refit(data, setup, h_est, config)
    assert model.n_state == ident.models["bilinear_koopman"].n_state
    assert not np.allclose(model.A, ident.models["bilinear_koopman"].A)  # another penalty, another fit
    assert list(tuned["headline"]) == ["bilinear_tuned"] and set(tuned["depths"]["free_run"]) == {"bilinear_tuned"}
    rows = identification.combine(res, tuned)
    assert list(rows)[:2] == ["bilinear_koopman", "bilinear_tuned"] and rows["oracle"] == res["headline"]["oracle"]
    assert list(identification.combine(res, tuned, "free_run"))[1] == "bilinear_tuned"
    with pytest.raises(ValueError, match="part"):
        identification.combine(res, tuned, "two_steps")


def test_the_ekf_estimates_are_cached_for_exactly_their_record(data, capsys):
    """The plant EKF runs once per record, plant and code; a second call reads the same array back."""
    first = identification.estimate(data, "ekf")
    files = list((cache.cache_dir() / "estimates").glob("*.npy"))
    assert len(files) == 1 and cache.summary()["kinds"]["estimates"]["files"] == 1
    np.testing.assert_array_equal(first, identification.estimate(data, "ekf", use_cache=False))
    files[0].write_bytes(b"not an array")  # a damaged entry: named, computed again, rewritten
    again = identification.estimate(data, "ekf")
    assert "cached EKF estimates are computed again" in capsys.readouterr().err
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(np.load(files[0], allow_pickle=False), first)
    # another plant or another record is another entry, never the first one's estimates
    other = identification.estimate(data, "ekf", plant.NONMINIMUM_PHASE)
    moved = dataclasses.replace(data, h=data.h + 0.01)
    identification.estimate(moved, "ekf")
    assert len(list((cache.cache_dir() / "estimates").glob("*.npy"))) == 3
    assert not np.array_equal(other, first)
    with pytest.raises(ValueError, match="^use_cache"):
        identification.estimate(data, "ekf", use_cache="yes")


_TWO_AT_ONCE = """
import sys, time
import numpy as np
from quadtank.data import dataset
from quadtank.models import pinn
from quadtank.sysid import experiment, identification
data = dataset.generate(dataset.ExcitationConfig.fast(seed=7))
setup = experiment.Setup(protocol="holdout", pinn=pinn.PINNConfig(hidden_layers=2, width=16, adam_epochs=400,
                                                                      lbfgs_iterations=100))
start = float(sys.argv[1])
while time.time() < start:  # both processes ask for the PINN at the same moment
    time.sleep(0.001)
net = identification.fit_models(data, setup, progress=False).models["pinn"]
print(float(np.sum([np.sum(w) for w in net.weights])).hex())
"""


def test_two_processes_asking_for_one_uncached_pinn_train_it_once(tmp_path, at_once):
    """The second process waits for the first one's training and reads its network back: the same weights."""
    outs = at_once(_TWO_AT_ONCE, [tmp_path / "c"] * 2)
    assert outs[0][0].split()[-1] == outs[1][0].split()[-1]
    assert sum("this PINN: another process is computing it; waiting" in err for _, err in outs) == 1
    assert len(list((tmp_path / "c" / "pinn").glob("*.pt"))) == 1
