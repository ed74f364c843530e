"""The closed loop of Sections V-F/V-G (quadtank.loop.simulator)."""


import casadi as ca
import numpy as np
import pytest

from quadtank import controllers, models, nmpc, plant
from quadtank.data import references
from quadtank.loop import results, simulator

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
    ctrl = controllers.make_controller("oracle", fitted, nmpc.NMPCConfig(rti="sqpmethod"))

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


# ----- the fused loop ----------------------------------------------------------------
STEPS = references.Steps(levels=((20.0, 6.0), (6.0, 20.0), (14.0, 13.0), (9.0, 9.0)), hold=40.0)


@pytest.mark.parametrize("estimator", ["ekf", "random_walk", "none"])
@pytest.mark.parametrize("control_horizon", [1, 2])
def test_the_fused_loop_logs_exactly_what_the_general_loop_logs(fitted, estimator, control_horizon):
    """One CasADi call per sample computes the same numbers as one Python call per role, bit for bit."""
    cfg = simulator.LoopConfig(duration=160.0, estimator=estimator)
    mpc = nmpc.NMPCConfig(control_horizon=control_horizon)
    fused = simulator.run(controllers.make_controller("linearization", fitted, mpc), STEPS, cfg, seed=4)
    general = simulator.run(controllers.make_controller("linearization", fitted, mpc), STEPS, cfg, seed=4,
                            fused=False)
    for name in ("h", "y", "h_est", "u", "v", "success", "status", "r", "t"):
        np.testing.assert_array_equal(getattr(fused, name), getattr(general, name), err_msg=name)
    # the steps drive the pumps to their bounds and their slew limit: the checks were exercised
    assert np.any(fused.u == 0.0) or np.any(fused.u == 6.0)
    assert np.any(np.isclose(np.abs(np.diff(fused.u, axis=0)), 0.5))


def test_the_fused_loop_matches_the_sqpmethod_reference(fitted):
    cfg = simulator.LoopConfig(duration=160.0)
    fast = simulator.run(controllers.make_controller("oracle", fitted), STEPS, cfg, seed=2)
    ref = simulator.run(controllers.make_controller("oracle", fitted, nmpc.NMPCConfig(rti="sqpmethod")), STEPS, cfg,
                        seed=2)
    np.testing.assert_allclose(fast.u, ref.u, atol=1e-9)
    np.testing.assert_allclose(fast.h, ref.h, atol=1e-9)
    assert fast.failures == ref.failures == 0


def test_the_fused_loop_continues_the_controllers_plan(fitted):
    """After a fused run the NMPC holds the plan of the last sample, as after the general loop."""
    cfg = simulator.LoopConfig(duration=20.0)
    a = controllers.make_controller("linearization", fitted, nmpc.NMPCConfig(control_horizon=2))
    b = controllers.make_controller("linearization", fitted, nmpc.NMPCConfig(control_horizon=2))
    simulator.run(a, references.sinusoid, cfg, seed=1)
    simulator.run(b, references.sinusoid, cfg, seed=1, fused=False)
    np.testing.assert_array_equal(a.mpc.plan, b.mpc.plan)


class _NaNAbove(models.Model):
    """The plant, with a NaN prediction once pump 1 runs above 3.3 V: the NMPC's plan turns non-finite there."""

    name = "nan_above"
    dt = 0.2
    compiled_graph = "MX"  # compiled in seconds, as the oracle is: written out as scalars it takes most of a minute

    def step(self, z, u):
        return np.asarray(z, float)

    def casadi_step(self, z, u):
        return plant.step_function(dt=0.2, substeps=4)(z, u) + 1e-9 * ca.sqrt(3.3 - u[0])


def test_a_non_finite_plan_in_the_fused_loop_is_counted_and_never_reaches_the_plant():
    ctrl = controllers.NMPCController(nmpc.NMPC(_NaNAbove()))
    res = simulator.run(ctrl, references.sinusoid, simulator.LoopConfig(duration=40.0), seed=0)
    assert res.failures > 0 and res.failures < res.steps  # fine until the first move above 3.3 V
    assert set(res.status[~res.success]) == {"non-finite plan"}
    assert np.all(np.isfinite(res.u)) and np.all(np.isfinite(res.h))
    assert results.constraint_violation(res) == {"bounds": 0.0, "slew": pytest.approx(0.0, abs=1e-12)}
    general = simulator.run(controllers.NMPCController(nmpc.NMPC(_NaNAbove())), references.sinusoid,
                            simulator.LoopConfig(duration=40.0), seed=0, fused=False)
    np.testing.assert_array_equal(res.u, general.u)
    np.testing.assert_array_equal(res.success, general.success)


def test_a_python_controller_takes_the_general_path(fitted):
    """A controller without a CasADi policy (the DPID, a student's own) runs as before."""
    res = simulator.run(controllers.make_controller("dpid"), STEPS, simulator.LoopConfig(duration=60.0), seed=0)
    general = simulator.run(controllers.make_controller("dpid"), STEPS, simulator.LoopConfig(duration=60.0), seed=0,
                            fused=False)
    np.testing.assert_array_equal(res.u, general.u)


class _Raising(ca.Callback):
    """A CasADi callback that holds the last input, and raises while the estimate of tank 1 is above 12.5 cm."""

    def __init__(self, size):
        ca.Callback.__init__(self)
        self.size = size
        self.construct("raising", {})

    def get_n_in(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.size, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(3, 1)

    def eval(self, arg):
        a = np.asarray(arg[0]).ravel()
        if a[0] > 12.5:
            raise RuntimeError("forced by the test")
        return [np.r_[a[4:6] + 0.1, 0.0]]


class _CallbackController:
    """A controller whose policy is a CasADi graph that sometimes fails to evaluate."""

    name, dt, preview, du_max = "raising", 0.2, 0, 0.5

    def reset(self, h, u):
        pass

    def control(self, h_est, u_prev, r_window):
        raise AssertionError("the fused loop must not call control")

    def policy(self, width):
        from quadtank.core.roles import Policy

        self.callback = _Raising(6 + width + 0)
        return Policy(self.callback, np.zeros(0), ("ok",), lambda memory: None)


def test_a_policy_that_fails_to_evaluate_holds_the_last_input_and_is_counted():
    res = simulator.run(_CallbackController(), references.sinusoid, simulator.LoopConfig(duration=20.0), seed=0)
    failed = ~res.success
    assert failed.any() and (~failed).any()
    assert set(res.status[failed]) == {"controller evaluation failed"}
    np.testing.assert_allclose(res.u[1:][failed[1:]], res.u[:-1][failed[1:]])  # held
    assert np.all(np.isfinite(res.h))
    assert results.constraint_violation(res)["bounds"] == 0.0


def test_a_policy_of_the_wrong_size_is_refused_before_the_run(fitted):
    from quadtank.core.roles import Policy

    class Wrong(_CallbackController):
        def policy(self, width):
            x = ca.MX.sym("x", 3)
            return Policy(ca.Function("wrong", [x], [x]), np.zeros(0), ("ok",), lambda memory: None)

    with pytest.raises(ValueError, match="policy"):
        simulator.run(Wrong(), references.sinusoid, simulator.LoopConfig(duration=4.0))


def test_a_policy_status_code_it_did_not_declare_is_a_failure():
    from quadtank.core.roles import Policy

    class OddCodes(_CallbackController):
        def policy(self, width):
            a = ca.MX.sym("a", 6 + (self.preview + 1) * width)
            code = ca.if_else(a[0] > 12.4, 0.5, 0.0)  # 0.5 is no code of its status list
            return Policy(ca.Function("odd", [a], [ca.vertcat(a[4:6], code)]), np.zeros(0), ("ok",),
                          lambda memory: None)

    res = simulator.run(OddCodes(), references.sinusoid, simulator.LoopConfig(duration=20.0), seed=0)
    odd = res.status == "controller returned an unknown status code"
    assert odd.any() and not res.success[odd].any() and res.success[~odd].all()


def _plateaus():
    return references.Steps(levels=((12.0, 13.0), (10.0, 11.0)), hold=150.0)


def test_the_offset_free_nmpc_removes_the_offset_of_a_plant_that_is_not_the_model(fitted):
    import dataclasses

    P = plant.MINIMUM_PHASE
    truth = dataclasses.replace(P, k1=P.k1 * 0.9, k2=P.k2 * 0.9)
    loop = simulator.LoopConfig(duration=300.0)
    offsets = {}
    for name, cfg, estimator in (("paper", nmpc.NMPCConfig(), "ekf"),
                                 ("offset-free", nmpc.NMPCConfig(offset_free=True), "ekf_disturbance")):
        ctrl = controllers.make_controller("linearization", fitted, cfg)
        res = simulator.run(ctrl, _plateaus(), dataclasses.replace(loop, estimator=estimator), seed=0,
                            truth=simulator.SimulatedPlant(truth), progress=False)
        assert res.failures == 0
        offsets[name] = results.steady_offset(res, 150.0, 50.0, before=5.0)["offset"]
    assert offsets["paper"] > 0.15
    assert offsets["offset-free"] < 0.03


@pytest.mark.parametrize("estimator", ["ekf_disturbance", "random_walk"])
def test_the_fused_offset_free_loop_logs_exactly_what_the_general_loop_logs(fitted, estimator):
    import dataclasses

    P = plant.MINIMUM_PHASE
    loop = simulator.LoopConfig(duration=40.0, estimator=estimator)
    change = simulator.PlantChange(20.0, dataclasses.replace(P, k1=P.k1 * 0.9))
    runs = []
    for fused in (True, False):
        ctrl = controllers.make_controller("oracle", fitted, nmpc.NMPCConfig(offset_free=True, control_horizon=2))
        runs.append((simulator.run(ctrl, references.step_cascade, loop, seed=3, truth=simulator.SimulatedPlant(change=change),
                                   fused=fused, progress=False), ctrl.disturbance.copy()))
    (a, da), (b, db) = runs
    for field in ("h", "y", "h_est", "u", "v"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert np.array_equal(da, db) and np.any(da != 0)


def test_a_plant_change_acts_from_its_time_on_and_is_checked(fitted):
    import dataclasses

    P = plant.MINIMUM_PHASE
    loop = simulator.LoopConfig(duration=20.0, sigma_y=0.0, sigma_u=0.0)
    ctrl = controllers.make_controller("dpid", fitted)
    base = simulator.run(ctrl, references.step_cascade, loop, seed=0, progress=False)
    change = simulator.PlantChange(10.0, dataclasses.replace(P, k1=P.k1 * 0.5))
    changed = simulator.run(ctrl, references.step_cascade, loop, seed=0, progress=False,
                            truth=simulator.SimulatedPlant(change=change))
    k = int(round(10.0 / 0.2))
    assert np.array_equal(base.h[:k + 1], changed.h[:k + 1])  # h_k is logged before the step from k to k+1
    assert not np.allclose(base.h[k + 2:], changed.h[k + 2:])
    with pytest.raises(ValueError, match="time"):
        simulator.PlantChange(-1.0, P)
    with pytest.raises(ValueError, match="params"):
        simulator.PlantChange(1.0, {"k1": 3.0})
    with pytest.raises(ValueError, match="change"):
        simulator.run(ctrl, references.step_cascade, loop, truth=simulator.SimulatedPlant(change=(10.0, P)))
    with pytest.raises(ValueError, match="estimator_params"):
        simulator.run(ctrl, references.step_cascade, loop, truth=simulator.SimulatedPlant(estimator_params="nominal"))
    with pytest.raises(ValueError, match="params"):
        simulator.run(ctrl, references.step_cascade, loop, truth=simulator.SimulatedPlant(None))
    with pytest.raises(ValueError, match="truth must be a quadtank.loop.simulator.SimulatedPlant"):
        simulator.run(ctrl, references.step_cascade, loop, truth=P)
    with pytest.raises(ValueError, match="change: at 20.0 s it comes after the run's last sample"):
        simulator.run(ctrl, references.step_cascade, loop, truth=simulator.SimulatedPlant(change=simulator.PlantChange(20.0, P)))


@pytest.mark.parametrize("preview", [-5, 10**9, 2.5, True, "3"])
def test_a_controller_with_an_impossible_preview_is_refused_before_the_run(fitted, preview):
    ctrl = controllers.make_controller("dpid", fitted)
    ctrl.preview = preview
    with pytest.raises(ValueError, match="controller.preview must be a whole number of samples"):
        simulator.run(ctrl, references.step_cascade, simulator.LoopConfig(duration=4.0), seed=0)


def test_the_estimator_keeps_the_nominal_plant_unless_told_otherwise(fitted):
    import dataclasses

    P = plant.MINIMUM_PHASE
    truth = dataclasses.replace(P, a1=P.a1 * 1.1)
    loop = simulator.LoopConfig(duration=20.0)
    ctrl = controllers.make_controller("dpid", fitted)
    default = simulator.run(ctrl, references.step_cascade, loop, seed=0, truth=simulator.SimulatedPlant(truth), progress=False)
    nominal = simulator.run(ctrl, references.step_cascade, loop, seed=0,
                            truth=simulator.SimulatedPlant(truth, estimator_params=P), progress=False)
    told = simulator.run(ctrl, references.step_cascade, loop, seed=0,
                         truth=simulator.SimulatedPlant(truth, estimator_params=truth), progress=False)
    assert np.array_equal(default.h_est, nominal.h_est)
    assert not np.array_equal(default.h_est, told.h_est)
    assert simulator.nominal_params(plant.NONMINIMUM_PHASE) is plant.NONMINIMUM_PHASE


def test_a_run_records_its_plant_estimator_and_formulation_and_keeps_them_on_disk(fitted, tmp_path):
    import dataclasses
    import json

    P = plant.MINIMUM_PHASE
    truth = dataclasses.replace(P, a1=P.a1 * 1.1)
    change = simulator.PlantChange(10.0, dataclasses.replace(truth, k1=P.k1 * 0.9))
    ctrl = controllers.make_controller("oracle", fitted, nmpc.NMPCConfig(offset_free=True))
    loop = simulator.LoopConfig(duration=20.0, estimator="ekf_disturbance")
    res = simulator.run(ctrl, references.step_cascade, loop, truth=simulator.SimulatedPlant(truth, change=change), progress=False)
    record = json.loads(res.plant)
    assert record["params"]["a1"] == truth.a1 and record["change"]["time"] == 10.0
    assert record["change"]["params"]["k1"] == pytest.approx(0.9 * P.k1)
    assert (res.estimator, res.formulation) == ("ekf_disturbance", "offset_free")
    results.save(res, tmp_path / "run.npz")
    back = results.load(tmp_path / "run.npz")
    assert (back.plant, back.estimator, back.formulation) == (res.plant, res.estimator, res.formulation)
    assert np.array_equal(back.t, res.t) and np.array_equal(back.r, res.r) and np.array_equal(back.h, res.h)
    dpid = simulator.run(controllers.make_controller("dpid", fitted), references.step_cascade, loop, progress=False)
    assert dpid.formulation == "" and json.loads(dpid.plant)["params"]["a1"] == P.a1
    # a file written before these fields existed (and before the digest, in the first format) still loads
    with np.load(tmp_path / "run.npz") as f:
        old = {k: f[k] for k in f.files if k not in ("plant", "estimator", "formulation", "digest")}
    np.savez(tmp_path / "old.npz", **{**old, "format": np.array("quadtank-closed-loop-1")})
    assert results.load(tmp_path / "old.npz").plant == ""
