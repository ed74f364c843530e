"""Every figure of the book builds from small data (quadtank.plotting)."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from quadtank import plotting
from quadtank.controllers import make_controller  # noqa: E402
from quadtank.data import dataset, references
from quadtank.loop import simulator  # noqa: E402
from quadtank.studies import batch, toys
from quadtank.studies.runspec import RunSpec


@pytest.fixture(scope="module")
def run():
    return simulator.run(make_controller("dpid"), references.sinusoid, simulator.LoopConfig(duration=20.0))


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _ok(fig, axes_at_least=1):
    assert isinstance(fig, matplotlib.figure.Figure) and len(fig.axes) >= axes_at_least


def test_plant_figures():
    data = dataset.generate(dataset.ExcitationConfig(duration=100.0, split=50.0))
    _ok(plotting.schematic())
    _ok(plotting.excitation(data, t_max=50.0), 3)
    _ok(plotting.filtering(data.t, data.h_true, data.h, {"raw": data.h}, window=(0.0, 50.0)), 2)
    t = np.arange(11.0)
    _ok(plotting.step_responses(t, {"a": np.zeros((11, 4))}, {"a": np.ones((11, 4))}), 4)


def test_identification_figures():
    t = np.arange(20.0)
    h = np.ones((20, 4))
    _ok(plotting.identification_runs(t, h, {"pinn": h + 0.1, "bilinear_koopman": np.full((20, 4), np.nan)},
                                     inset=(5.0, 8.0)), 4)
    _ok(plotting.koopman_spectra({"A": 0.9 * np.eye(3)}), 2)
    _ok(plotting.error_vs_depth({"pinn": (np.array([1, 2, 5]), np.array([0.1, 0.2, np.inf]))}, horizon=2))

    class History:
        adam = {k: [1.0, 0.5] for k in ("total", "data", "phys", "ic")}
        lbfgs = {k: [0.4, 0.3] for k in ("total", "data", "phys", "ic")}

    _ok(plotting.loss_curves(History()))


def test_closed_loop_figures(run, tmp_path):
    _ok(plotting.closed_loop_runs({"dpid": run}, inset=(5.0, 10.0), title="t"), 5)
    _ok(plotting.dpid_sweep({"tau_c": [1.0, 2.0], "objective": [1.0, 2.0], "rmse": [0.1, 0.2]}, chosen=1.0), 2)
    out = batch.run_batch(RunSpec("sine", loop=simulator.LoopConfig(duration=20.0)), None, ("dpid",), seeds=(0, 1),
                          directory=tmp_path, n_jobs=1, progress=False)
    _ok(plotting.closed_loop_bands({"dpid": batch.bands(out, "dpid")}, insets=((2.0, 6.0),), title="b"))


def test_theory_figures(run):
    _ok(plotting.receding_horizon(run, 0.2 * np.arange(1, 26), np.ones((25, 4)), [3.0, 3.0]), 2)
    x, u = toys.control_affine_toy(n=50)
    _ok(plotting.toy_free_runs(x, {"linear": x, "bilinear": x}))


def test_disturbance_response_draws_each_run_and_the_band(fitted):
    from quadtank import controllers
    from quadtank.studies import robustness

    change = robustness.disturbance(20.0)
    loop = simulator.LoopConfig(duration=60.0)
    run = simulator.run(controllers.make_controller("dpid", fitted), references.plateaus, loop,
                        truth=simulator.SimulatedPlant(change=change), progress=False)
    fig = plotting.disturbance_response({"DPID": (run, "dpid", False), "again": (run, "dpid", True)}, 20.0)
    assert len(fig.axes) == 2 and len(fig.axes[0].lines) == 3  # two runs and the marker of the change
    plt.close(fig)
