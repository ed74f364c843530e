"""Closed-loop results: Table V's metrics, save and load (quadtank.loop.results)."""

import os

import numpy as np
import pytest

from quadtank import controllers
from quadtank.data import references
from quadtank.loop import results, simulator

SHORT = simulator.LoopConfig(duration=120.0)


def test_performance_uses_table_v_arithmetic():
    n = 100
    t = 0.2 * np.arange(n)
    r = np.column_stack([np.where(t < 10, 10.0, 16.0), np.full(n, 12.0)])
    h = np.zeros((n, 4))
    h[:, :2] = r + np.column_stack([np.full(n, 0.3), np.full(n, -0.4)])
    res = results.ClosedLoopResult(t, r, h, h, h, np.ones((n, 2)), np.ones((n, 2)), np.full(n, 1e-3),
                                       np.ones(n, bool), np.array(["ok"] * n), wall_time=0.5)
    perf = results.performance(res)
    rmse = np.sqrt((0.09 + 0.16) / 2)
    assert perf["rmse"] == pytest.approx(rmse)
    assert perf["nrmse"] == pytest.approx(rmse / 6.0)  # Table V: 0.4403 / 6 = 0.0734
    assert perf["ise"] == pytest.approx(n * (0.09 + 0.16) * 0.2)
    assert perf["rtf"] == pytest.approx(n * 0.2 / 0.5)
    assert perf["solve_time_median_ms"] == pytest.approx(1.0)
    assert (perf["solver_failures"], perf["steps"]) == (0, 100)



def test_results_are_saved_atomically_and_load_without_pickles(tmp_path, fitted):
    res = simulator.run(controllers.make_controller("dpid"), references.sinusoid, SHORT, seed=2, scenario="sine")
    path = tmp_path / "run.npz"
    results.save(res, path)
    assert sorted(os.listdir(tmp_path)) == ["run.npz"]
    back = results.load(path)
    np.testing.assert_array_equal(back.h, res.h)
    np.testing.assert_array_equal(back.status, res.status)
    assert (back.controller, back.scenario, back.seed) == ("dpid", "sine", 2)
    assert results.performance(back) == results.performance(res)
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not a quadtank"):
        results.load(tmp_path / "other.npz")


def test_steady_offset_averages_each_segments_window():
    t = 0.2 * np.arange(1500)  # 300 s: two segments of 150 s
    r = np.where(t[:, None] < 150.0, 10.0, 12.0) * np.ones((1, 2))
    h = np.zeros((t.size, 4))
    h[:, :2] = r + np.where(t[:, None] % 150.0 >= 145.0, 1.0, 0.02)  # settled at 0.02 cm, then 1 cm in the last 5 s
    res = results.ClosedLoopResult(t, r, h, h, h, np.zeros((t.size, 2)), np.zeros((t.size, 2)), np.zeros(t.size),
                                   np.ones(t.size, bool), np.array(["ok"] * t.size), 1.0)
    assert results.steady_offset(res, 150.0, 50.0, before=5.0)["offset"] == pytest.approx(0.02)
    whole = results.steady_offset(res, 150.0, 50.0)
    assert whole["offset"] == pytest.approx((45 * 0.02 + 5 * 1.0) / 50) and whole["segments"] == 2
    for kwargs, field in (({"hold": 0.0}, "hold"), ({"hold": 150.0, "tail": 160.0}, "tail"),
                          ({"hold": 150.0, "before": -1.0}, "before"), ({"hold": 400.0}, "hold")):
        with pytest.raises(ValueError, match=field):
            results.steady_offset(res, **kwargs)


@pytest.mark.parametrize("change, problem", [
    (lambda r: r.h.__setitem__((3, 0), np.nan), "h holds NaN"),
    (lambda r: setattr(r, "dt", -1.0), "dt must be positive"),
    (lambda r: setattr(r, "t", r.t[::-1].copy()), "t must be finite and strictly increasing"),
    (lambda r: setattr(r, "u", r.u[:-5]), "u has shape"),
    (lambda r: setattr(r, "success", r.success[:-1]), "success has shape"),
    (lambda r: setattr(r, "wall_time", float("nan")), "wall_time must be non-negative"),
])
def test_load_refuses_a_run_that_cannot_be(tmp_path, change, problem):
    res = simulator.run(controllers.make_controller("dpid"), references.sinusoid, simulator.LoopConfig(duration=4.0),
                        seed=0, scenario="sine")
    change(res)
    results.save(res, tmp_path / "bad.npz")
    with pytest.raises(ValueError, match=f"is a damaged quadtank closed-loop result: {problem}"):
        results.load(tmp_path / "bad.npz")
