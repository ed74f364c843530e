"""The NMPC of Sections II-A and IV-C with Table IV's settings (quadtank.nmpc)."""

import shutil

import numpy as np
import pytest
import scipy.optimize

from quadtank import models, nmpc, plant

H0 = np.array(plant.P_MINUS.h)
U0 = np.array(plant.P_MINUS.v)


@pytest.fixture(scope="module")
def oracle():
    return models.PlantModel(dt=0.2, substeps=4)


@pytest.fixture(scope="module")
def converged(oracle):
    return nmpc.NMPC(oracle, nmpc.NMPCConfig(mode="converged"))


def test_config_defaults_are_table_iv():
    c = nmpc.NMPCConfig()
    assert (c.horizon, c.control_horizon, c.du_max) == (25, 1, 0.5)
    assert c.q == (500.0, 500.0, 0.0, 0.0) and (c.r, c.rd) == (0.01, 1.0)
    assert (c.u_low, c.u_high) == (0.0, 6.0)
    assert c.tracked == (0, 1)


@pytest.mark.parametrize("field, value", [("horizon", 0), ("control_horizon", 30), ("q", (1.0, -1.0, 0.0, 0.0)),
                                          ("q", (0.0, 0.0, 0.0, 0.0)), ("r", float("nan")), ("du_max", 0.0),
                                          ("u_high", -1.0), ("mode", "fast"), ("hessian", "bfgs"), ("graph", "DM")])
def test_config_rejects_bad_values_naming_the_field(field, value):
    name = {"u_high": "u_low and u_high", "control_horizon": "control_horizon"}.get(field, field)
    with pytest.raises(ValueError, match=name):
        nmpc.NMPCConfig(**{field: value})


def test_solve_rejects_bad_inputs(converged):
    ref = np.full((25, 2), 13.0)
    with pytest.raises(ValueError, match="h"):
        converged.solve([1.0, np.nan, 1.0, 1.0], U0, ref)
    with pytest.raises(ValueError, match="u_prev"):
        converged.solve(H0, [np.inf, 1.0], ref)
    with pytest.raises(ValueError, match="reference"):
        converged.solve(H0, U0, np.full((24, 2), 13.0))
    with pytest.raises(ValueError, match="reference"):
        converged.solve(H0, U0, np.full((25, 2), np.nan))
    with pytest.raises(ValueError, match="model"):
        nmpc.NMPC("not a model")


def test_converged_solve_is_the_optimum_of_the_true_nonlinear_cost(oracle, converged):
    """Section II-A's cost with N_c = 1: a bounded 2-variable problem; compare with a global search."""
    ref = np.column_stack([np.full(25, 14.0), np.full(25, 11.5)])
    u_prev = np.array([3.2, 2.9])
    converged.reset()
    sol = converged.solve(H0, u_prev, ref)
    assert sol.success and sol.status == "Solve_Succeeded"
    lo = np.maximum(0.0, u_prev - 0.5)
    hi = np.minimum(6.0, u_prev + 0.5)

    def cost(u):
        h = oracle.predict(H0, np.tile(u, (25, 1)))[1:]
        e = h[:, :2] - ref
        return 500 * np.sum(e ** 2) + 25 * 0.01 * np.sum(u ** 2) + np.sum((u - u_prev) ** 2)

    best = scipy.optimize.shgo(cost, list(zip(lo, hi)), options={"f_tol": 1e-12}).x
    np.testing.assert_allclose(sol.u, best, atol=2e-5)
    assert sol.cost == pytest.approx(cost(sol.u), rel=1e-9)
    assert converged.cost(H0, sol.plan, u_prev, ref) == pytest.approx(cost(sol.u), rel=1e-9)
    # the prediction the controller optimised is the model's own free run
    np.testing.assert_allclose(converged.predict(H0, sol.plan, u_prev), oracle.predict(H0, np.tile(sol.u, (25, 1)))[1:],
                               atol=1e-9)


def test_gauss_newton_and_exact_hessians_reach_the_same_solution(oracle):
    ref = np.full((25, 2), 13.0)
    a = nmpc.NMPC(oracle, nmpc.NMPCConfig(mode="converged", hessian="gauss-newton")).solve(H0, U0, ref)
    b = nmpc.NMPC(oracle, nmpc.NMPCConfig(mode="converged", hessian="exact")).solve(H0, U0, ref)
    assert a.success and b.success
    np.testing.assert_allclose(a.u, b.u, atol=1e-6)


def test_real_time_iterations_converge_to_the_converged_solution(oracle, converged):
    """Repeating the one-iteration solve from the same data walks to the converged plan."""
    h = plant.steady_state(U0)
    ref = np.tile(h[:2] + [0.04, -0.03], (25, 1))
    converged.reset()
    target = converged.solve(h, U0, ref).u
    assert np.all(np.abs(target - U0) < 0.45)  # an interior optimum: the bounds do not decide it
    rti = nmpc.NMPC(oracle)
    first = rti.solve(h, U0, ref)
    assert first.iterations == 1 and np.abs(first.u - target).max() > 1e-6
    for _ in range(8):
        sol = rti.solve(h, U0, ref)
        assert sol.iterations <= 1
    np.testing.assert_allclose(sol.u, target, atol=1e-7)


def test_bounds_and_slew_limit_hold_for_any_data(oracle):
    rng = np.random.default_rng(3)
    mpc = nmpc.NMPC(oracle)
    for _ in range(40):
        h = rng.uniform(0.0, 25.0, 4)
        u_prev = rng.uniform(0.0, 6.0, 2)
        ref = rng.uniform(0.0, 30.0, (25, 2))
        sol = mpc.solve(h, u_prev, ref)
        assert np.all(sol.u >= 0.0) and np.all(sol.u <= 6.0)
        assert np.all(np.abs(sol.u - u_prev) <= 0.5 + 1e-12)


def test_move_blocking_with_three_free_moves_respects_every_slew_constraint(oracle):
    mpc = nmpc.NMPC(oracle, nmpc.NMPCConfig(control_horizon=3, mode="converged"))
    sol = mpc.solve(H0, U0, np.full((25, 2), 16.0))
    assert sol.success and sol.plan.shape == (3, 2)
    moves = np.diff(np.vstack([U0, sol.plan]), axis=0)
    assert np.all(np.abs(moves) <= 0.5 + 1e-9)
    # a large set-point step wants more water: the first moves go up as far as allowed
    np.testing.assert_allclose(sol.plan[0], U0 + 0.5, atol=1e-6)


class _Broken:
    """Stands in for the packed solver: raises, or returns NaN."""

    def __init__(self, mode):
        self.mode = mode
        self.calls = 0

    def call(self, args):
        self.calls += 1
        if self.mode == "raise":
            raise RuntimeError("qpOASES failed (forced by the test)")
        return [np.full(np.asarray(args[0]).shape, np.nan)]

    def stats(self):
        return {"return_status": "Solve_Succeeded", "iter_count": 1}


@pytest.mark.parametrize("mode", ["raise", "nan"])
def test_a_failed_solve_falls_back_to_the_shifted_plan_within_bounds(oracle, mode):
    mpc = nmpc.NMPC(oracle, nmpc.NMPCConfig(control_horizon=2, mode="converged"))
    ref = np.full((25, 2), 15.0)
    good = mpc.solve(H0, U0, ref)
    assert good.success
    mpc._packed = _Broken(mode)
    bad = mpc.solve(H0, good.u, ref)
    assert not bad.success
    assert bad.status.startswith("qpOASES failed") if mode == "raise" else bad.status == "non-finite plan"
    # the previous plan shifted by one sample (its second move, held), clipped to this sample's bounds
    expected = np.clip(good.plan[1], np.maximum(0, good.u - 0.5), np.minimum(6, good.u + 0.5))
    np.testing.assert_allclose(bad.u, expected)
    assert np.isnan(bad.cost)


def test_a_plan_outside_the_bounds_is_rejected(oracle):
    mpc = nmpc.NMPC(oracle)

    class Outside(_Broken):
        def call(self, args):
            out = np.zeros(np.asarray(args[0]).shape)
            out[:2] = [9.0, 9.0]
            return [out]

    mpc._packed = Outside("x")
    sol = mpc.solve(H0, U0, np.full((25, 2), 13.0))
    assert not sol.success and sol.status == "plan violates bounds"
    np.testing.assert_allclose(sol.u, U0)


def test_every_model_kind_builds_and_solves(oracle):
    """The NMPC takes any Model: SX graphs (plant, linearisation) and MX graphs (Koopman, PINN)."""
    from quadtank import koopman, pinn

    lin = models.LinearizedModel(plant.linearize(plant.steady_state(U0), U0, dt=0.2))
    h = plant.simulate(H0, np.random.default_rng(0).uniform(0, 6, (400, 2)).repeat(20, axis=0), dt=0.05)
    u = np.random.default_rng(0).uniform(0, 6, (400, 2)).repeat(20, axis=0)
    d = koopman.paper_dictionary(h, 2, 20.0, 0)
    bk = koopman.fit_bilinear(h, u, d, 1e-6, None, 0.05, 4)
    net = pinn.train(h[:2001], u[:2000], 0.05, 4, pinn.PINNConfig(hidden_layers=1, width=8, adam_epochs=5,
                                                                  lbfgs_iterations=2), progress=False)
    for model, graph in ((oracle, "SX"), (lin, "SX"), (bk, "MX"), (net, "MX")):
        mpc = nmpc.NMPC(model)
        assert mpc.graph == graph
        sol = mpc.solve(H0, U0, np.full((25, 2), 13.0))
        assert sol.success, (model.name, sol.status)
        assert np.all(np.abs(sol.u - U0) <= 0.5 + 1e-12)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="CasADi's JIT needs a C compiler (gcc)")
def test_jit_compiled_derivatives_give_the_same_solution(oracle, tmp_path, monkeypatch):
    """CasADi JIT (system C compiler) is an option; it changes speed, not the answer, and leaves no files behind."""
    monkeypatch.chdir(tmp_path)
    lin = models.LinearizedModel(plant.linearize(plant.steady_state(U0), U0, dt=0.2))
    ref = np.full((25, 2), 13.0)
    plain = nmpc.NMPC(lin, nmpc.NMPCConfig(mode="converged")).solve(H0, U0, ref)
    jitted = nmpc.NMPC(lin, nmpc.NMPCConfig(mode="converged", jit=True)).solve(H0, U0, ref)
    np.testing.assert_allclose(jitted.u, plain.u, atol=1e-10)
    assert list(tmp_path.iterdir()) == []
