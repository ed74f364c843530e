"""The robustness study (quadtank.studies): changed plants, the disturbance, offsets and recovery times."""

import dataclasses

import numpy as np
import pytest

from quadtank import nmpc, plant
from quadtank.loop import results, simulator
from quadtank.studies import RunSpec, robustness


def test_the_cases_change_one_group_of_parameters_each_way():
    cases = robustness.mismatch_cases()
    assert list(cases) == ["nominal", "outlets+", "outlets-", "pumps+", "pumps-", "valves+", "valves-"]
    P = plant.MINIMUM_PHASE
    assert cases["nominal"][1] == P
    assert cases["outlets+"][1].a3 == pytest.approx(1.1 * P.a3) and cases["outlets+"][1].k1 == P.k1
    assert cases["pumps-"][1].k2 == pytest.approx(0.9 * P.k2) and cases["pumps-"][1].a1 == P.a1
    assert cases["valves-"][1].gamma1 == pytest.approx(P.gamma1 - 0.05)
    assert all(plant.is_minimum_phase(p) for _, p in cases.values())
    for kwargs, field in (({"size": 1.0}, "size"), ({"size": -0.1}, "size"), ({"gamma": 0.0}, "gamma")):
        with pytest.raises(ValueError, match=field):
            robustness.mismatch_cases(**kwargs)


def test_the_disturbance_is_a_step_in_pump_1():
    change = robustness.disturbance(100.0, 0.2)
    assert change.time == 100.0 and change.params.k1 == pytest.approx(0.8 * plant.MINIMUM_PHASE.k1)
    assert change.params.k2 == plant.MINIMUM_PHASE.k2
    with pytest.raises(ValueError, match="time"):
        robustness.disturbance(-5.0)
    with pytest.raises(ValueError, match="size"):
        robustness.disturbance(5.0, 1.5)


def _result(error):
    t = 0.2 * np.arange(error.shape[0])
    r = np.full((t.size, 2), 12.0)
    h = np.zeros((t.size, 4))
    h[:, :2] = r + error
    n = t.size
    return results.ClosedLoopResult(t, r, h, h, h, np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n), np.ones(n, bool),
                                    np.array(["ok"] * n), 1.0)


def test_recovery_time_is_when_the_smoothed_error_settles_back_in_the_band():
    err = np.zeros((1000, 2))
    err[500:650, 1] = 0.3  # from 100 s to 130 s, h2 is 0.3 cm off
    res = _result(err)
    # the 10 s trailing mean of the error falls below 0.05 cm 10 * (1 - 0.05 / 0.3) s after the error ends
    assert robustness.recovery_time(res, 100.0, 190.0) == pytest.approx(30.0 + 10.0 * (1 - 0.05 / 0.3), abs=0.21)
    assert robustness.recovery_time(res, 140.0, 190.0) == 0.0  # never out of the band
    late = err.copy()
    late[900:, 0] = 0.3  # out again at the end: the first settling still counts
    assert robustness.recovery_time(_result(late), 100.0, 199.0) == pytest.approx(38.4, abs=0.21)
    blip = err.copy()
    blip[700:710, 0] = 0.5  # a 2 s excursion after the recovery: within the 20 s the level must stay, so later
    assert robustness.recovery_time(_result(blip), 100.0, 199.0) > 50.0
    stuck = err.copy()
    stuck[500:, 1] = 0.3
    assert robustness.recovery_time(_result(stuck), 100.0, 199.0) == float("inf")
    with pytest.raises(ValueError, match="until"):
        robustness.recovery_time(res, 100.0, 100.0)
    with pytest.raises(ValueError, match="tolerance"):
        robustness.recovery_time(res, 10.0, 100.0, tolerance=0.0)


def test_a_small_study_measures_the_offset_the_fix_removes_and_resumes(fitted):
    cases = {k: v for k, v in robustness.mismatch_cases().items() if k in ("nominal", "pumps-")}
    loop = simulator.LoopConfig(duration=300.0)
    spec = RunSpec(robustness.SCENARIO, loop=loop, change=robustness.disturbance(200.0))
    kwargs = dict(seeds=range(2), spec=spec, cases=cases, n_jobs=1, progress=False)
    half = robustness.run_study(fitted, ("linearization", "dpid"), formulations=("paper",), **kwargs)
    assert list(half["runs"]) == ["paper"] and half["ran"] == 3 * 2 * 2 and half["reused"] == 0
    study = robustness.run_study(fitted, ("linearization", "dpid"), **kwargs)  # reads the paper's runs back
    assert list(study["runs"]) == ["paper", "offset_free"]
    assert study["ran"] == 3 * 2 * 2 and study["reused"] == 3 * 2 * 2
    assert study["runs"]["paper"] == half["runs"]["paper"]
    paper, free = study["runs"]["paper"], study["runs"]["offset_free"]
    assert min(paper["pumps-"]["linearization"]["offset"]) > 0.1
    assert max(free["pumps-"]["linearization"]["offset"]) < 0.03
    assert max(free["nominal"]["dpid"]["offset"]) < 0.03
    assert all(np.isfinite(free["disturbance"]["linearization"]["recovery"]))
    assert all(f == 0 for per in study["runs"].values() for c in per.values() for v in c.values() for f in v["failures"])
    assert max(v for per in study["runs"].values() for c in per.values() for x in c.values() for v in x["violation"]) \
        <= 1e-9
    again = robustness.run_study(fitted, ("linearization", "dpid"), **kwargs)
    assert again["ran"] == 0 and again["runs"] == study["runs"]
    run = robustness.load_run(study, "offset_free", "pumps-", "linearization", 1)
    assert run.seed == 1 and run.controller == "linearization"
    for args, field in ((("free", "pumps-", "dpid"), "formulation"), (("paper", "pumps+", "dpid"), "case"),
                        (("paper", "pumps-", "oracle"), "controller")):
        with pytest.raises(ValueError, match=field):
            robustness.load_run(study, *args)
    with pytest.raises(ValueError, match="seed"):
        robustness.load_run(study, "paper", "pumps-", "dpid", 5)
    short = RunSpec(robustness.SCENARIO, loop=simulator.LoopConfig(duration=100.0))
    for wrong, field in ((short, "plateau"), (RunSpec("steps", loop=loop), "scenario 'plateaus'"),
                         (RunSpec(robustness.SCENARIO, loop=loop, config=nmpc.NMPCConfig(horizon=10)), "NMPC settings"),
                         (loop, "spec must be a quadtank.studies.runspec.RunSpec")):
        with pytest.raises(ValueError, match=field):
            robustness.run_study(fitted, ("dpid",), seeds=range(2), spec=wrong)
    for wrong in ((), ("paper", "paper"), ("offset-free",), 3):
        with pytest.raises(ValueError, match="formulations"):
            robustness.run_study(fitted, ("dpid",), seeds=range(2), spec=spec, formulations=wrong)


def test_the_formulations_pair_each_nmpc_with_its_estimator():
    paper, free = robustness.FORMULATIONS
    assert (paper.config.offset_free, paper.estimator) == (False, "ekf")
    assert (free.config.offset_free, free.estimator) == (True, "ekf_disturbance")
    assert dataclasses.replace(free.config, offset_free=False) == paper.config




def test_compare_formulations_tests_each_plant_and_controller():
    rng = np.random.default_rng(0)
    cell = lambda mean: {"offset": list(mean * (1 + 0.01 * rng.standard_normal(10)))}  # noqa: E731
    runs = {"paper": {"nominal": {"oracle": cell(0.013)}, "pumps-": {"oracle": cell(0.23)}},
            "offset_free": {"nominal": {"oracle": cell(0.013)}, "pumps-": {"oracle": cell(0.016)}}}
    study = {"cases": {"nominal": "nominal plant", "pumps-": "pump gains -10%"}, "runs": runs, "controllers": ("oracle",)}
    tests = robustness.compare_formulations(study)
    assert set(tests) == {("nominal", "oracle"), ("pumps-", "oracle")}  # no disturbance run: none compared
    assert tests["pumps-", "oracle"]["a_lower"] and not tests["nominal", "oracle"]["a_lower"]
    assert tests["pumps-", "oracle"]["ratio"] == pytest.approx(0.016 / 0.23, rel=0.02)
    flipped = robustness.compare_formulations(study, ["pumps-"], first="paper", second="offset_free")
    assert set(flipped) == {("pumps-", "oracle")} and not flipped["pumps-", "oracle"]["a_lower"]
    # the same difference, seen from the other side: higher, at the same level
    assert flipped["pumps-", "oracle"]["a_higher"] and not tests["pumps-", "oracle"]["a_higher"]
    assert not tests["nominal", "oracle"]["a_higher"]
    with pytest.raises(ValueError, match="cases"):
        robustness.compare_formulations(study, ["disturbance"])
