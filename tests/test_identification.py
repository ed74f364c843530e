"""The identification experiment of Sections V-C to V-E, Table III (quadtank.identification)."""

import dataclasses

import numpy as np
import pytest

from quadtank import identification, pinn

TINY = pinn.PINNConfig(hidden_layers=2, width=16, adam_epochs=30, lbfgs_iterations=5, learning_rate=1e-2)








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










