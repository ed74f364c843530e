"""The registry of names and the closed-loop adapters (quadtank.controllers), and the roles they implement."""

import numpy as np
import pytest

from quadtank import controllers, nmpc, plotting
from quadtank.cli import main
from quadtank.controllers import pid
from quadtank.core import roles
from quadtank.data import references
from quadtank.loop import simulator
from quadtank.studies import batch

SHORT = simulator.LoopConfig(duration=20.0)


def test_one_registry_names_every_model_and_controller():
    assert controllers.CONTROLLER_NAMES == tuple(controllers.REGISTRY)
    assert set(controllers.MODEL_NAMES) == {"bilinear_koopman", "linear_koopman", "linearization", "pinn", "oracle"}
    assert set(batch.BATCH_CONTROLLERS) <= set(controllers.CONTROLLER_NAMES)
    for name, entry in controllers.REGISTRY.items():
        assert plotting.style(name) == (entry.label, entry.color, entry.linestyle)
        assert controllers.short_label(name) == entry.short
    assert controllers.label("mine") == "mine" and plotting.style("mine") == ("mine", None, "-")


def test_the_command_line_offers_exactly_the_registry(capsys):
    with pytest.raises(SystemExit):
        main(["control", "--controller", "nope", "--scenario", "steps"])
    err = capsys.readouterr().err
    for name in controllers.CONTROLLER_NAMES:
        assert name in err


def test_make_controller_builds_each_kind(fitted):
    ctrl = controllers.make_controller("oracle", fitted)
    assert isinstance(ctrl, controllers.NMPCController) and isinstance(ctrl, roles.Controller)
    assert ctrl.preview == nmpc.NMPCConfig().horizon and ctrl.du_max == 0.5
    dpid = controllers.make_controller("dpid")
    assert isinstance(dpid, pid.DecentralizedPID) and isinstance(dpid, roles.Controller)
    with pytest.raises(ValueError, match="controller"):
        controllers.make_controller("mpc", fitted)
    with pytest.raises(ValueError, match="models"):
        controllers.make_controller("pinn", fitted)
    with pytest.raises(ValueError, match="dt"):
        controllers.make_controller("oracle", fitted, dt=0.5)


def test_a_students_own_controller_needs_only_the_protocol():
    class Hold:
        name, dt, preview = "hold", 0.2, 0

        def reset(self, h, u):
            self.u = np.asarray(u, dtype=float)

        def control(self, h_est, u_prev, r_window):
            return roles.Decision(self.u)

    assert isinstance(Hold(), roles.Controller)
    res = simulator.run(Hold(), references.step_cascade, SHORT)
    np.testing.assert_array_equal(res.u, np.tile([3.0, 3.0], (100, 1)))
    assert res.du_max == float("inf")

    class NotAController:
        name, dt = "x", 0.2

    with pytest.raises(ValueError, match="controller"):
        simulator.run(NotAController(), references.step_cascade, SHORT)


def test_estimators_implement_the_estimator_role():
    from quadtank import estimation

    for name in estimation.ESTIMATORS:
        est = estimation.make_estimator(name, np.full(4, 10.0), 0.2)
        assert isinstance(est, roles.Estimator) and est.name == name
