"""The closed loop of Sections V-F/V-G (quadtank.simulator)."""


import numpy as np
import pytest

from quadtank import controllers, plant, references, results, simulator

SHORT = simulator.LoopConfig(duration=120.0)


# ----- closed loop -----------------------------------------------------------------
def test_same_seed_same_run_and_common_noise_across_controllers(fitted):
    a = simulator.run(controllers.make_controller("linearization", fitted), references.sinusoid, SHORT, seed=7)
    b = simulator.run(controllers.make_controller("linearization", fitted), references.sinusoid, SHORT, seed=7)
    np.testing.assert_array_equal(a.h, b.h)
    np.testing.assert_array_equal(a.u, b.u)
    c = simulator.run(controllers.make_controller("dpid"), references.sinusoid, SHORT, seed=7)
    # the same sensor and actuator noise reach both controllers
    both = (a.y > 0) & (c.y > 0)
    np.testing.assert_allclose((a.y - a.h)[both], (c.y - c.h)[both], atol=1e-12)
    inside = (a.v > 0) & (a.v < 6) & (c.v > 0) & (c.v < 6)
    np.testing.assert_allclose((a.v - a.u)[inside], (c.v - c.u)[inside], atol=1e-12)
    d = simulator.run(controllers.make_controller("linearization", fitted), references.sinusoid, SHORT, seed=8)
    assert not np.array_equal(a.h, d.h)



@pytest.mark.parametrize("name", ["oracle", "linearization", "dpid"])
def test_every_constraint_holds_at_every_step(fitted, name):
    res = simulator.run(controllers.make_controller(name, fitted), references.step_cascade,
                          simulator.LoopConfig(duration=300.0), seed=1)
    assert res.steps == 1500
    assert np.all(res.u >= 0.0) and np.all(res.u <= 6.0)
    assert np.all(np.abs(np.diff(res.u, axis=0)) <= 0.5 + 1e-12)
    assert np.abs(res.u[0] - np.array(plant.P_MINUS.v)).max() <= 0.5 + 1e-12
    assert results.constraint_violation(res) == {"bounds": 0.0, "slew": pytest.approx(0.0, abs=1e-12)}
    assert res.failures == 0



def test_nmpc_tracks_the_step_cascade_far_better_than_dpid(fitted):
    """Section V-H on 600 s of the cascade: the NMPC (true model) beats the decentralised PI."""
    cfg = simulator.LoopConfig(duration=600.0)
    mpc = results.performance(simulator.run(controllers.make_controller("oracle", fitted),
                                                  references.step_cascade, cfg, seed=3))
    dpid = results.performance(simulator.run(controllers.make_controller("dpid"), references.step_cascade,
                                                   cfg, seed=3))
    assert mpc["rmse"] < 0.8 * dpid["rmse"]
    assert mpc["rmse"] < 0.6  # slew-limited steps of 2-5 cm cannot be tracked much better



def test_forced_solver_failures_never_crash_the_loop_and_are_counted(fitted):
    ctrl = controllers.make_controller("oracle", fitted)

    class Failing:
        def call(self, args):
            raise RuntimeError("forced failure")

        def stats(self):
            return {}

    ctrl.mpc._packed = Failing()
    res = simulator.run(ctrl, references.step_cascade, simulator.LoopConfig(duration=20.0), seed=0)
    assert res.failures == res.steps == 100
    assert results.performance(res)["solver_failures"] == 100
    # the fallback holds the last input: within bounds and the slew limit, every step
    np.testing.assert_allclose(res.u, np.tile(plant.P_MINUS.v, (100, 1)))
    assert set(res.status) == {"forced failure"}



def test_loop_checks_its_inputs(fitted):
    with pytest.raises(ValueError, match="duration"):
        simulator.LoopConfig(duration=-1.0)
    with pytest.raises(ValueError, match="h0"):
        simulator.LoopConfig(h0=(1.0, np.nan, 1.0, 1.0))
    with pytest.raises(ValueError, match="controller"):
        controllers.make_controller("mpc", fitted)
    with pytest.raises(ValueError, match="models"):
        controllers.make_controller("pinn", fitted)
    with pytest.raises(ValueError, match="dt"):
        simulator.run(controllers.make_controller("dpid", dt=0.5), references.sinusoid, SHORT)
