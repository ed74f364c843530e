"""The decentralised PI baseline and its tuning (quadtank.pid)."""


import numpy as np
import pytest

from quadtank import pid, plant, simulator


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



def test_objective_and_dpid_sweep_prefer_the_tighter_loop():
    sweep = pid.tune_dpid(tau_c=(1.0, 20.0), seeds=(1000,), config=simulator.LoopConfig(duration=400.0))
    assert sweep["best"] == 1.0
    assert sweep["objective"][0] < sweep["objective"][1] and sweep["rmse"][0] < sweep["rmse"][1]
