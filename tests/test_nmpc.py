"""The NMPC of Sections II-A and IV-C with Table IV's settings (quadtank.nmpc)."""

import dataclasses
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
                                          ("u_high", -1.0), ("mode", "fast"), ("hessian", "bfgs"), ("graph", "DM"),
                                          ("jit", "no"), ("jit", 1), ("steady_iterations", 20000), ("u_low", -1.0)])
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


def test_blocks_of_several_samples_hold_each_free_move_that_long(oracle):
    config = nmpc.NMPCConfig(horizon=50, control_horizon=3, move_block=10)
    mpc = nmpc.NMPC(oracle, config)
    plan = np.array([[3.2, 2.9], [3.5, 2.6], [3.6, 2.4]])
    # the prediction equals the oracle's rollout of the moves held 10, 10 and 30 samples
    inputs = np.repeat(plan, [10, 10, 30], axis=0)
    expected = plant.simulate(H0, inputs, 0.05, substeps=1)[::1]
    h = np.asarray(H0, float)
    rolled = []
    for u in inputs:
        h = np.asarray(oracle.casadi_step(h, u)).ravel()
        rolled.append(h)
    np.testing.assert_allclose(mpc.predict(H0, plan, U0), np.array(rolled), atol=1e-10)
    assert expected.shape[1] == 4
    # the fused RTI and sqpmethod agree with blocks, and the slew limit holds between blocks
    ref = np.full((50, 2), 15.0)
    fused, reference = nmpc.NMPC(oracle, config), nmpc.NMPC(oracle, dataclasses.replace(config, rti="sqpmethod"))
    a, b = fused.solve(H0, U0, ref), reference.solve(H0, U0, ref)
    assert a.success and b.success
    np.testing.assert_allclose(a.plan, b.plan, atol=1e-7)
    assert np.all(np.abs(np.diff(np.vstack([U0, a.plan]), axis=0)) <= 0.5 + 1e-9)


def test_blocks_must_leave_the_last_move_a_sample():
    with pytest.raises(ValueError, match="move_block"):
        nmpc.NMPCConfig(horizon=25, control_horizon=3, move_block=13)
    with pytest.raises(ValueError, match="move_block"):
        nmpc.NMPCConfig(move_block=0)
    assert nmpc.NMPCConfig(horizon=25, control_horizon=3, move_block=12).move_block == 12


def test_the_steady_state_term_turns_the_nonminimum_phase_loop_around():
    from quadtank import controllers
    from quadtank.data import references
    from quadtank.loop import simulator

    P = plant.NONMINIMUM_PHASE
    fitted = {"oracle": models.PlantModel(P, dt=0.2, substeps=4)}
    hs = tuple(plant.steady_state(plant.P_PLUS.v, P))
    loop = simulator.LoopConfig(duration=120.0, h0=hs, u0=plant.P_PLUS.v, sigma_y=0.0, sigma_u=0.0)
    ref = references.Steps(levels=((12.0, 16.0),), hold=120.0)
    target = plant.voltages_for_levels(12.0, 16.0, P)  # pump 1 up, pump 2 down
    u = {w: simulator.run(controllers.make_controller("oracle", fitted, nmpc.NMPCConfig(steady_weight=w)), ref, loop,
                          truth=simulator.SimulatedPlant(P), progress=False).u[-1] for w in (0.0, 1e6)}
    # the short horizon alone raises pump 2 (the direct path to tank 2); the steady-state term lowers it,
    # and the held input ends near the one that holds the set-point
    assert u[0.0][1] > plant.P_PLUS.v[1] and u[1e6][1] < plant.P_PLUS.v[1] and u[1e6][0] > plant.P_PLUS.v[0]
    np.testing.assert_allclose(u[1e6], target, atol=0.15)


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
    mpc = nmpc.NMPC(oracle, nmpc.NMPCConfig(rti="sqpmethod"))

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
    from quadtank import koopman
    from quadtank.models import pinn

    lin = models.LinearizedModel(plant.linearize(plant.steady_state(U0), U0, dt=0.2))
    h = plant.simulate(H0, np.random.default_rng(0).uniform(0, 6, (400, 2)).repeat(20, axis=0), dt=0.05)
    u = np.random.default_rng(0).uniform(0, 6, (400, 2)).repeat(20, axis=0)
    d = koopman.dictionary(h, "paper", 2, 20.0, 0)
    bk = koopman.fit_bilinear(h, u, d, 1e-6, 0.05, 4)
    net = pinn.train(h[:2001], u[:2000], 0.05, 4, pinn.PINNConfig(hidden_layers=1, width=8, adam_epochs=5,
                                                                  lbfgs_iterations=2), progress=False)
    for model, graph in ((oracle, "SX"), (lin, "SX"), (bk, "MX"), (net, "MX")):
        mpc = nmpc.NMPC(model, nmpc.NMPCConfig(jit=False))  # the graph of each model's own hint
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


# ----- the fused real-time iteration ---------------------------------------------------
@pytest.fixture(scope="module")
def surrogates():
    """Every model kind at 0.2 s: the oracle, the linearisation, a bilinear Koopman model and a small PINN."""
    from quadtank import koopman
    from quadtank.models import pinn

    rng = np.random.default_rng(0)
    u = rng.uniform(0, 6, (400, 2)).repeat(20, axis=0)
    h = plant.simulate(H0, u, dt=0.05)
    d = koopman.dictionary(h, "paper", 2, 20.0, 0)
    bk = koopman.fit_bilinear(h, u, d, 1e-6, 0.2, 4)
    lk = koopman.fit_linear(h, u, d, 1e-6, 0.2, 4)
    net = pinn.train(h[:2001], u[:2000], 0.2, 4, pinn.PINNConfig(hidden_layers=1, width=8, adam_epochs=5,
                                                                  lbfgs_iterations=2), progress=False)
    return {"oracle": models.PlantModel(dt=0.2, substeps=4),
            "linearization": models.LinearizedModel(plant.linearize(plant.steady_state(U0), U0, dt=0.2)),
            "bilinear_koopman": bk, "linear_koopman": lk, "pinn": net}


def _recorded_states(model, config, n=160, seed=0):
    """Closed-loop samples of the sqpmethod RTI on large set-point steps: (h, u_prev, reference, previous plan)."""
    rng = np.random.default_rng(seed)
    mpc = nmpc.NMPC(model, nmpc.NMPCConfig(**{**config, "rti": "sqpmethod"}))
    h, u_prev, states = H0.copy(), U0.copy(), []
    mpc.reset(u_prev)
    for k in range(n):
        level = (20.0, 6.0) if (k // 40) % 2 == 0 else (6.0, 20.0)
        ref = np.tile(level, (25, 1))
        states.append((h.copy(), u_prev.copy(), ref, mpc.plan))
        sol = mpc.solve(h, u_prev, ref)
        u_prev = sol.u
        h = np.asarray(plant.step_function(dt=0.2)(h, u_prev)).ravel() + rng.normal(0, 0.05, 4)
        h = np.maximum(h, 0.0)
    return states


@pytest.mark.parametrize("name", ["oracle", "linearization", "bilinear_koopman", "linear_koopman", "pinn"])
@pytest.mark.parametrize("control_horizon", [1, 3])
def test_the_fused_step_gives_the_sqpmethod_rti_input_on_recorded_states(surrogates, name, control_horizon):
    """Active bounds and active slew limits included: the fused step equals the reference to 1e-9."""
    config = {"control_horizon": control_horizon}
    model = surrogates[name]
    fused = nmpc.NMPC(model, nmpc.NMPCConfig(**config))
    reference = nmpc.NMPC(model, nmpc.NMPCConfig(**config, rti="sqpmethod"))
    assert fused.config.fused and fused.fused_function() is not None and reference.fused_function() is None
    bound = slew = 0
    for h, u_prev, ref, plan in _recorded_states(model, config):
        for mpc in (fused, reference):
            if plan is None:
                mpc.reset(u_prev)
            else:
                mpc.plan = plan
        a, b = fused.solve(h, u_prev, ref), reference.solve(h, u_prev, ref)
        assert a.success and b.success, (a.status, b.status)
        np.testing.assert_allclose(a.plan, b.plan, atol=1e-9, rtol=0)
        bound += bool(np.any(np.isclose(a.u, 0.0) | np.isclose(a.u, 6.0)))
        slew += bool(np.any(np.isclose(np.abs(a.u - u_prev), 0.5)) and np.all(a.u > 1e-6) and np.all(a.u < 6 - 1e-6))
    assert bound >= 5 and slew >= 5, (bound, slew)


def test_the_fused_step_reports_the_cost_at_its_plan_on_demand(oracle):
    ref = np.full((25, 2), 14.0)
    sol = nmpc.NMPC(oracle).solve(H0, U0, ref)
    reference = nmpc.NMPC(oracle, nmpc.NMPCConfig(rti="sqpmethod")).solve(H0, U0, ref)
    assert callable(sol.objective)  # not computed until asked for
    assert sol.cost == pytest.approx(nmpc.NMPC(oracle).cost(H0, sol.plan, U0, ref), rel=1e-12)
    assert sol.cost == pytest.approx(reference.cost, rel=1e-9)
    assert sol.iterations == 1 and sol.status == "rti_step"


@pytest.mark.parametrize("setting, control_horizon, status", [("KKT_TOL", 2, "QP failed"),
                                                              ("BOUND_TOL", 1, "plan violates bounds")])
def test_a_failed_fused_step_falls_back_to_the_shifted_plan(oracle, monkeypatch, setting, control_horizon, status):
    """Force the fused step's own checks to reject every answer: the shifted plan is applied and counted."""
    ref = np.full((25, 2), 15.0)
    config = nmpc.NMPCConfig(control_horizon=control_horizon)
    good = nmpc.NMPC(oracle, config).solve(H0, U0, ref)
    monkeypatch.setattr(nmpc.config, setting, -1.0)  # no answer can meet a negative tolerance
    mpc = nmpc.NMPC(oracle, config)
    mpc.plan = good.plan
    bad = mpc.solve(H0, good.u, ref)
    assert not bad.success and bad.status == status and np.isnan(bad.cost)
    expected = np.clip(good.plan[control_horizon - 1], np.maximum(0, good.u - 0.5), np.minimum(6, good.u + 0.5))
    np.testing.assert_allclose(bad.u, expected)


def test_a_non_finite_prediction_is_a_failed_fused_step_not_a_bound(oracle):
    """``fmax`` drops a NaN; the fused step checks its QP data, so a NaN model never yields a clipped input."""

    class NaNModel(models.Model):
        name = "nan"
        dt = 0.2

        def step(self, z, u):
            return np.asarray(z, float)

        def casadi_step(self, z, u):
            return z * np.nan + u[0]

    for control_horizon in (1, 2):
        sol = nmpc.NMPC(NaNModel(), nmpc.NMPCConfig(control_horizon=control_horizon)).solve(H0, U0, np.full((25, 2), 13))
        assert not sol.success and sol.status == "non-finite plan"
        np.testing.assert_allclose(sol.u, U0)


def test_rti_setting_is_checked():
    with pytest.raises(ValueError, match="rti"):
        nmpc.NMPCConfig(rti="acados")
    assert not nmpc.NMPCConfig(mode="converged").fused and not nmpc.NMPCConfig(hessian="exact").fused


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="compiling needs a C compiler")
def test_the_compiled_fused_step_is_cached_and_computes_the_same_plan(surrogates, tmp_path, monkeypatch):
    from quadtank.core import cache

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "own"))  # a compiled folder of its own, empty
    model = surrogates["bilinear_koopman"]
    ref = np.full((25, 2), 14.0)
    plain = nmpc.NMPC(model, nmpc.NMPCConfig(jit=False)).solve(H0, U0, ref)
    jitted = nmpc.NMPC(model, nmpc.NMPCConfig(jit=True)).solve(H0, U0, ref)
    np.testing.assert_array_equal(jitted.plan, plain.plan)
    libraries = sorted((cache.cache_dir() / "compiled").glob("*.so"))
    assert len(libraries) == 1
    stamp = libraries[0].stat().st_mtime_ns
    nmpc.NMPC(model, nmpc.NMPCConfig(jit=True))  # the same content: loaded, not compiled again
    # the library and its own hash, nothing else (no C source, no second copy)
    assert sorted((cache.cache_dir() / "compiled").glob("*")) == sorted(
        libraries + [p.with_name(p.name + ".sha256") for p in libraries])
    assert libraries[0].stat().st_mtime_ns == stamp
    assert [p for p in tmp_path.iterdir() if p.name not in ("cache", "own")] == []  # no C source or library here


def test_by_default_the_fused_nmpc_is_compiled_where_a_compiler_is_found(surrogates, monkeypatch, capsys):
    from quadtank.core import casadi_tools

    model = surrogates["bilinear_koopman"]
    assert nmpc.NMPC(model).compiles == casadi_tools.can_compile(say=False)
    assert not nmpc.NMPC(model, nmpc.NMPCConfig(jit=False)).compiles
    assert not nmpc.NMPCConfig(rti="sqpmethod").compiles  # sqpmethod's derivatives only when asked
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(casadi_tools, "_SAID_NO_COMPILER", [])
    capsys.readouterr()
    for _ in range(2):  # no compiler: the virtual machine, said once in one line
        mpc = nmpc.NMPC(model)
        assert not mpc.compiles and mpc.solve(H0, U0, np.full((25, 2), 14.0)).success
    err = capsys.readouterr().err
    assert err.count("jit:") == 1 and len(err.strip().splitlines()) == 1 and "virtual machine" in err


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="compiling needs a C compiler")
def test_the_compiled_oracle_calls_its_rk4_step_instead_of_writing_it_out(oracle):
    """Compiled, the oracle's horizon is a matrix graph calling one step function; on the virtual machine, scalars."""
    ref = np.full((25, 2), 14.0)
    plain = nmpc.NMPC(oracle, nmpc.NMPCConfig(jit=False))
    compiled = nmpc.NMPC(oracle, nmpc.NMPCConfig(jit=True))
    assert (plain.graph, compiled.graph) == ("SX", "MX")
    np.testing.assert_allclose(compiled.solve(H0, U0, ref).u, plain.solve(H0, U0, ref).u, rtol=0, atol=1e-10)


def test_a_missing_compiler_is_named_before_anything_is_built(oracle, monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.delenv("CC", raising=False)
    with pytest.raises(ValueError, match="jit"):
        nmpc.NMPC(oracle, nmpc.NMPCConfig(jit=True))


def test_a_fused_step_whose_evaluation_fails_falls_back(oracle):
    """The buffer's return code is read: an evaluation that fails never leaves its output to be used."""
    mpc = nmpc.NMPC(oracle)

    class Failed:
        def ret(self):
            return 1

    mpc._buffer, mpc._evaluate = Failed(), lambda: None
    mpc._fused_out[:] = 99.0  # what a failed evaluation might leave behind
    sol = mpc.solve(H0, U0, np.full((25, 2), 14.0))
    assert not sol.success and sol.status == "evaluation failed"
    np.testing.assert_allclose(sol.u, U0)


@pytest.mark.parametrize("name", ["", "__", "1st model", "my-model (v2)"])
def test_any_model_name_gives_a_valid_fused_function(oracle, name):
    class Named(models.PlantModel):
        pass

    model = Named(dt=0.2, substeps=4)
    model.name = name
    assert nmpc.NMPC(model).solve(H0, U0, np.full((25, 2), 13.0)).success


def test_the_offset_free_prediction_rests_where_the_observer_says_the_plant_rests(fitted):
    # a plant at rest that the model thinks drifts: the disturbance is exactly that drift
    model = fitted["linearization"]
    v = plant.voltages_for_levels(11.0, 14.0)
    h = plant.steady_state(v, dataclasses.replace(plant.MINIMUM_PHASE, k1=plant.MINIMUM_PHASE.k1 * 0.9))
    mpc = nmpc.NMPC(model, nmpc.NMPCConfig(offset_free=True))
    d = h - mpc.one_step(h, v)
    assert np.abs(d).max() > 1e-3
    levels = mpc.predict(h, np.tile(v, (1, 1)), v, disturbance=d)
    assert np.allclose(levels, np.tile(h, (25, 1)), atol=1e-9)
    # the effort term penalises the departure from the last input: a plan that keeps it costs only its error
    ref = np.tile(h[:2], (25, 1))
    assert mpc.cost(h, np.tile(v, (1, 1)), v, ref, disturbance=d) < 1e-12
    assert nmpc.NMPC(model).cost(h, np.tile(v, (1, 1)), v, ref) > 0.01 * 25 * float(v @ v) - 1e-9


@pytest.mark.parametrize("control_horizon", [1, 3])
def test_the_fused_offset_free_step_is_the_sqpmethod_step(fitted, control_horizon):
    rng = np.random.default_rng(4)
    cfgs = [nmpc.NMPCConfig(offset_free=True, control_horizon=control_horizon, rti=rti) for rti in ("fused", "sqpmethod")]
    fused, ref = (nmpc.NMPC(fitted["oracle"], c) for c in cfgs)
    for _ in range(8):
        h = np.asarray(plant.P_MINUS.h) + rng.normal(0, 1.0, 4)
        u_prev = rng.uniform(0.5, 5.5, 2)
        d = rng.normal(0, 0.01, 4)
        r = np.tile(rng.uniform(8, 16, 2), (25, 1))
        a, b = fused.solve(h, u_prev, r, d), ref.solve(h, u_prev, r, d)
        assert a.success and b.success
        assert np.allclose(a.plan, b.plan, atol=1e-9)


def test_only_an_offset_free_nmpc_takes_a_disturbance(fitted):
    r = np.full((25, 2), 12.0)
    with pytest.raises(ValueError, match="disturbance"):
        nmpc.NMPC(fitted["oracle"]).solve(plant.P_MINUS.h, plant.P_MINUS.v, r, disturbance=np.zeros(4))
    mpc = nmpc.NMPC(fitted["oracle"], nmpc.NMPCConfig(offset_free=True))
    with pytest.raises(ValueError, match="disturbance"):
        mpc.solve(plant.P_MINUS.h, plant.P_MINUS.v, r, disturbance=[0.0, np.nan, 0.0, 0.0])
    for field, value in (("disturbance_gain", 0.0), ("disturbance_gain", 1.5), ("offset_free", "yes"),
                         ("preview", 1)):
        with pytest.raises(ValueError, match=field):
            nmpc.NMPCConfig(**{field: value})


def test_the_soft_level_limit_costs_nothing_below_it_and_keeps_the_prediction_down(fitted):
    u_prev = plant.voltages_for_levels(18.5, 14.0)
    h = plant.steady_state(u_prev)  # at rest below the limit: the predictions stay there
    ref = np.tile([21.0, 14.0], (25, 1))
    plain, limited = nmpc.NMPC(fitted["oracle"]), nmpc.NMPC(fitted["oracle"], nmpc.NMPCConfig(level_max=18.6))
    low = np.tile(u_prev, (1, 1))
    assert plain.cost(h, low, u_prev, ref) == pytest.approx(limited.cost(h, low, u_prev, ref), rel=1e-12)
    for _ in range(30):  # real-time iterations from the same state converge to each problem's solution
        a, b = plain.solve(h, u_prev, ref), limited.solve(h, u_prev, ref)
    top = lambda mpc, sol: mpc.predict(h, sol.plan, u_prev)[:, 0].max()  # noqa: E731
    assert top(limited, b) < 18.65 < 18.7 < top(plain, a)  # soft: a few hundredths over, against 0.1 without
    for field, value in (("level_max", 0.0), ("level_max", float("nan")), ("level_weight", -1.0)):
        with pytest.raises(ValueError, match=field):
            nmpc.NMPCConfig(**{field: value})


def test_the_steady_state_term_finds_the_model_s_rest_point_and_turns_a_non_minimum_phase_loop_around():
    from quadtank import controllers
    from quadtank.data import references
    from quadtank.loop import simulator

    NMP = plant.NONMINIMUM_PHASE
    oracle = models.PlantModel(params=NMP, dt=0.2, substeps=4)
    mpc = nmpc.NMPC(oracle, nmpc.NMPCConfig(steady_weight=12500.0))
    u = np.array([[2.9, 3.8]])
    h0 = np.array([12.0, 16.0, 3.0, 8.0])
    assert np.allclose(mpc.rest_point(h0, u[0]), plant.steady_state(u[0], NMP), atol=1e-6)
    v0 = plant.voltages_for_levels(12.0, 16.0, NMP)
    loop = simulator.LoopConfig(duration=1000.0, h0=tuple(plant.steady_state(v0, NMP)), u0=tuple(v0))
    ends = {}
    for weight in (0.0, 12500.0):
        ctrl = controllers.NMPCController(nmpc.NMPC(oracle, nmpc.NMPCConfig(steady_weight=weight)), "oracle")
        res = simulator.run(ctrl, references.step_cascade, loop, seed=0, truth=simulator.SimulatedPlant(NMP), progress=False)
        ends[weight] = res.u[-1]
    # the short horizon alone pushes the inputs to a corner; the rest-point term finds the last set-point's inputs
    target = plant.voltages_for_levels(16.0, 12.0, NMP)
    assert ends[0.0].max() > 5.5 and np.abs(ends[0.0] - target).max() > 1.5
    assert np.allclose(ends[12500.0], target, atol=0.1)
    for field, value in (("steady_weight", -1.0), ("steady_iterations", 0)):
        with pytest.raises(ValueError, match=field):
            nmpc.NMPCConfig(**{field: value})


def test_the_effort_term_alone_leaves_a_tiny_offset():
    small = nmpc.effort_offset()
    assert 0 < small < 1e-4
    assert nmpc.effort_offset(nmpc.NMPCConfig(r=1.0)) == pytest.approx(100 * small, rel=1e-9)


def test_the_objective_is_the_stage_cost_summed_over_a_run():
    from types import SimpleNamespace

    u = np.array([[3.0, 3.0], [3.5, 3.0], [3.5, 2.0]])
    h = np.array([[12.0, 13.0, 2.0, 2.0]] * 3)
    r = np.array([[12.5, 13.0, 0.0, 0.0]] * 3)
    c = nmpc.NMPCConfig()
    want = (3 * c.q[0] * 0.25 + c.r * np.sum(u ** 2) + c.rd * (0.25 + 1.0))
    assert nmpc.objective(SimpleNamespace(h=h, r=r, u=u)) == pytest.approx(want, rel=1e-12)
    assert nmpc.objective(SimpleNamespace(h=h, r=r, u=u), nmpc.NMPCConfig(r=0.0, rd=0.0)) == pytest.approx(
        3 * c.q[0] * 0.25, rel=1e-12)


def test_the_disturbance_observer_integrates_the_one_step_error_and_hands_its_state_over():
    model = models.PlantModel(dt=0.2, substeps=4)
    mpc = nmpc.NMPC(model, nmpc.NMPCConfig(offset_free=True))
    obs = nmpc.DisturbanceObserver(mpc)
    h0, u = np.array(plant.P_MINUS.h), np.array(plant.P_MINUS.v)
    assert np.all(obs.update(h0, u) == 0.0) and obs.memory()[-1] == 1.0  # the first sample only starts it
    bias = np.array([0.01, 0.0, 0.0, 0.0])
    h = h0
    for _ in range(400):  # a constant error in the one-step prediction is learnt
        h_next = model.step(h, u) + bias
        obs.update(h_next, u)
        h = h_next
    np.testing.assert_allclose(obs.estimate, bias, atol=1e-5)  # the gain 0.02 leaves 0.98^400 of the error
    memory = obs.memory()
    fresh = nmpc.DisturbanceObserver(mpc)
    fresh.restore(np.zeros(nmpc.DisturbanceObserver.MEMORY))  # an unstarted memory changes nothing
    assert fresh.h_prev is None and np.all(fresh.estimate == 0.0)
    fresh.restore(memory)
    np.testing.assert_array_equal(fresh.estimate, obs.estimate)
    np.testing.assert_array_equal(fresh.h_prev, h)
    before = obs.estimate.copy()
    obs.update([np.nan] * 4, u)  # a bad estimate leaves the state alone
    np.testing.assert_array_equal(obs.estimate, before)
    with pytest.raises(ValueError, match="memory"):
        fresh.restore(np.zeros(3))
