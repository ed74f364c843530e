"""Koopman surrogates (Section IV-A, Table II) and the shared model interface."""

import casadi as ca
import numpy as np
import pytest

from quadtank import koopman, models
from quadtank.data import dataset


def _casadi_eval(model, z, u):
    return np.array(model.casadi_function()(z, u)).ravel()


@pytest.fixture(scope="module")
def record():
    data = dataset.generate(dataset.ExcitationConfig(duration=400.0, split=200.0, seed=3))
    return data


def test_paper_dictionary_has_32_observables_table_ii(record):
    d = koopman.dictionary(record.h, "paper", rbf=8, sigma=20.0, seed=0)
    assert d.size == 32
    assert len(d.labels) == 32
    assert d.numpy(record.h).shape == (record.h.shape[0], 32)


def test_dictionary_matches_section_iv_a_formula():
    h = np.array([1.0, 4.0, 0.5, 2.0])
    c = np.array([[1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
    d = koopman.Dictionary(koopman.PAPER_FAMILIES + (koopman.RBF(c, 20.0),))
    expected = np.concatenate([h, np.sqrt(h), np.sin(h), np.cos(h), h ** 2, np.abs(h),
                               np.exp(-((h - c) ** 2).sum(1) / 20.0)])
    np.testing.assert_allclose(d.numpy(h), expected, rtol=1e-14)
    np.testing.assert_allclose(np.array(d.casadi(ca.DM(h))).ravel(), expected, rtol=1e-14)


def test_dictionary_can_be_composed_by_users():
    fam = koopman.Elementwise("tanh", lambda h, lib: lib.tanh(h))
    d = koopman.Dictionary([koopman.PAPER_FAMILIES[0], fam])
    h = np.array([0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(d.numpy(h), np.concatenate([h, np.tanh(h)]))
    assert d.size == 8 and d.labels[4] == "tanh(h1)"


def test_kmeans_centres_are_reproducible(record):
    a = koopman.kmeans_centres(record.h, 8, seed=5)
    b = koopman.kmeans_centres(record.h, 8, seed=5)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (8, 4)


def test_ridge_matches_normal_equations():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 5)) * np.array([1, 10, 100, 0.1, 1])
    Y = rng.normal(size=(200, 3))
    alpha = 0.7
    W, _ = koopman.ridge(X, Y, alpha)
    s = np.sqrt(np.mean(X ** 2, axis=0))
    Xs = X / s
    Ws = np.linalg.solve(Xs.T @ Xs + alpha * np.eye(5), Xs.T @ Y)
    np.testing.assert_allclose(W, Ws / s[:, None], rtol=1e-10)


def test_exact_recovery_of_a_known_bilinear_system():
    """Section II-C: a system that is bilinear in its own coordinates is recovered exactly."""
    rng = np.random.default_rng(1)
    A = 0.95 * np.eye(4) + 0.01 * rng.normal(size=(4, 4))
    B = 0.01 * rng.normal(size=(2, 4, 4))
    D = rng.normal(size=(4, 2))
    u = rng.uniform(0, 1, size=(600, 2))
    h = np.zeros((601, 4))
    h[0] = 1.0
    for k in range(600):
        h[k + 1] = A @ h[k] + sum(B[j] @ h[k] * u[k, j] for j in range(2)) + D @ u[k]
    m = koopman.fit_bilinear(h, u, koopman.Dictionary([koopman.PAPER_FAMILIES[0]]), alpha=0.0)
    np.testing.assert_allclose(m.A, A, atol=1e-9)
    np.testing.assert_allclose(m.B, B, atol=1e-9)
    np.testing.assert_allclose(m.D, D, atol=1e-9)
    np.testing.assert_allclose(m.C, np.eye(4), atol=1e-9)
    np.testing.assert_allclose(m.predict(h[0], u), h, atol=1e-7)


def test_linear_koopman_is_linear_in_the_input(record):
    """EDMDc: z+ = A z + B u has no input-state products (the paper's code reused the bilinear ones)."""
    d = koopman.dictionary(record.h, "paper", rbf=koopman.PAPER_M, seed=0)
    m = koopman.fit_linear(record.h, record.v, d, stride=4)
    z = m.lift(record.h[100])
    ua, ub = np.array([1.0, 2.0]), np.array([0.5, 3.0])
    lhs = m.step(z, ua + ub) - m.step(z, ub)
    rhs = m.step(z, ua) - m.step(z, np.zeros(2))
    np.testing.assert_allclose(lhs, rhs, atol=1e-9)
    assert m.B.shape == (32, 2) and m.dt == pytest.approx(0.2)


def test_bilinear_transition_and_spectrum(record):
    d = koopman.dictionary(record.h, "paper", rbf=koopman.PAPER_M, seed=0)
    m = koopman.fit_bilinear(record.h, record.v, d, stride=4)
    u = np.array([2.0, 5.0])
    z = m.lift(record.h[50])
    np.testing.assert_allclose(m.step(z, u), m.transition(u) @ z + m.D @ u, rtol=1e-12)
    worst, where = koopman.worst_spectral_radius(m, n=5)
    assert worst >= koopman.spectral_radius(m.A) - 1e-12 or np.allclose(where, 0)
    assert worst == pytest.approx(koopman.spectral_radius(m.transition(where)))


def test_casadi_and_numpy_steps_agree_for_every_model(record):
    d = koopman.dictionary(record.h, "paper", rbf=koopman.PAPER_M, seed=0)
    lin = models.LinearizedModel()
    candidates = [
        koopman.fit_bilinear(record.h, record.v, d, stride=4),
        koopman.fit_linear(record.h, record.v, d, stride=4),
        lin,
        models.PlantModel(dt=0.2),
        models.ComposedModel(lin, 4),
    ]
    rng = np.random.default_rng(2)
    for model in candidates:
        for _ in range(5):
            h = rng.uniform(0.5, 20.0, size=4)
            u = rng.uniform(0.0, 6.0, size=2)
            z = model.lift(h)
            zc = np.array(ca.Function("lift", [s := ca.SX.sym("h", 4)], [model.casadi_lift(s)])(h)).ravel()
            np.testing.assert_allclose(zc, z, atol=1e-9, err_msg=model.name)
            np.testing.assert_allclose(_casadi_eval(model, z, u), model.step(z, u), atol=1e-9, err_msg=model.name)
            zs = ca.SX.sym("z", model.n_state)
            out = np.array(ca.Function("out", [zs], [model.casadi_output(zs)])(z)).ravel()
            np.testing.assert_allclose(out, model.output(z), atol=1e-9, err_msg=model.name)






@pytest.mark.parametrize("bad, field", [
    (dict(h=np.full((10, 3), 1.0)), "h"),
    (dict(h=np.full((10, 4), np.nan)), "h"),
    (dict(u=np.ones((3, 2))), "h and u"),
])
def test_fit_rejects_bad_input(bad, field):
    args = dict(h=np.ones((10, 4)), u=np.ones((9, 2)))
    args.update(bad)
    d = koopman.Dictionary([koopman.PAPER_FAMILIES[0]])
    with pytest.raises(ValueError, match=field):
        koopman.fit_bilinear(args["h"], args["u"], d)


def test_rbf_and_model_validation():
    with pytest.raises(ValueError, match="sigma"):
        koopman.RBF(np.zeros((2, 4)), sigma=0.0)
    with pytest.raises(ValueError, match="centres"):
        koopman.RBF(np.zeros(4))
    with pytest.raises(ValueError, match="n must"):
        models.ComposedModel(models.LinearizedModel(), 0)
    with pytest.raises(ValueError, match="z"):
        models.PlantModel().step(np.array([1.0, np.inf, 1.0, 1.0]), np.ones(2))


# ----- composition: observables + regressor -> realisation --------------------------------------
def test_observables_add_up_into_dictionaries():
    h = koopman.Elementwise("h", lambda h, lib: h)
    sq = koopman.Elementwise("sq", lambda h, lib: h ** 2)
    rbf = koopman.RBF(np.ones((3, 4)), 10.0)
    d = h + sq
    assert isinstance(d, koopman.Dictionary) and d.size == 8
    assert (d + rbf).size == 11 and (h + (sq + rbf)).size == 11
    assert (d + d).labels == d.labels + d.labels
    x = np.random.default_rng(0).uniform(1, 5, (7, 4))
    np.testing.assert_allclose((d + rbf).numpy(x), np.hstack([x, x ** 2, rbf.numpy(x)]))
    with pytest.raises(ValueError, match="other"):
        d + koopman.Dictionary([h], n_x=2)
    with pytest.raises(TypeError):
        d + 3


def test_a_custom_regressor_replaces_the_ridge(record):
    h, u = record.h_true, record.v
    d = koopman.dictionary(h, "paper", rbf=2)

    class Calls(koopman.Ridge):
        calls = 0

        def fit(self, X, Y):
            Calls.calls += 1
            return super().fit(X, Y)

    a = koopman.fit_bilinear(h, u, d, alpha=1e-6, dt=record.dt, stride=4)
    b = koopman.fit_bilinear(h, u, d, dt=record.dt, stride=4, regressor=Calls(1e-6), output_regressor=Calls(1e-6))
    assert Calls.calls == 2
    np.testing.assert_array_equal(a.A, b.A)
    np.testing.assert_array_equal(a.C, b.C)
    with pytest.raises(ValueError, match="regressor"):
        koopman.fit_linear(h, u, d, regressor=object())


def test_models_are_not_fixed_to_four_levels():
    """The theory chapter's scalar toy goes through the tank's code: the bilinear fit is exact, the linear one is not."""
    from quadtank.studies import toys

    x, u = toys.control_affine_toy()
    bil = koopman.fit_bilinear(x[:, None], u, toys.STATE_ONLY, alpha=0.0)
    lin = koopman.fit_linear(x[:, None], u, toys.STATE_ONLY, alpha=0.0)
    assert bil.n_output == lin.n_output == 1 and bil.n_input == 1
    np.testing.assert_allclose([bil.A[0, 0], bil.B[0][0, 0], bil.D[0, 0]], [0.7, 0.4, 0.1], atol=1e-10)
    run = bil.predict([x[0]], u[:, None])[:, 0]
    assert np.abs(run - x).max() < 1e-9
    assert np.abs(lin.predict([x[0]], u[:, None])[:, 0] - x).max() > 1e-2
    z = ca.SX.sym("z", 1)
    w = ca.SX.sym("w", 1)
    step = ca.Function("s", [z, w], [bil.casadi_output(bil.casadi_step(bil.casadi_lift(z), w))])
    assert float(step(x[3], u[3])) == pytest.approx(float(bil.output(bil.step(bil.lift([x[3]]), [u[3]]))[0]), abs=1e-12)


@pytest.mark.parametrize("m", [2.7, -1, True, "3"])
def test_a_dictionary_refuses_an_rbf_count_that_is_not_a_whole_number(m):
    h = np.random.default_rng(0).uniform(5, 15, (50, 4))
    with pytest.raises(ValueError, match="^rbf must be a non-negative"):
        koopman.dictionary(h, "torricelli", rbf=m)


def test_worst_spectral_radius_caps_its_grid():
    model = None  # the arguments are checked before the model is read
    with pytest.raises(ValueError, match="n must be at most 201"):
        koopman.worst_spectral_radius(model, n=100000)
    with pytest.raises(ValueError, match="low and high"):
        koopman.worst_spectral_radius(model, low=6.0, high=0.0)


def _switched(M0, M1):
    """A one-input bilinear model whose state matrix runs from M0 (u = 0) to M1 (u = 6) along the box."""
    M0, M1 = np.asarray(M0, float), np.asarray(M1, float)
    d = koopman.Dictionary((koopman.Elementwise("h", lambda h, lib: h),), n_x=2)
    return koopman.BilinearKoopman(d, M0, ((M1 - M0) / 6.0)[None], np.zeros((2, 1)), np.eye(2), 0.2)


def test_certify_proves_a_decay_for_every_input_sequence_and_the_rate_is_exact():
    model = _switched([[0.9, 0.1], [0.0, 0.5]], [[0.8, 0.0], [0.1, 0.6]])
    cert = koopman.certify(model)
    assert cert.certified and cert.corner_radius <= cert.rho < 1.0
    P = cert.P
    for u in np.linspace(0.0, 6.0, 13):  # the decay holds at every input of the box, not only the corners
        M = model.transition([u])
        assert np.all(np.linalg.eigvalsh(cert.rho ** 2 * P - M.T @ P @ M) >= -1e-9 * np.abs(P).max())
    rng = np.random.default_rng(0)
    z = rng.normal(size=2)
    for _ in range(200):  # and along a random input sequence, in the P-norm
        nxt = model.transition([rng.uniform(0, 6)]) @ z
        assert np.sqrt(nxt @ P @ nxt) <= cert.rho * np.sqrt(z @ P @ z) * (1 + 1e-9)
        z = nxt
    assert "certified" in cert.describe()


def test_certify_finds_no_certificate_where_the_box_holds_an_unstable_matrix():
    # both corners have spectral radius 0.5, yet the matrix at u = 3 has an eigenvalue 1.5
    model = _switched([[0.5, 2.0], [0.0, 0.5]], [[0.5, 0.0], [2.0, 0.5]])
    assert koopman.spectral_radius(model.transition([0.0])) == pytest.approx(0.5)
    cert = koopman.certify(model)
    assert not cert.certified and cert.P is None and cert.rho == float("inf")
    assert koopman.worst_spectral_radius(model, n=25)[0] == pytest.approx(1.5)
    with pytest.raises(ValueError, match="model must be a BilinearKoopman"):
        koopman.certify("A")


def test_the_lifted_rank_sees_a_repeated_observable():
    h = np.random.default_rng(0).uniform(5.0, 15.0, (200, 4))
    d = koopman.dictionary(h, "torricelli")
    assert koopman.lifted_rank(d, h) == d.size == 8
    doubled = koopman.Dictionary([*d.families, *d.families])
    assert doubled.size == 16 and koopman.lifted_rank(doubled, h) == 8


def _bilinear_record(M0, M1, steps=400, seed=0):
    """States and inputs of the one-input system z+ = M(u) z + [1, 0.5] u, with M(u) from M0 (u = 0) to M1 (u = 6)."""
    rng = np.random.default_rng(seed)
    model = _switched(M0, M1)
    u = rng.uniform(0.0, 6.0, (steps, 1))
    z = np.zeros((steps + 1, 2))
    z[0] = [1.0, -1.0]
    for k in range(steps):
        z[k + 1] = model.transition(u[k]) @ z[k] + np.array([1.0, 0.5]) * u[k, 0] + 1e-3 * rng.normal(size=2)
    return z, u


def test_stable_ridge_fits_a_certified_model_where_ridge_fits_an_uncertified_one():
    # every frozen matrix is stable, yet the data's own system grows along a switching input: ridge finds no proof
    h, u = _bilinear_record([[0.9, 0.6], [0.0, 0.5]], [[0.5, 0.0], [0.6, 0.8]])
    d = koopman.Dictionary((koopman.Elementwise("h", lambda h, lib: h),), n_x=2)
    free = koopman.fit_bilinear(h, u, d, alpha=1e-8, dt=0.2)
    assert koopman.worst_spectral_radius(free)[0] < 1.0 and not koopman.certify(free).certified
    reg = koopman.StableRidge(1e-8, n_input=1, rate=0.995)
    stable = koopman.fit_bilinear(h, u, d, alpha=1e-8, dt=0.2, regressor=reg)
    cert = koopman.certify(stable)
    assert reg.binding and cert.certified and cert.rho <= 0.995 * (1 + 1e-6)
    # relative to the unconstrained fit (1.0): each alternation improves on the one before, and none beats ridge
    steps = reg.objective[1:]
    assert reg.objective[0] == 1.0 and steps and min(steps) > 1.0 and all(b <= a for a, b in zip(steps, steps[1:]))
    assert len(reg.singular_values) == 2 * 2 + 1  # [z, z u, u]
    assert not np.allclose(stable.A, free.A)
    # the objective it reports is the ridge objective of the weights it returns, over the unconstrained optimum
    X, Y = np.concatenate([h[:-1], h[:-1] * u, u], axis=1), h[1:]
    W = koopman.StableRidge(1e-8, n_input=1, rate=0.995).fit(X, Y)
    s = np.sqrt(np.mean(X ** 2, axis=0))

    def J(W):
        return np.sum((Y - X @ W) ** 2) + 1e-8 * np.sum((W * s[:, None]) ** 2)

    assert J(W) / J(koopman.Ridge(1e-8).fit(X, Y)) == pytest.approx(reg.objective[-1], rel=1e-6)


def test_stable_ridge_leaves_a_fit_that_is_already_proven_alone():
    h, u = _bilinear_record([[0.9, 0.1], [0.0, 0.5]], [[0.8, 0.0], [0.1, 0.6]])
    d = koopman.Dictionary((koopman.Elementwise("h", lambda h, lib: h),), n_x=2)
    free = koopman.fit_bilinear(h, u, d, alpha=1e-6, dt=0.2)
    reg = koopman.StableRidge(1e-6, n_input=1, rate=0.999)
    same = koopman.fit_bilinear(h, u, d, alpha=1e-6, dt=0.2, regressor=reg)
    assert not reg.binding and reg.objective == [1.0]
    np.testing.assert_allclose(np.concatenate([same.A, same.B[0], same.D], axis=1),
                               np.concatenate([free.A, free.B[0], free.D], axis=1), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("kwargs, message", [
    ({"rate": 1.0}, "rate must be in"), ({"rate": float("nan")}, "rate"), ({"iterations": 0}, "iterations"),
    ({"iterations": 1000}, "iterations must be between"), ({"low": 6.0, "high": 0.0}, "low and high"),
    ({"n_input": 0}, "n_input"), ({"alpha": -1.0}, "alpha"),
])
def test_stable_ridge_refuses_bad_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        koopman.StableRidge(**kwargs)


def test_stable_ridge_refuses_regressors_it_cannot_read_or_too_many_observables():
    reg = koopman.StableRidge(n_input=2)
    with pytest.raises(ValueError, match="bilinear regressors and targets of 2 inputs"):
        reg.fit(np.ones((10, 7)), np.ones((10, 2)))
    n = koopman.MAX_STABLE_OBSERVABLES + 1
    with pytest.raises(ValueError, match=f"at most {koopman.MAX_STABLE_OBSERVABLES} observables, got {n}"):
        reg.fit(np.ones((10, 3 * n + 2)), np.ones((10, n)))


def test_a_fit_is_the_same_whatever_the_machines_thread_budget():
    """The regressions run on FIT_THREADS BLAS threads: a two-thread budget gives the same model to the last bit."""
    import threadpoolctl

    rng = np.random.default_rng(3)
    h = 10.0 + np.cumsum(rng.normal(0.0, 0.05, (30001, 4)), axis=0)
    u = rng.uniform(0.0, 6.0, (30000, 2))
    d = koopman.dictionary(h, "paper", rbf=8, sigma=20.0, seed=0)
    fits = {}
    for threads in (1, 2):
        with threadpoolctl.threadpool_limits(threads):
            fits[threads] = (koopman.fit_bilinear(h, u, d, dt=0.2), koopman.fit_linear(h, u, d, dt=0.2))
    assert koopman.FIT_THREADS == 1
    for one, two in zip(fits[1], fits[2]):
        for name in ("A", "C"):
            np.testing.assert_array_equal(getattr(one, name), getattr(two, name))
    np.testing.assert_array_equal(fits[1][0].B, fits[2][0].B)
