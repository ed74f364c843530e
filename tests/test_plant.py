"""Tests of quadtank.plant: the ODE of Section III-A and Table I."""

import dataclasses

import casadi as ca
import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from quadtank import plant
from quadtank.data import dataset
from quadtank.plant import MINIMUM_PHASE, NONMINIMUM_PHASE, P_MINUS, P_PLUS, QuadTankParams, ode

P = MINIMUM_PHASE


def hand_rates(h, v, p=P):
    """Section III-A typed out independently, scalar by scalar, as the test oracle."""
    g = p.g
    s = lambda x: np.sqrt(2 * g * max(x, 0.0))  # noqa: E731
    return np.array([
        -p.a1 / p.A1 * s(h[0]) + p.a3 / p.A1 * s(h[2]) + p.gamma1 * p.k1 / p.A1 * v[0],
        -p.a2 / p.A2 * s(h[1]) + p.a4 / p.A2 * s(h[3]) + p.gamma2 * p.k2 / p.A2 * v[1],
        -p.a3 / p.A3 * s(h[2]) + (1 - p.gamma2) * p.k2 / p.A3 * v[1],
        -p.a4 / p.A4 * s(h[3]) + (1 - p.gamma1) * p.k1 / p.A4 * v[0],
    ])


def test_table_one_values():
    assert (P.A1, P.A2, P.A3, P.A4) == (28.0, 32.0, 28.0, 32.0)
    assert (P.a1, P.a2, P.a3, P.a4) == (0.071, 0.057, 0.071, 0.057)
    assert (P.k1, P.k2, P.gamma1, P.gamma2, P.g) == (3.33, 3.35, 0.70, 0.60, 981.0)


def test_johansson_non_minimum_phase_setting():
    assert (NONMINIMUM_PHASE.k1, NONMINIMUM_PHASE.k2) == (3.14, 3.29)
    assert (NONMINIMUM_PHASE.gamma1, NONMINIMUM_PHASE.gamma2) == (0.43, 0.34)
    assert NONMINIMUM_PHASE.A1 == P.A1


@pytest.mark.parametrize("field,value", [
    ("A1", 0.0), ("A4", -1.0), ("a2", 0.0), ("k1", -3.0), ("g", -9.81), ("g", 0.0),
    ("gamma1", -0.1), ("gamma2", 1.5), ("a3", float("nan")), ("A2", float("inf")), ("k2", "3"),
])
def test_invalid_params_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        QuadTankParams(**{field: value})


def test_params_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.A1 = 1.0


def test_derivatives_match_section_three_a():
    rng = np.random.default_rng(0)
    for _ in range(50):
        h = rng.uniform(0, 25, 4)
        v = rng.uniform(0, 6, 2)
        np.testing.assert_allclose(plant.derivatives(h, v), hand_rates(h, v), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(plant.derivatives(h, v, NONMINIMUM_PHASE), hand_rates(h, v, NONMINIMUM_PHASE),
                                   rtol=1e-13, atol=1e-15)


def test_derivatives_broadcast_over_leading_axes():
    rng = np.random.default_rng(1)
    h = rng.uniform(0, 20, (3, 5, 4))
    v = rng.uniform(0, 6, (5, 2))
    out = plant.derivatives(h, v)
    assert out.shape == (3, 5, 4)
    np.testing.assert_allclose(out[2, 3], hand_rates(h[2, 3], v[3]), rtol=1e-13)


def test_negative_levels_count_as_empty_down_to_an_estimates_noise():
    h = np.array([-1.0, -0.5, -0.2, -0.01])  # estimates of empty tanks, within their noise
    v = np.array([1.0, 2.0])
    np.testing.assert_allclose(plant.derivatives(h, v), plant.derivatives(np.zeros(4), v))
    with pytest.raises(ValueError, match=r"^h: levels lie in \[-1, 1000\] cm, got -5 cm"):
        plant.derivatives([12.0, -5.0, 1.0, 1.0], v)  # no tank, and no estimate of one


@pytest.mark.parametrize("h,v,name", [
    ([np.nan, 1, 1, 1], [1, 1], "h"), ([1, 1, 1, 1], [np.inf, 1], "v"),
    ([1, 1, 1], [1, 1], "h"), ([1, 1, 1, 1], [1, 1, 1], "v"), ("abcd", [1, 1], "h"),
])
def test_derivatives_reject_bad_input(h, v, name):
    with pytest.raises(ValueError, match=f"^{name} "):
        plant.derivatives(h, v)


def _checked_rk4(h, v, dt, params, substeps=None):
    """RK4 written with the public, checked derivatives() call at every stage: what rk4() computes."""
    n = plant.substep_count(dt, substeps)
    s, x = dt / n, np.asarray(h, float)
    for _ in range(n):
        k1 = plant.derivatives(x, v, params)
        k2 = plant.derivatives(x + s / 2 * k1, v, params)
        k3 = plant.derivatives(x + s / 2 * k2, v, params)
        k4 = plant.derivatives(x + s * k3, v, params)
        x = np.maximum(x + s / 6 * (k1 + 2 * k2 + 2 * k3 + k4), 0.0)
        if params.height is not None:
            x = np.minimum(x, params.height)
    return x


@pytest.mark.parametrize("params", [MINIMUM_PHASE, NONMINIMUM_PHASE,
                                    dataclasses.replace(MINIMUM_PHASE, height=plant.RIG_HEIGHT)])
def test_numpy_rk4_is_the_checked_stage_by_stage_map_to_the_last_bit(params):
    """rk4() checks its arguments once, not at every stage, and gives the same bits, broadcasting as before."""
    rng = np.random.default_rng(5)
    for shape_h, shape_v in (((4,), (2,)), ((300, 4), (300, 2)), ((3, 5, 4), (2,)), ((4,), (7, 2)), ((6, 4), (1, 2))):
        h = rng.uniform(-1.0, 25.0, shape_h)
        h.flat[:3] = (0.0, 1e-7, 30.0)  # an empty tank, one inside the root's floor, one above the rim
        v = rng.uniform(0.0, 10.0, shape_v)
        for dt, substeps in ((0.2, None), (0.05, None), (0.2, 4), (1.0, None)):
            fast, checked = plant.rk4(h, v, dt, params, substeps), _checked_rk4(h, v, dt, params, substeps)
            assert fast.shape == checked.shape
            np.testing.assert_array_equal(fast, checked)


def test_numpy_rk4_rejects_what_its_stages_would_and_an_overflow_on_the_way():
    with pytest.raises(ValueError, match="^h "):
        plant.rk4([np.nan, 1, 1, 1], [1, 1], 0.2)
    with pytest.raises(ValueError, match="^v: pump voltages cannot be negative"):
        plant.rk4([1, 1, 1, 1], [-1, 1], 0.2)
    with pytest.raises(ValueError, match="^v: pump voltages are at most 10 V"):
        plant.rk4([1, 1, 1, 1], [1e308, 1e308], 0.2)
    # a pump whose flow overflows: a stage meets inf, as the checked steps always said
    huge = dataclasses.replace(plant.MINIMUM_PHASE, k1=1e308)
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(ValueError, match="^h must be finite"):
        plant.rk4([1, 1, 1, 1], [10.0, 10.0], 0.2, huge)


def test_casadi_and_torch_backends_share_the_definition():
    rng = np.random.default_rng(2)
    h = rng.uniform(0, 20, (20, 4))
    v = rng.uniform(0, 6, (20, 2))
    ref = plant.derivatives(h, v)
    hs, vs = ca.SX.sym("h", 4), ca.SX.sym("v", 2)
    f = ca.Function("f", [hs, vs], [plant.derivatives(hs, vs)])
    hm, vm = ca.MX.sym("h", 4), ca.MX.sym("v", 2)
    fm = ca.Function("f", [hm, vm], [plant.derivatives(hm, vm)])
    for k in range(20):
        np.testing.assert_allclose(np.array(f(h[k], v[k])).ravel(), ref[k], rtol=1e-14)
        np.testing.assert_allclose(np.array(fm(h[k], v[k])).ravel(), ref[k], rtol=1e-14)
    out = plant.derivatives(torch.tensor(h), torch.tensor(v))
    assert isinstance(out, torch.Tensor) and out.shape == (20, 4)
    np.testing.assert_allclose(out.numpy(), ref, rtol=1e-14)


def test_torch_backend_is_differentiable():
    h = torch.tensor([[10.0, 12.0, 2.0, 1.5]], dtype=torch.float64, requires_grad=True)
    v = torch.tensor([[3.0, 3.0]], dtype=torch.float64)
    plant.derivatives(h, v).sum().backward()
    lin = plant.linearize(h.detach().numpy()[0], v.numpy()[0])
    np.testing.assert_allclose(h.grad.numpy()[0], lin.A.sum(axis=0), rtol=1e-12)


def test_steady_state_is_an_equilibrium():
    for params in (MINIMUM_PHASE, NONMINIMUM_PHASE):
        for v in ([3.0, 3.0], [1.0, 5.0], [6.0, 0.5]):
            hs = plant.steady_state(v, params)
            assert np.abs(plant.derivatives(hs, v, params)).max() < 1e-12


def test_johansson_operating_points_are_nearly_steady():
    # Johansson (2000) rounds his operating levels; they hold to about 2%.
    for op, params in ((P_MINUS, MINIMUM_PHASE), (P_PLUS, NONMINIMUM_PHASE)):
        np.testing.assert_allclose(plant.steady_state(op.v, params), op.h, rtol=0.13)
        np.testing.assert_allclose(plant.steady_state(op.v, params)[:2], op.h[:2], rtol=0.03)


def test_voltages_for_levels_invert_the_steady_state():
    for params in (MINIMUM_PHASE, NONMINIMUM_PHASE):
        for h1, h2 in ((12.0, 16.0), (15.0, 14.0), (10.0, 10.0)):
            v = plant.voltages_for_levels(h1, h2, params)
            np.testing.assert_allclose(plant.steady_state(v, params)[:2], [h1, h2], rtol=1e-12)


def test_voltages_for_levels_errors():
    with pytest.raises(ValueError, match="h1"):
        plant.voltages_for_levels(-1.0, 10.0)
    with pytest.raises(ValueError, match="h2"):
        plant.voltages_for_levels(10.0, np.nan)
    with pytest.raises(ValueError, match="gamma1 \\+ gamma2 = 1"):
        plant.voltages_for_levels(10.0, 10.0, QuadTankParams(gamma1=0.5, gamma2=0.5))
    with pytest.raises(ValueError, match="negative voltage"):
        plant.voltages_for_levels(1.0, 25.0)  # h2 far above h1 needs v1 < 0


def test_linearization_matches_finite_differences():
    h0, v0 = np.array(P_MINUS.h), np.array(P_MINUS.v)
    lin = plant.linearize(h0, v0)
    eps = 1e-6
    A_fd = np.column_stack([(plant.derivatives(h0 + eps * e, v0) - plant.derivatives(h0 - eps * e, v0)) / (2 * eps)
                            for e in np.eye(4)])
    B_fd = np.column_stack([(plant.derivatives(h0, v0 + eps * e) - plant.derivatives(h0, v0 - eps * e)) / (2 * eps)
                            for e in np.eye(2)])
    np.testing.assert_allclose(lin.A, A_fd, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(lin.B, B_fd, rtol=1e-7, atol=1e-10)


def test_linearization_matches_johansson_closed_form():
    h0 = np.array(P_MINUS.h)
    lin = plant.linearize(h0, P_MINUS.v)
    T = P.A / P.a * np.sqrt(2 * h0 / P.g)
    A = np.diag(-1 / T)
    A[0, 2] = P.A3 / (P.A1 * T[2])
    A[1, 3] = P.A4 / (P.A2 * T[3])
    np.testing.assert_allclose(lin.A, A, rtol=1e-12)
    np.testing.assert_allclose(T, [62, 90, 23, 30], rtol=0.04)  # Johansson's (rounded) time constants, P-


def test_discretised_linearization_is_zero_order_hold():
    lin = plant.linearize(P_MINUS.h, P_MINUS.v)
    dlin = plant.linearize(P_MINUS.h, P_MINUS.v, dt=0.2)
    # integrate the continuous linear model over one period with v held
    dx0, du = np.array([0.3, -0.2, 0.1, 0.05]), np.array([0.4, -0.3])
    # Johansson's rounded levels are not an equilibrium: the drift f0 must be carried
    assert np.abs(lin.f0).max() > 1e-3
    sol = solve_ivp(lambda t, x: lin.A @ x + lin.B @ du + lin.f0, (0, 0.2), dx0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(dlin.A @ dx0 + dlin.B @ du + dlin.d, sol.y[:, -1], atol=1e-12)
    h = np.array(P_MINUS.h) + dx0
    np.testing.assert_allclose(dlin.step(h, np.array(P_MINUS.v) + du), np.array(P_MINUS.h) + sol.y[:, -1], atol=1e-12)
    with pytest.raises(ValueError, match="dt"):
        lin.step(h, P_MINUS.v)


def test_discrete_linearization_is_first_order_accurate():
    """Away from equilibrium the affine model errs only to second order in the deviation."""
    F = plant.step_function(dt=0.2)
    dlin = plant.linearize(P_MINUS.h, P_MINUS.v, dt=0.2)
    errs = []
    for eps in (0.1, 0.05):
        h = np.array(P_MINUS.h) + eps * np.array([1.0, -1.0, 0.5, 0.5])
        v = np.array(P_MINUS.v) + eps * np.array([1.0, 1.0])
        errs.append(np.abs(dlin.step(h, v) - np.array(F(h, v)).ravel()).max())
    assert errs[0] < 1e-4 and 3.0 < errs[0] / errs[1] < 5.0  # quadratic: halving eps quarters the error


def test_mixed_backend_inputs():
    hs = ca.SX.sym("h", 4)
    expr = plant.derivatives(hs, [3.0, 3.0])
    f = ca.Function("f", [hs], [expr])
    np.testing.assert_allclose(np.array(f(P_MINUS.h)).ravel(), plant.derivatives(P_MINUS.h, P_MINUS.v), rtol=1e-12)
    out = plant.derivatives(torch.tensor(P_MINUS.h, dtype=torch.float64), np.array(P_MINUS.v))
    np.testing.assert_allclose(out.numpy(), plant.derivatives(P_MINUS.h, P_MINUS.v), rtol=1e-12)


def test_linearize_rejects_empty_tank():
    with pytest.raises(ValueError, match="h0"):
        plant.linearize([12.0, 12.0, 0.0, 1.0], [3.0, 3.0])


@pytest.mark.parametrize("params,op,minimum_phase", [
    (MINIMUM_PHASE, P_MINUS, True), (NONMINIMUM_PHASE, P_PLUS, False)])
def test_transmission_zeros_match_johansson(params, op, minimum_phase):
    lin = plant.linearize(op.h, op.v, params)
    z = plant.transmission_zeros(lin)
    assert z.size == 2
    np.testing.assert_allclose(z, plant.zeros_closed_form(op.h, params), rtol=1e-9)
    assert bool(np.all(z.real < 0)) is minimum_phase
    assert plant.is_minimum_phase(params) is minimum_phase
    # the transfer matrix loses rank at each zero
    for s in z:
        G = lin.C @ np.linalg.solve(s * np.eye(4) - lin.A, lin.B)
        assert abs(np.linalg.det(G)) < 1e-10 * np.abs(G).max() ** 2


def test_minimum_phase_test_follows_gamma_sum():
    for g1, g2 in ((0.7, 0.6), (0.43, 0.34), (0.9, 0.2), (0.2, 0.7)):
        params = QuadTankParams(gamma1=g1, gamma2=g2)
        h0 = plant.steady_state([3.0, 3.0], params)
        z = plant.transmission_zeros(plant.linearize(h0, [3.0, 3.0], params))
        assert plant.is_minimum_phase(params) == bool(np.all(z.real < 0)) == (g1 + g2 > 1)


def test_simulator_matches_solve_ivp_over_the_paper_excitation():
    """Simulator accuracy over the 5000 s excitation of Section V-B: within 1e-6 cm of rtol=1e-10."""
    data = dataset.generate()
    v = data.v[:-1]
    ref = np.empty_like(data.h_true)
    ref[0] = x = np.array(data.h_true[0])

    def rhs(t, h, v1, v2):
        return ode.balances(h, (v1, v2), P, np.sqrt, lambda x: np.maximum(x, 0.0))

    for k in range(v.shape[0]):
        x = solve_ivp(rhs, (0.0, data.dt), x, method="DOP853", rtol=1e-10, atol=1e-12, args=tuple(v[k])).y[:, -1]
        ref[k + 1] = x
    err = np.abs(data.h_true - ref).max()
    assert err < 1e-6, err
    assert data.h_true.min() >= 0.0
    assert data.h_true[:, 3].min() < 1e-3  # the record does drain a tank: the clip is exercised


def test_simulator_never_goes_negative_when_draining():
    # Below LEVEL_FLOOR (1 um) the outflow is linear, so the last micrometre
    # decays exponentially (time constant < 0.1 s) instead of in finite time.
    h = plant.simulate([0.5, 0.5, 0.5, 0.5], np.zeros((400, 2)), dt=0.5)
    assert h.min() >= 0.0
    assert np.all(h[-1] < 1e-12)


def test_outflow_root_is_exact_above_the_floor_and_has_a_finite_slope_at_an_empty_tank():
    """Section III-A: Torricelli outflow a sqrt(2 g h), regularised below LEVEL_FLOOR only."""
    p = plant.MINIMUM_PHASE
    for level in (plant.LEVEL_FLOOR, 1e-3, 0.5, 12.4, 30.0):
        rate = plant.derivatives([level, 0.0, 0.0, 0.0], [0.0, 0.0])[0]
        assert rate == pytest.approx(-p.a1 * np.sqrt(2 * p.g * level) / p.A1, rel=1e-12)
    assert plant.derivatives([0.0, 0.0, 0.0, 0.0], [0.0, 0.0])[0] == 0.0
    h = ca.SX.sym("h", 4)
    v = ca.SX.sym("v", 2)
    jac = ca.Function("jac_h", [h, v], [ca.jacobian(plant.derivatives(h, v), h)])
    J = np.array(jac([0.0, 0.0, 0.0, 0.0], [0.0, 0.0]))
    assert np.all(np.isfinite(J))
    # steepest outflow slope (a/A) sqrt(2g) / sqrt(h_f), about 11 per second, below the floor
    J = np.array(jac([1e-6, 0.0, 0.0, 0.0], [0.0, 0.0]))
    assert -J[0, 0] == pytest.approx(p.a1 / p.A1 * np.sqrt(2 * p.g / plant.LEVEL_FLOOR), rel=1e-9)
    # the sensitivities of one 0.2 s RK4 step stay bounded at an empty tank
    step = plant.step_function(p, 0.2)
    Js = np.array(ca.Function("jac_step", [h, v], [ca.jacobian(step(h, v), h)])([0.0, 0.0, 0.0, 0.0], [0.0, 0.0]))
    assert np.all(np.isfinite(Js)) and np.abs(Js).max() <= 1.0 + 1e-12


def test_simulator_input_checks():
    with pytest.raises(ValueError, match="h0"):
        plant.simulate([1.0, -1.0, 1.0, 1.0], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="v"):
        plant.simulate(P_MINUS.h, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="v"):
        plant.simulate(P_MINUS.h, np.full((3, 2), np.nan))
    with pytest.raises(ValueError, match="dt"):
        plant.simulate(P_MINUS.h, np.zeros((3, 2)), dt=0.0)
    with pytest.raises(ValueError, match="substeps"):
        plant.step_function(dt=0.1, substeps=0)


def test_step_function_is_one_simulator_step():
    F = plant.step_function(dt=0.2)
    v = np.array([[2.0, 4.0], [5.0, 1.0]])
    h = plant.simulate(P_MINUS.h, v, dt=0.2)
    x1 = np.array(F(P_MINUS.h, v[0])).ravel()
    np.testing.assert_allclose(x1, h[1], rtol=1e-14)
    np.testing.assert_allclose(np.array(F(x1, v[1])).ravel(), h[2], rtol=1e-14)


@pytest.mark.parametrize("params,op", [(MINIMUM_PHASE, P_MINUS), (NONMINIMUM_PHASE, P_PLUS)])
def test_relative_gain_equals_rga_of_dc_gain(params, op):
    hs = plant.steady_state(op.v, params)
    G0 = plant.dc_gain(plant.linearize(hs, op.v, params))
    # the dc gain is the slope of the steady-state map
    eps = 1e-6
    fd = np.column_stack([(plant.steady_state(np.add(op.v, eps * e), params)[:2]
                           - plant.steady_state(np.subtract(op.v, eps * e), params)[:2]) / (2 * eps) for e in np.eye(2)])
    np.testing.assert_allclose(G0, fd, rtol=1e-7)
    rga = G0 * np.linalg.inv(G0).T
    assert rga[0, 0] == pytest.approx(plant.relative_gain(params), rel=1e-12)


def test_a_tank_with_a_rim_spills_over_in_every_backend():
    import dataclasses

    import casadi as ca

    rig = dataclasses.replace(plant.MINIMUM_PHASE, height=plant.RIG_HEIGHT)
    h = plant.simulate([19.5, 19.8, 10.0, 10.0], np.tile([6.0, 6.0], (500, 1)), dt=0.2, params=rig)
    assert h[:, :2].max() == plant.RIG_HEIGHT and np.all(h <= plant.RIG_HEIGHT)
    free = plant.simulate([19.5, 19.8, 10.0, 10.0], np.tile([6.0, 6.0], (500, 1)), dt=0.2)
    assert free[:, :2].max() > 30.0
    x = ca.SX.sym("x", 4)
    step = ca.Function("f", [x], [plant.rk4(x, [6.0, 6.0], 0.2, rig)])
    assert np.allclose(np.asarray(step([19.99, 12.0, 5.0, 5.0])).ravel(),
                       plant.rk4(np.array([19.99, 12.0, 5.0, 5.0]), np.array([6.0, 6.0]), 0.2, rig))
    assert plant.rk4(np.array([12.0, 12.0, 5.0, 5.0]), np.array([3.0, 3.0]), 0.2, rig) == pytest.approx(
        plant.rk4(np.array([12.0, 12.0, 5.0, 5.0]), np.array([3.0, 3.0]), 0.2))  # below the rim nothing changes
    for bad in (0.0, -20.0, float("nan"), True):
        with pytest.raises(ValueError, match="height"):
            plant.QuadTankParams(height=bad)
    assert plant.MINIMUM_PHASE.height is None and plant.NONMINIMUM_PHASE.height is None


def test_a_plant_too_fast_for_the_integrator_is_refused_not_simulated_wrong():
    import dataclasses

    tiny = dataclasses.replace(plant.MINIMUM_PHASE, A1=0.001)
    for call in (lambda: plant.step_function(tiny, 0.2), lambda: plant.simulate([5.0] * 4, [[3.0, 3.0]], 0.2, tiny),
                 lambda: plant.simulate_reference([5.0] * 4, [[3.0, 3.0]], 0.2, tiny),
                 lambda: plant.rk4(np.full(4, 5.0), np.array([3.0, 3.0]), 0.2, tiny)):
        with pytest.raises(ValueError, match="params: tank 1 drains with a time constant of 0.000636 s"):
            call()
    # the guard weighs the plant against the substep: the nominal plant passes at 0.05 s, not at 10 s
    plant.check_integrable(plant.MINIMUM_PHASE, 0.05)
    with pytest.raises(ValueError, match="tank 1"):
        plant.check_integrable(plant.MINIMUM_PHASE, 10.0)


def test_the_analysis_of_both_settings_agrees_with_johansson():
    for params, point, mp in ((MINIMUM_PHASE, P_MINUS, True), (NONMINIMUM_PHASE, P_PLUS, False)):
        a = plant.analyse(params, point.v)
        np.testing.assert_allclose(plant.derivatives(a.h, point.v, params), 0.0, atol=1e-10)  # a steady state
        np.testing.assert_allclose(np.sort(a.zeros.real), np.sort(a.zeros_closed_form.real), rtol=1e-8)
        assert a.minimum_phase is mp and bool(np.all(a.zeros.real < 0)) is mp
        assert np.all(a.time_constants > 0) and a.relative_gain == pytest.approx(plant.relative_gain(params))
    with pytest.raises(ValueError, match="v"):
        plant.analyse(MINIMUM_PHASE, (3.0, float("nan")))


def test_step_responses_start_at_rest_and_the_linearisation_follows_a_small_step():
    t, nonlinear, linearised = plant.step_responses(dt=1.0, n=300)
    assert t.shape == (301,) and set(nonlinear) == set(linearised) == {"minimum phase", "non-minimum phase"}
    for name in nonlinear:
        np.testing.assert_allclose(nonlinear[name][0], 0.0, atol=1e-9)
        assert nonlinear[name][-1, 0] > 0.1  # pump 1 fills tank 1
        assert np.abs(nonlinear[name] - linearised[name]).max() < 0.1 * np.abs(nonlinear[name]).max()
    with pytest.raises(ValueError, match="dt"):
        plant.step_responses(dt=0.0)


def test_reference_integrates_the_same_balances_as_derivatives():
    """The reference's float path is derivatives() to the bit, and it checks its inputs once, up front."""
    rng = np.random.default_rng(3)
    v = rng.uniform(0.0, 6.0, size=(20, 2))
    h0 = np.array([12.4, 12.7, 0.0, 1.4])  # an empty tank: the floor of the root is on the path
    got = plant.simulate_reference(h0, v, dt=0.05, progress=False)
    expected = [h0]
    for v_k in v:
        sol = solve_ivp(lambda t, h, a, b: plant.derivatives(h, [a, b]), (0.0, 0.05), expected[-1], method="DOP853",
                        rtol=1e-10, atol=1e-12, args=tuple(v_k))
        expected.append(sol.y[:, -1])
    np.testing.assert_array_equal(got, np.array(expected))
    assert np.abs(got - plant.simulate(h0, v, dt=0.05)).max() < 1e-6
    with pytest.raises(ValueError, match="^v: pump voltages cannot be negative"):
        plant.simulate_reference(h0, [[3.0, -1.0]], progress=False)
    with pytest.raises(ValueError, match="^v"):
        plant.simulate_reference(h0, [[3.0, np.nan]], progress=False)
