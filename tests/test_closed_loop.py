"""Closed loop of Sections V-F/V-G, the DPID baseline and the references (Table V's metrics)."""

import json
import os

import numpy as np
import pytest

from quadtank import closed_loop, estimation, models, nmpc, pid, plant, references
from quadtank.__main__ import main

SHORT = closed_loop.LoopConfig(duration=120.0)


@pytest.fixture(scope="module")
def fitted():
    u0 = np.array(plant.P_MINUS.v)
    return {"oracle": models.PlantModel(dt=0.2, substeps=4),
            "linearization": models.LinearizedModel(plant.linearize(plant.steady_state(u0), u0, dt=0.2))}


# ----- references ---------------------------------------------------------------
def test_step_cascade_is_section_v_g():
    t = np.arange(5) * 200.0 + 100.0
    np.testing.assert_array_equal(references.step_cascade(t)[:, 0], [12, 15, 10, 14, 16])
    np.testing.assert_array_equal(references.step_cascade(t)[:, 1], [16, 14, 10, 15, 12])
    np.testing.assert_array_equal(references.step_cascade([199.9, 200.0])[:, 0], [12, 15])


def test_sinusoid_is_section_v_g():
    t = np.linspace(0, 1500, 7)
    np.testing.assert_allclose(references.sinusoid(t), np.column_stack([12 + 3 * np.sin(2 * np.pi * t / 400)] * 2))


def test_references_are_checked():
    with pytest.raises(ValueError, match="levels"):
        references.Steps(levels=(12.0, 13.0))
    with pytest.raises(ValueError, match="period"):
        references.Sinusoid(period=0.0)
    with pytest.raises(ValueError, match="scenario"):
        references.scenario("ramp")
    with pytest.raises(ValueError, match="shape"):
        references.evaluate(lambda t: np.zeros((len(t), 3)), np.arange(4.0))
    with pytest.raises(ValueError, match="finite"):
        references.evaluate(lambda t: np.full((len(t), 2), np.nan), np.arange(4.0))


# ----- estimators -----------------------------------------------------------------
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
        closed_loop.LoopConfig(estimator="ukf")


# ----- DPID ------------------------------------------------------------------------
def test_imc_tuning_follows_the_linearised_diagonal():
    lin = plant.linearize(plant.P_MINUS.h, plant.P_MINUS.v)
    T = -1 / np.diag(lin.A)[:2]
    g = np.array([lin.B[0, 0], lin.B[1, 1]]) * T
    gains = pid.imc_tuning(10.0)
    np.testing.assert_allclose(gains.kp, T / (g * 10.0))
    np.testing.assert_allclose(gains.ti, np.minimum(T, 40.0))


def test_pid_respects_bounds_and_slew_and_does_not_wind_up():
    ctrl = pid.DecentralizedPID(pid.imc_tuning(5.0), dt=0.2)
    h = np.array([5.0, 5.0, 1.0, 1.0])
    u = np.array([3.0, 3.0])
    for _ in range(500):  # a far set-point: the inputs saturate at 6 V
        new = ctrl.step(h, u, [20.0, 20.0])
        assert np.all(np.abs(new - u) <= 0.5 + 1e-12) and np.all((new >= 0) & (new <= 6))
        u = new
    np.testing.assert_array_equal(u, [6.0, 6.0])
    # the error changes sign: a wound-up integrator would hold the input at 6 V; velocity form leaves at once
    u_next = ctrl.step(np.array([21.0, 21.0, 1.0, 1.0]), u, [20.0, 20.0])
    assert np.all(u_next < 6.0)


def test_pid_checks_its_gains():
    with pytest.raises(ValueError, match="kp"):
        pid.PIDGains(kp=(1.0,), ti=(1.0, 1.0))
    with pytest.raises(ValueError, match="positive"):
        pid.PIDGains(kp=(1.0, -1.0), ti=(1.0, 1.0))
    with pytest.raises(ValueError, match="tau_c"):
        pid.imc_tuning(0.0)


# ----- closed loop -----------------------------------------------------------------
def test_same_seed_same_run_and_common_noise_across_controllers(fitted):
    a = closed_loop.run(closed_loop.make_controller("linearization", fitted), references.sinusoid, SHORT, seed=7)
    b = closed_loop.run(closed_loop.make_controller("linearization", fitted), references.sinusoid, SHORT, seed=7)
    np.testing.assert_array_equal(a.h, b.h)
    np.testing.assert_array_equal(a.u, b.u)
    c = closed_loop.run(closed_loop.make_controller("dpid"), references.sinusoid, SHORT, seed=7)
    # the same sensor and actuator noise reach both controllers
    both = (a.y > 0) & (c.y > 0)
    np.testing.assert_allclose((a.y - a.h)[both], (c.y - c.h)[both], atol=1e-12)
    inside = (a.v > 0) & (a.v < 6) & (c.v > 0) & (c.v < 6)
    np.testing.assert_allclose((a.v - a.u)[inside], (c.v - c.u)[inside], atol=1e-12)
    d = closed_loop.run(closed_loop.make_controller("linearization", fitted), references.sinusoid, SHORT, seed=8)
    assert not np.array_equal(a.h, d.h)


@pytest.mark.parametrize("name", ["oracle", "linearization", "dpid"])
def test_every_constraint_holds_at_every_step(fitted, name):
    res = closed_loop.run(closed_loop.make_controller(name, fitted), references.step_cascade,
                          closed_loop.LoopConfig(duration=300.0), seed=1)
    assert res.steps == 1500
    assert np.all(res.u >= 0.0) and np.all(res.u <= 6.0)
    assert np.all(np.abs(np.diff(res.u, axis=0)) <= 0.5 + 1e-12)
    assert np.abs(res.u[0] - np.array(plant.P_MINUS.v)).max() <= 0.5 + 1e-12
    assert closed_loop.constraint_violation(res) == {"bounds": 0.0, "slew": pytest.approx(0.0, abs=1e-12)}
    assert res.failures == 0


def test_nmpc_tracks_the_step_cascade_far_better_than_dpid(fitted):
    """Section V-H on 600 s of the cascade: the NMPC (true model) beats the decentralised PI."""
    cfg = closed_loop.LoopConfig(duration=600.0)
    mpc = closed_loop.performance(closed_loop.run(closed_loop.make_controller("oracle", fitted),
                                                  references.step_cascade, cfg, seed=3))
    dpid = closed_loop.performance(closed_loop.run(closed_loop.make_controller("dpid"), references.step_cascade,
                                                   cfg, seed=3))
    assert mpc["rmse"] < 0.8 * dpid["rmse"]
    assert mpc["rmse"] < 0.6  # slew-limited steps of 2-5 cm cannot be tracked much better


def test_forced_solver_failures_never_crash_the_loop_and_are_counted(fitted):
    ctrl = closed_loop.make_controller("oracle", fitted)

    class Failing:
        def call(self, args):
            raise RuntimeError("forced failure")

        def stats(self):
            return {}

    ctrl.mpc._packed = Failing()
    res = closed_loop.run(ctrl, references.step_cascade, closed_loop.LoopConfig(duration=20.0), seed=0)
    assert res.failures == res.steps == 100
    assert closed_loop.performance(res)["solver_failures"] == 100
    # the fallback holds the last input: within bounds and the slew limit, every step
    np.testing.assert_allclose(res.u, np.tile(plant.P_MINUS.v, (100, 1)))
    assert set(res.status) == {"forced failure"}


def test_performance_uses_table_v_arithmetic():
    n = 100
    t = 0.2 * np.arange(n)
    r = np.column_stack([np.where(t < 10, 10.0, 16.0), np.full(n, 12.0)])
    h = np.zeros((n, 4))
    h[:, :2] = r + np.column_stack([np.full(n, 0.3), np.full(n, -0.4)])
    res = closed_loop.ClosedLoopResult(t, r, h, h, h, np.ones((n, 2)), np.ones((n, 2)), np.full(n, 1e-3),
                                       np.ones(n, bool), np.array(["ok"] * n), wall_time=0.5)
    perf = closed_loop.performance(res)
    rmse = np.sqrt((0.09 + 0.16) / 2)
    assert perf["rmse"] == pytest.approx(rmse)
    assert perf["nrmse"] == pytest.approx(rmse / 6.0)  # Table V: 0.4403 / 6 = 0.0734
    assert perf["ise"] == pytest.approx(n * (0.09 + 0.16) * 0.2)
    assert perf["rtf"] == pytest.approx(n * 0.2 / 0.5)
    assert perf["solve_time_median_ms"] == pytest.approx(1.0)
    assert (perf["solver_failures"], perf["steps"]) == (0, 100)


def test_loop_checks_its_inputs(fitted):
    with pytest.raises(ValueError, match="duration"):
        closed_loop.LoopConfig(duration=-1.0)
    with pytest.raises(ValueError, match="h0"):
        closed_loop.LoopConfig(h0=(1.0, np.nan, 1.0, 1.0))
    with pytest.raises(ValueError, match="controller"):
        closed_loop.make_controller("mpc", fitted)
    with pytest.raises(ValueError, match="models"):
        closed_loop.make_controller("pinn", fitted)
    with pytest.raises(ValueError, match="dt"):
        closed_loop.run(closed_loop.make_controller("dpid", dt=0.5), references.sinusoid, SHORT)


def test_results_are_saved_atomically_and_load_without_pickles(tmp_path, fitted):
    res = closed_loop.run(closed_loop.make_controller("dpid"), references.sinusoid, SHORT, seed=2, scenario="sine")
    path = tmp_path / "run.npz"
    closed_loop.save(res, path)
    assert sorted(os.listdir(tmp_path)) == ["run.npz"]
    back = closed_loop.load(path)
    np.testing.assert_array_equal(back.h, res.h)
    np.testing.assert_array_equal(back.status, res.status)
    assert (back.controller, back.scenario, back.seed) == ("dpid", "sine", 2)
    assert closed_loop.performance(back) == closed_loop.performance(res)
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not a quadtank"):
        closed_loop.load(tmp_path / "other.npz")


def test_objective_and_dpid_sweep_prefer_the_tighter_loop():
    sweep = closed_loop.tune_dpid(tau_c=(1.0, 20.0), seeds=(1000,), config=closed_loop.LoopConfig(duration=400.0))
    assert sweep["best"] == 1.0
    assert sweep["objective"][0] < sweep["objective"][1] and sweep["rmse"][0] < sweep["rmse"][1]


def test_cli_control_prints_table_v_metrics(capsys):
    assert main(["control", "--controller", "dpid", "--scenario", "steps", "--duration", "100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("rmse", "nrmse", "ise", "rtf", "solve_time_median_ms", "solver_failures", "steps"):
        assert key in out
    assert out["steps"] == 500 and out["solver_failures"] == 0
    assert main(["control", "--controller", "dpid", "--scenario", "sine", "--duration", "-5", "--json"]) == 2


def test_cli_control_with_an_identified_model_in_fast_mode(capsys, tmp_path, monkeypatch):
    """The whole path: fast record, Optuna-tuned Koopman settings, fit, NMPC, closed loop, saved run."""
    from quadtank import cache

    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "cache"))
    path = tmp_path / "run.npz"
    assert main(["control", "--controller", "bilinear_koopman", "--scenario", "sine", "--fast", "--json",
                 "--save", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["steps"] == 300 and out["solver_failures"] == 0 and out["mode"] == "rti"
    assert out["constraint_violation"]["bounds"] == 0.0 and out["constraint_violation"]["slew"] <= 1e-12
    res = closed_loop.load(path)
    assert closed_loop.performance(res)["rmse"] == pytest.approx(out["rmse"])
