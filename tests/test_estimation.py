"""Tests of the Kalman filters of Section V-C."""

import numpy as np
import pytest

from quadtank import estimation, plant
from quadtank.data import dataset
from quadtank.loop import simulator


@pytest.fixture(scope="module")
def record():
    return dataset.generate(dataset.ExcitationConfig(duration=1000.0, split=500.0))


def scalar_kalman(z, q, r):
    """Textbook scalar random-walk Kalman filter, written out as the oracle."""
    x, p = z[0], r
    out = []
    for zk in z:
        p = p + q
        k = p / (p + r)
        x = x + k * (zk - x)
        p = (1 - k) * p
        out.append(x)
    return np.array(out)


def test_random_walk_filter_is_per_channel_scalar_filter(record):
    est = estimation.random_walk_filter(record.h[:3000])
    for i in range(4):
        np.testing.assert_allclose(est[:, i], scalar_kalman(record.h[:3000, i], 1e-5, 1e-2), rtol=1e-12)


def test_random_walk_filter_lags_but_smooths(record):
    est = estimation.random_walk_filter(record.h)
    rms = np.sqrt(np.mean((est - record.h_true) ** 2, axis=0))
    raw = np.sqrt(np.mean((record.h - record.h_true) ** 2, axis=0))
    assert np.all(rms[2:] < raw[2:])  # slow upper tanks: smoothing wins
    assert rms[0] > raw[0]  # fast h1: the lag costs more than the noise it removes


def scalar_rts(z, q, r):
    """Textbook scalar Rauch-Tung-Striebel smoother of the random walk, written out as the oracle."""
    x, p = z[0], r
    xf, pf, pp = [], [], []
    for zk in z:
        p = p + q
        pp.append(p)
        k = p / (p + r)
        x = x + k * (zk - x)
        p = (1 - k) * p
        xf.append(x)
        pf.append(p)
    xs = list(xf)
    for k in range(len(z) - 2, -1, -1):
        gain = pf[k] / pp[k + 1]
        xs[k] = xf[k] + gain * (xs[k + 1] - xf[k])
    return np.array(xs)


def test_random_walk_smoother_is_the_rts_pass_of_the_paper_filter(record):
    z = record.h[:3000]
    est = estimation.random_walk_smoother(z)
    for i in range(4):
        np.testing.assert_allclose(est[:, i], scalar_rts(z[:, i], 1e-5, 1e-2), rtol=1e-12)
    # the last sample has no future: smoother and filter agree there
    np.testing.assert_allclose(est[-1], estimation.random_walk_filter(z)[-1], rtol=1e-12)


def test_random_walk_smoother_removes_the_lag(record):
    smooth = estimation.random_walk_smoother(record.h)
    rw = estimation.random_walk_filter(record.h)
    e = lambda est: np.sqrt(np.mean((est - record.h_true) ** 2, axis=0))  # noqa: E731
    assert np.all(e(smooth) < 0.5 * e(record.h))  # better than raw on every tank, h1 included
    assert np.all(e(smooth) < 0.5 * e(rw))
    with pytest.raises(ValueError, match="^z "):
        estimation.random_walk_smoother(np.array([[np.nan]]))
    with pytest.raises(ValueError, match="q"):
        estimation.random_walk_smoother(record.h, q=0.0)


def test_ekf_beats_raw_and_random_walk(record):
    ekf = estimation.ekf_filter(record.h, record.v_cmd, record.dt)
    rw = estimation.random_walk_filter(record.h)
    e_ekf = np.sqrt(np.mean((ekf - record.h_true) ** 2, axis=0))
    e_rw = np.sqrt(np.mean((rw - record.h_true) ** 2, axis=0))
    assert np.all(e_ekf < 0.03)  # under a third of the 0.1 cm sensor noise
    assert np.all(e_ekf < 0.5 * e_rw)


def test_the_record_ekf_is_the_filterpy_plant_ekf_step_by_step(record):
    """The whole-record EKF (one CasADi call per 10 000 samples) equals PlantEKF's steps, across a call's end."""
    fast = estimation.ekf_filter(record.h, record.v_cmd, record.dt)
    ekf = estimation.PlantEKF(record.h[0], record.dt)
    ekf.update(record.h[0].reshape(4, 1), HJacobian=lambda x: np.eye(4), Hx=lambda x: x)
    n = 10_500  # past the first call's 10 000 steps
    slow = [ekf.x[:, 0].copy()] + [ekf.step(record.h[k], record.v_cmd[k - 1]) for k in range(1, n)]
    np.testing.assert_allclose(fast[:n], np.array(slow), atol=1e-10)
    assert record.h.shape[0] > n


def test_ekf_survives_an_empty_tank():
    ekf = estimation.PlantEKF([0.0, 0.0, 0.0, 0.0], dt=0.2)
    for _ in range(20):
        x = ekf.step([0.0, 0.0, 0.0, 0.0], [0.0, 0.0])
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(ekf.P))


def test_ekf_rejects_bad_input():
    ekf = estimation.PlantEKF(plant.P_MINUS.h, dt=0.2)
    with pytest.raises(ValueError, match="^z "):
        ekf.step([np.nan, 1, 1, 1], [1, 1])
    with pytest.raises(ValueError, match="^u "):
        ekf.step([1, 1, 1, 1], [1, 1, 1])
    with pytest.raises(ValueError, match="dt"):
        estimation.PlantEKF(plant.P_MINUS.h, dt=-1.0)
    with pytest.raises(ValueError, match="^z "):
        estimation.random_walk_filter(np.array([[np.inf]]))


def test_loop_ekf_is_the_filterpy_plant_ekf():
    """Section V-F: the loop's one-call EKF equals quadtank.estimation.PlantEKF (filterpy) to 1e-10."""
    rng = np.random.default_rng(5)
    h = np.array(plant.P_MINUS.h)
    a = estimation.LoopEKF(h, 0.2, substeps=4)
    b = estimation.PlantEKF(h, 0.2, substeps=4)
    for _ in range(200):
        u = rng.uniform(0, 6, 2)
        z = h + rng.normal(0, 0.1, 4)
        h = plant.rk4(h, u, 0.2)
        np.testing.assert_allclose(a.step(z, u), b.step(z, u), atol=1e-10)
    np.testing.assert_allclose(a.P, b.P, atol=1e-12)


def test_loop_random_walk_is_the_batch_filter():
    z = np.random.default_rng(2).normal(10, 0.1, (50, 4))
    est = estimation.LoopRandomWalk(z[0])
    out = np.vstack([est.x, [est.step(zk) for zk in z[1:]]])
    np.testing.assert_allclose(out, estimation.random_walk_filter(z), atol=1e-12)


def test_estimator_names_are_checked():
    with pytest.raises(ValueError, match="estimator"):
        estimation.make_estimator("ukf", np.ones(4), 0.2)
    with pytest.raises(ValueError, match="estimator"):
        simulator.LoopConfig(estimator="ukf")


def test_the_augmented_ekf_has_no_bias_on_a_plant_it_does_not_know():
    import dataclasses

    from quadtank.loop import simulator

    truth = dataclasses.replace(plant.MINIMUM_PHASE, k1=plant.MINIMUM_PHASE.k1 * 0.9, a2=plant.MINIMUM_PHASE.a2 * 1.1)
    v = plant.voltages_for_levels(12.0, 13.0)
    h = plant.steady_state(v, truth)
    rng = np.random.default_rng(0)
    plain = estimation.LoopEKF(h, dt=0.2)
    augmented = estimation.make_estimator("ekf_disturbance", h, 0.2)
    assert augmented.q_d == estimation.DISTURBANCE_Q and augmented.name == "ekf_disturbance"
    errors = {"plain": [], "augmented": []}
    for k in range(4000):
        z = h + rng.normal(0.0, 0.1, 4)
        for name, est in (("plain", plain), ("augmented", augmented)):
            x = est.step(z, v)
            if k >= 2000:
                errors[name].append(x - h)
    bias = {name: np.abs(np.mean(e, axis=0)).max() for name, e in errors.items()}
    assert bias["plain"] > 0.05  # the paper's filter on the nominal model sits off the true levels
    assert bias["augmented"] < 0.01  # the integrating disturbances take the model error
    # the disturbance estimate is the model's one-sample error at the steady state
    one_step = np.asarray(plant.step_function(plant.MINIMUM_PHASE, 0.2)(h, v)).ravel()
    assert np.allclose(augmented.d, h - one_step, atol=2e-3)
    assert simulator.nominal_params(truth) is plant.MINIMUM_PHASE


def test_the_augmented_ekf_in_one_graph_is_the_step_by_step_filter():
    est = estimation.LoopEKF(plant.P_MINUS.h, dt=0.2, q_d=1e-8)
    twin = estimation.LoopEKF(plant.P_MINUS.h, dt=0.2, q_d=1e-8)
    fun, state = twin.casadi_update()
    assert state.size == 8 + 64
    rng = np.random.default_rng(1)
    for _ in range(20):
        z, u = plant.P_MINUS.h + rng.normal(0, 0.1, 4), np.asarray(plant.P_MINUS.v) + rng.normal(0, 0.2, 2)
        x = est.step(z, u)
        state, x_graph = (np.asarray(a).ravel() for a in fun(state, z, u))
        assert np.array_equal(x, x_graph)
    with pytest.raises(ValueError, match="q_d"):
        estimation.LoopEKF(plant.P_MINUS.h, dt=0.2, q_d=-1.0)


def test_negative_voltages_are_refused_by_the_plant_and_the_filters():
    from quadtank import plant

    with pytest.raises(ValueError, match="v: pump voltages cannot be negative"):
        plant.derivatives([10.0] * 4, [-0.5, 3.0])
    with pytest.raises(ValueError, match="v: pump voltages cannot be negative"):
        estimation.ekf_filter(np.full((3, 4), 10.0), np.array([[3.0, 3.0], [-1.0, 3.0], [3.0, 3.0]]), 0.2)
    ekf = estimation.make_estimator("ekf", np.full(4, 10.0), 0.2)
    with pytest.raises(ValueError, match="u: pump voltages cannot be negative"):
        ekf.step(np.full(4, 10.0), [3.0, -0.1])
