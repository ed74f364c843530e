"""The decentralised PI baseline and its tuning (quadtank.controllers.pid)."""


import dataclasses

import numpy as np
import pytest

from quadtank import plant
from quadtank.controllers import pid
from quadtank.data import references
from quadtank.loop import simulator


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



def test_the_pairing_follows_the_sign_of_the_relative_gain():
    assert pid.pairing_for(plant.MINIMUM_PHASE) == "diagonal"
    assert pid.pairing_for(plant.NONMINIMUM_PHASE) == "crossed"
    assert pid.book_gains(plant.MINIMUM_PHASE) == pid.imc_tuning(pid.BOOK_TAU_C)
    assert pid.book_gains(plant.NONMINIMUM_PHASE).pairing == "crossed"
    with pytest.raises(ValueError, match="pairing"):
        pid.PIDGains(kp=(1.0, 1.0), ti=(1.0, 1.0), pairing="anti")
    with pytest.raises(ValueError, match="pairing"):
        pid.imc_tuning(10.0, pairing="anti")


def test_the_crossed_tuning_is_simc_on_the_half_rule_model():
    P = plant.NONMINIMUM_PHASE
    h0, v0 = plant.P_PLUS.h, plant.P_PLUS.v
    lin = plant.linearize(h0, v0, P)
    T = -1.0 / np.diag(lin.A)
    gains = pid.imc_tuning(30.0, h0, v0, P, "crossed")
    # h1 <- v2 through tank 3: gain B31 A13 T1 T3, lag T1 + T3/2, delay T3/2
    g1 = lin.B[2, 1] * lin.A[0, 2] * T[0] * T[2]
    lag1, theta1 = T[0] + T[2] / 2, T[2] / 2
    assert gains.kp[0] == pytest.approx(lag1 / (g1 * (30.0 + theta1)))
    assert gains.ti[0] == pytest.approx(min(lag1, 4 * (30.0 + theta1)))
    # the crossed loop's steady-state gain is the transfer matrix's off-diagonal entry
    assert g1 == pytest.approx(plant.dc_gain(lin)[0, 1], rel=1e-9)


def test_a_crossed_dpid_moves_the_other_pump():
    gains = pid.PIDGains(kp=(1.0, 2.0), ti=(100.0, 100.0), pairing="crossed")
    ctrl = pid.DecentralizedPID(gains, dt=0.2)
    ctrl.step([12.0, 12.0, 4.0, 4.0], [3.0, 3.0], [12.0, 12.0])  # no error yet
    u = ctrl.step([11.9, 12.0, 4.0, 4.0], [3.0, 3.0], [12.0, 12.0])  # h1 drops: its loop drives pump 2
    assert u[0] == 3.0 and u[1] > 3.0


def test_the_crossed_dpid_holds_the_nonminimum_phase_plant_where_the_diagonal_one_fails():
    P = plant.NONMINIMUM_PHASE
    h0 = tuple(plant.steady_state(plant.P_PLUS.v, P))
    loop = simulator.LoopConfig(duration=1200.0, h0=h0, u0=plant.P_PLUS.v, sigma_y=0.0, sigma_u=0.0)
    ref = references.Steps(levels=((12.0, 14.0),), hold=1200.0)
    runs = {pairing: simulator.run(pid.DecentralizedPID(pid.imc_tuning(35.0, plant.P_PLUS.h, plant.P_PLUS.v, P, pairing)),
                                   ref, loop, truth=simulator.SimulatedPlant(P), progress=False)
            for pairing in ("crossed", "diagonal")}
    error = {k: float(np.abs(r.r[-250:, :2] - r.h[-250:, :2]).mean()) for k, r in runs.items()}
    assert error["crossed"] < 0.05 < 1.0 < error["diagonal"]


@pytest.mark.parametrize("gains, params, estimator", [
    (pid.book_gains(plant.MINIMUM_PHASE), plant.MINIMUM_PHASE, "ekf"),
    (pid.PIDGains(kp=(3.0, 2.5), ti=(30.0, 40.0), td=(2.0, 1.0)), plant.MINIMUM_PHASE, "random_walk"),
    (pid.book_gains(plant.NONMINIMUM_PHASE), plant.NONMINIMUM_PHASE, "ekf_disturbance"),
])
def test_the_fused_dpid_logs_what_the_general_loop_logs(gains, params, estimator, tmp_path, monkeypatch):
    """Its policy is the same law, in the same order: every logged series agrees to 1e-12, a plant change included."""
    monkeypatch.setenv("QUADTANK_CACHE", str(tmp_path))
    loop = simulator.LoopConfig(duration=120.0, estimator=estimator)
    change = simulator.PlantChange(60.0, dataclasses.replace(params, k1=0.9 * params.k1))
    truth = simulator.SimulatedPlant(params, change=change)
    runs = [simulator.run(pid.DecentralizedPID(gains), references.step_cascade, loop, seed=4, truth=truth, fused=fused,
                          progress=False) for fused in (False, True)]
    for series in ("h", "y", "h_est", "u", "v"):
        np.testing.assert_allclose(getattr(runs[1], series), getattr(runs[0], series), rtol=0, atol=1e-12)
    assert runs[0].success.all() and runs[1].success.all()
    assert np.ptp(runs[1].u, axis=0).min() > 0.1  # the loops moved the pumps


def test_the_fused_dpid_carries_its_state_back():
    """After a fused run the controller holds the last error, levels and derivative term, as after a general one."""
    ends = []
    for fused in (False, True):
        ctrl = pid.DecentralizedPID(pid.PIDGains(kp=(3.0, 2.5), ti=(30.0, 40.0), td=(2.0, 1.0)))
        simulator.run(ctrl, references.step_cascade, simulator.LoopConfig(duration=20.0), seed=1, fused=fused,
                      progress=False)
        ends.append(ctrl.step([12.0, 12.5, 1.8, 1.4], [3.0, 3.0], [13.0, 12.0]))
    np.testing.assert_allclose(ends[1], ends[0], rtol=0, atol=1e-12)


def test_the_dpid_policy_holds_the_last_input_on_a_non_finite_estimate():
    ctrl = pid.DecentralizedPID()
    policy = ctrl.policy(2)
    memory = np.array([0.1, -0.2, 12.0, 12.5, 0.0, 0.0, 1.0])
    out = np.asarray(policy.function(np.concatenate([[np.nan, 12.5, 1.8, 1.4], [3.0, 2.5], [13.0, 12.0], memory]))).ravel()
    assert out[:2].tolist() == [3.0, 2.5] and policy.status[int(out[2])] != "ok"
    np.testing.assert_array_equal(out[3:], memory)
    assert ctrl.policy(1) is None  # a reference sample without both set-points: the general path
