"""The chapters' tables and findings (quadtank.report)."""

import json
import math

import numpy as np
import optuna
import pandas as pd
import pytest

from quadtank import report
from quadtank.loop import results
from quadtank.models import evaluation
from quadtank.report import glue
from quadtank.studies import book_models, robustness
from quadtank.sysid import experiment, identification


def _scores(rmse, vaf):
    return {t: {"rmse": rmse, "vaf": vaf} for t in ("h1", "h2", "h3", "h4")}


def test_cells_and_phrases():
    assert report.cell(0.123456, 3) == "0.123" and report.cell(float("inf"), 3) == "diverged"
    assert report.cell(float("nan"), 2) == "diverged"
    assert report.tank_list(["h1", "h3"]) == "h1, h3" and report.tank_list([]) == "no tank"


def test_findings_glue_and_write_what_the_chapter_shows(tmp_path, monkeypatch):
    monkeypatch.setenv(report.FINDINGS_ENV, str(tmp_path / "findings"))
    book = report.Findings("demo")
    assert book.add({"a": 1.5, "b": "h1, h2", "c": np.float64(np.inf), "d": np.int64(3)}) == {
        "a": 1.5, "b": "h1, h2", "c": np.inf, "d": 3}
    book.table("tab", pd.DataFrame({"Model": ["x"], "RMSE": ["0.1000"]}))
    saved = json.loads((tmp_path / "findings" / "demo.json").read_text())
    assert saved["a"] == 1.5 and saved["b"] == "h1, h2" and saved["c"] == "inf" and saved["d"] == 3
    assert saved["table:tab"] == {"columns": ["Model", "RMSE"], "rows": [["x", "0.1000"]]}
    assert [p.name for p in (tmp_path / "findings").iterdir()] == ["demo.json"]  # no temp file left
    with pytest.raises(ValueError, match="chapter"):
        report.Findings("a/b")


def test_a_chapter_glues_its_own_execution_time(tmp_path, monkeypatch):
    monkeypatch.setenv(report.FINDINGS_ENV, str(tmp_path))
    clock = iter([100.0, 100.0 + 9 * 60 + 3])
    monkeypatch.setattr(glue.time, "perf_counter", lambda: next(clock))
    book = report.Findings("demo")
    assert book.elapsed("demo-exec-minutes") == {"demo-exec-minutes": "9.1"}
    assert json.loads((tmp_path / "demo.json").read_text()) == {"demo-exec-minutes": "9.1"}
    for key in ("demo-exec-seconds", 3):
        with pytest.raises(ValueError, match="key"):
            book.elapsed(key)


def test_findings_write_nothing_without_the_variable(tmp_path, monkeypatch):
    monkeypatch.delenv(report.FINDINGS_ENV, raising=False)
    monkeypatch.chdir(tmp_path)
    report.Findings("demo").add({"a": 1})
    assert list(tmp_path.iterdir()) == []


def test_table_iii_lays_out_every_model_and_tank_beside_the_paper():
    res = {"headline": {"bilinear_koopman": _scores(0.2, 99.5), "pinn": _scores(0.19, 99.8),
                        "oracle": _scores(0.01, 100.0)}}
    tuned = {"headline": {"bilinear_tuned": _scores(float("inf"), float("-inf"))}}
    table = report.identification.table_iii({"filter": identification.combine(res, tuned)}, paper=True)
    assert list(table.columns) == ["Model", "Tank", "RMSE, filter", "VAF, filter", "paper RMSE", "paper VAF"]
    assert len(table) == 4 * 4
    assert table["Model"].tolist()[::4] == ["Bilinear Koopman (Table II)", "Bilinear Koopman (tuned)", "PINN",
                                            "Oracle (true plant)"]
    assert table.iloc[4]["RMSE, filter"] == "diverged"
    assert table.iloc[0]["paper RMSE"] == f"{book_models.PAPER_TABLE_III['bilinear_koopman']['rmse'][0]:.4f}"
    assert table.iloc[12]["paper RMSE"] == "–"
    assert book_models.tanks_at_or_below_paper(res, "pinn", "pinn") == ["h1"]  # 0.19 against 0.2061, 0.1770, ...
    assert evaluation.worst_vaf(res, "pinn") == 99.8


class _Ident:
    def __init__(self, worst, n, rate=None, action="kept", regressor="ridge"):
        from quadtank import koopman

        d = koopman.Dictionary(koopman.FAMILY_SETS["torricelli"])
        self.stability = {"worst_spectral_radius": worst, "action": action, "regressor": regressor,
                          "certified": None if rate is None else True, "rate": rate}
        A = np.eye(n) * 1.001
        self.models = {"bilinear_koopman": koopman.BilinearKoopman(d, np.eye(n) * 0.99, np.zeros((2, n, n)),
                                                                   np.zeros((n, 2)), np.zeros((4, n)), 0.2),
                       "linear_koopman": koopman.LinearKoopman(d, A, np.zeros((n, 2)), np.zeros((4, n)), 0.2)}


class _Study:
    def __init__(self, trials, best):
        self.trials, self.best_value, self.best_params = trials, best.value, best.params


class _Trial:
    def __init__(self, value, params, worst):
        self.value, self.params, self.user_attrs = value, params, {"worst_spectral_radius": worst}
        self.state = optuna.trial.TrialState.COMPLETE


def test_default_findings_and_table_compare_the_default_with_the_study_and_the_paper():
    from quadtank.sysid import tuning

    best = _Trial(0.19, {"families": "torricelli", "m": 0, "alpha": 5e-9}, 0.998)
    study = _Study([_Trial(0.3 + tuning.PENALTY, {"families": "paper", "m": 8, "sigma": 20.0, "alpha": 8.8e-7}, 1.01),
                    best, _Trial(0.25 + tuning.PENALTY, {"families": "paper", "m": 2, "sigma": 30.0, "alpha": 1e-6}, 1.002)],
                   best)
    paper = book_models.PAPER_TABLE_III["bilinear_koopman"]["rmse"]
    below = {t: {"rmse": r - 0.01, "vaf": 99.5} for t, r in zip(("h1", "h2", "h3", "h4"), paper)}
    runs = {"holdout": (_Ident(0.9987, 8, rate=0.99881), {"headline": {"bilinear_koopman": _scores(0.2, 99.2)}}),
            "paper": (_Ident(0.9989, 8), {"headline": {"bilinear_koopman": {**below, "h1": {"rmse": 0.3, "vaf": 99.0}},
                                                       "pinn": _scores(0.1, 99.9)}})}
    f = report.generalisation.default_findings(study, runs)
    assert f["default-matches"] == "yes" and f["default-study-unstable"] == 2 and f["default-table2-worst"] == 1.01
    assert f["default-study-pick"] == "torricelli, α = 5.0e-09"
    assert f["default-koopman"] == experiment.DEFAULT_KOOPMAN.describe()
    assert f["def-holdout-min-vaf"] == "99.20" and f["def-holdout-worst"] == 0.9987 and f["def-holdout-n-obs"] == 8
    assert f["def-holdout-linear-rho"] == pytest.approx(1.001) and f["def-paper-beats"] == "h2, h3, h4"
    assert f["def-paper-pinn-beats"] == "h1, h2, h3, h4" and f["def-paper-pinn-min-vaf"] == "99.90"
    assert "def-holdout-pinn-beats" not in f
    assert f["def-holdout-cert-rho"] == 0.99881 and f["def-paper-cert-rho"] == "not sought"  # "off" proves nothing
    other = _Study(study.trials, _Trial(0.2, {"families": "paper", "m": 2, "sigma": 30.0, "alpha": 1e-6}, 0.999))
    assert report.generalisation.default_findings(other, runs)["default-matches"] == "no"
    table = report.generalisation.default_table(runs, {"holdout": "hold-out", "paper": "paper protocol"})
    assert table["Model"].tolist()[0] == "Bilinear Koopman (default)"
    assert list(table.columns)[2:] == ["RMSE, hold-out", "VAF, hold-out", "RMSE, paper protocol", "VAF, paper protocol",
                                       "paper RMSE", "paper VAF"]
    assert table.iloc[0]["paper RMSE"] == f"{paper[0]:.4f}" and table.iloc[0]["RMSE, paper protocol"] == "0.3000"


def test_collocation_findings_split_the_error_at_the_top_of_the_training_range():
    from types import SimpleNamespace

    from quadtank.models import pinn

    class Record:
        def index(self, t):
            return int(round(t))

    h_est = np.tile([10.0, 12.0, 3.0, 2.0], (11, 1))  # training levels up to 10, 12, 3, 2 cm (fit_stop 10 s)
    truth = np.array([[9.0, 13.0, 2.0, 1.0], [9.5, 11.0, 2.5, 1.5]])  # one (sample, tank) pair above: h2 at 13
    pred = truth + np.array([[0.1, 2.0, 0.1, 0.1], [0.1, 0.1, 0.1, 0.1]])
    history = pinn.TrainingHistory(adam_seconds=30.0, lbfgs_seconds=12.0)
    ident = SimpleNamespace(h_est=h_est, fit_stop=10.0, models={"pinn": SimpleNamespace(history=history)})
    res = {"h_true": truth, "predictions": {"pinn": pred}, "headline": {"pinn": _scores(0.1, 99.5)}}
    inside = {"h_true": truth - 5.0, "predictions": {"pinn": truth - 5.0}, "headline": {"pinn": _scores(0.0, 100.0)}}
    runs = {"a": (ident, res), "b": (ident, inside)}
    splits = {key: identification.beyond_training(i, r, Record()) for key, (i, r) in runs.items()}
    assert splits["a"]["top"] == 12.0 and splits["a"]["reached"] == 13.0 and splits["a"]["tank"] == 1
    f = report.generalisation.collocation_findings(runs, splits)
    assert f["col-a-beyond"] == pytest.approx(2.0) and f["col-a-in"] == pytest.approx(0.1)
    assert f["col-a-beyond-share"] == pytest.approx(12.5) and f["col-a-train-s"] == 42.0
    assert f["col-a-top"] == "12.00 cm in training against 13.00 cm on h2" and f["col-a-min-vaf"] == "99.50"
    assert f["col-b-beyond"] == "–" and f["col-b-in"] == 0.0
    table = report.generalisation.collocation_table(f, {"a": ("data", "EKF"), "b": ("box", "RTS")})
    assert table["RMSE beyond [cm]"].tolist() == ["2.000", "–"] and table["PINN"].tolist() == ["data", "box"]
    res["predictions"]["pinn"] = np.full_like(truth, np.inf)  # a diverged free run stays diverged
    diverged = {"a": identification.beyond_training(ident, res, Record())}
    assert report.generalisation.collocation_table(report.generalisation.collocation_findings({"a": (ident, res)}, diverged),
                                                   {"a": ("data", "EKF")})["RMSE beyond [cm]"].tolist() == ["diverged"]
    with pytest.raises(ValueError, match="name"):
        identification.beyond_training(ident, res, Record(), "oracle")


def test_seed_0_table_v_reads_its_cells_from_the_findings():
    n = 50
    t = 0.2 * np.arange(n)
    r = np.full((n, 2), 12.0)
    h = np.zeros((n, 4))
    h[:, :2] = 12.1
    run = results.ClosedLoopResult(t, r, h, h, h, np.ones((n, 2)), np.ones((n, 2)), np.full(n, 1e-3),
                                   np.ones(n, bool), np.array(["ok"] * n), wall_time=0.1)
    perf = {(s, c): results.performance(run) for s in ("steps", "sine") for c in ("oracle", "dpid")}
    viol = {k: results.constraint_violation(run) for k in perf}
    f = report.nmpc.table_v_seed0_findings(perf, viol)
    assert f["steps-dpid-rmse"] == "0.1000" and f["steps-dpid-ratio"] == "1.000" and f["failures"] == 0
    table = report.nmpc.table_v_seed0(f, names=("oracle", "dpid"))
    # one row per metric and scenario, one column per controller: narrow enough for a page
    assert table.columns.tolist() == ["Scenario", "Metric", "Oracle", "DPID"]
    rows = table.set_index(["Scenario", "Metric"]).index.tolist()
    assert [s for s, _ in rows if s] == ["steps", "sine"] and len(rows) == 20
    steps = table.iloc[:10].set_index("Metric")
    assert steps.loc["RMSE [cm]", "DPID"] == f["steps-dpid-rmse"]
    assert steps.loc["median / p99 solve [ms]", "Oracle"] == f"{f['steps-oracle-med']} / {f['steps-oracle-p99']}"
    assert steps.loc["paper RMSE", "DPID"] == str(book_models.PAPER_TABLE_V["steps"]["dpid"]["rmse"])
    assert steps.loc["paper RMSE", "Oracle"] == "–"  # the paper has no oracle
    assert math.isclose(results.input_variation(run), 0.0)


def _study():
    """A study as run_study returns it: two controllers, three seeds, two plants and the disturbance."""
    cell_ = lambda off, rec=None: dict(offset=off, offset_last=[o + 0.04 for o in off], failures=[0, 0, 0],  # noqa: E731
                                       violation=[0.0, 1e-16, 0.0], **({} if rec is None else {"recovery": rec}))
    runs = {"paper": {"nominal": {"oracle": cell_([0.013, 0.014, 0.012]), "dpid": cell_([0.012, 0.013, 0.011])},
                      "pumps-": {"oracle": cell_([0.23, 0.22, 0.24]), "dpid": cell_([0.15, 0.16, 0.14])},
                      "disturbance": {"oracle": cell_([0.08, 0.09, 0.08], [math.inf] * 3),
                                      "dpid": cell_([0.06, 0.05, 0.06], [math.inf, 40.0, math.inf])}},
            "offset_free": {"nominal": {"oracle": cell_([0.016, 0.015, 0.017]), "dpid": cell_([0.016, 0.017, 0.016])},
                            "pumps-": {"oracle": cell_([0.015, 0.016, 0.015]), "dpid": cell_([0.015, 0.016, 0.016])},
                            "disturbance": {"oracle": cell_([0.016, 0.016, 0.015], [20.0, 22.0, 21.0]),
                                            "dpid": cell_([0.016, 0.017, 0.016], [13.0, 14.0, 15.0])}}}
    from quadtank.studies import robustness

    return {"cases": {"nominal": "nominal plant", "pumps-": "pump gains -10%"}, "change": robustness.disturbance(),
            "runs": runs, "directories": {}, "ran": 36, "reused": 0, "wall_time": 90.0, "seeds": [0, 1, 2],
            "controllers": ("oracle", "dpid")}


def test_the_robustness_tables_give_mean_and_interval_per_plant_and_controller():
    study = _study()
    table = report.robustness.robustness_table(study, "paper")
    assert list(table.columns) == ["Plant", "Oracle (true plant)", "DPID"]
    assert table.iloc[1, 1].startswith("0.2300 (") and len(table) == 2
    rec = report.robustness.recovery_table(study)
    assert rec.iloc[0, 1] == "not back (3 of 3 seeds)" and rec.iloc[1, 1] == "not back (2 of 3 seeds)"
    assert rec.iloc[0, 3].startswith("21.0 (")


def test_the_robustness_findings_quote_the_paper_formulations_worst_cases():
    study = _study()
    f = report.robustness.robustness_findings(study)
    assert f["rb-paper-mismatch-min"] == "0.23" and f["rb-dpid-mismatch-max"] == "0.15"
    assert f["rb-paper-nominal"] == "0.013, 0.012" and f["rb-n-seeds"] == 3 and f["rb-n-cases"] == 2
    assert not any(k.startswith(("rb-free", "rb-steps", "rb-recovery")) for k in f)  # the offset-free chapter's
    paper_only = dict(study, runs={"paper": study["runs"]["paper"]})  # the chapter's study: one formulation
    assert report.robustness.robustness_findings(paper_only) == f
    assert report.robustness.robustness_findings(paper_only, wall_time=150.0)["rb-minutes"] == "2.5"
    assert f["rb-minutes"] == "1.5"
    with pytest.raises(ValueError, match="study: it has no 'paper' formulation"):
        report.robustness.robustness_findings(dict(study, runs={"offset_free": study["runs"]["offset_free"]}))


def test_the_offset_free_findings_quote_the_worst_cases():
    study = _study()
    metrics = lambda v: {"metrics": {"oracle": {"rmse": v}, "dpid": {"rmse": [0.46, 0.47]}}}  # noqa: E731
    cascade = {"paper": metrics([0.35, 0.36]), "offset_free": metrics([0.36, 0.37])}
    f = report.robustness.offset_free_findings(study, cascade, models=("oracle",))
    assert f["rb-free-max"] == "0.0160"
    assert f["rb-free-seed-max"] == "0.0170"  # the worst single run of an NMPC, not the mean
    assert f["rb-recovery-max"] == "22.0" and f["rb-recovery-paper"] == "never"
    assert f["rb-steps-ratio-max"] == f"{0.365 / 0.355:.3f}" and f["rb-failures"] == 0
    assert f["rb-n-runs"] == 2 * 3 * 3 * 2 and "rb-paper-mismatch-min" not in f
    assert report.robustness.offset_free_findings(study, cascade, wall_time=150.0)["rb-minutes"] == "2.5"
    with pytest.raises(ValueError, match=r"study: it lacks the formulations \['offset_free'\]"):
        report.robustness.offset_free_findings(dict(study, runs={"paper": study["runs"]["paper"]}), cascade)


def test_the_robustness_tests_compare_the_formulations_per_plant():
    study = _study()
    # three seeds: Mann-Whitney cannot reject at 1 % (its smallest two-sided p is 0.1), so nothing is "lower"
    assert not any(t["a_lower"] for t in robustness.compare_formulations(study).values())
    for per in study["runs"].values():  # ten seeds: the same means, spread a little
        for cell_ in (c for case in per.values() for c in case.values()):
            cell_["offset"] = [cell_["offset"][i % 3] * (1 + 0.01 * i) for i in range(10)]
    tests = robustness.compare_formulations(study)
    assert set(tests) == {(c, n) for c in ("nominal", "pumps-", "disturbance") for n in ("oracle", "dpid")}
    assert tests["pumps-", "oracle"]["a_lower"] and not tests["nominal", "oracle"]["a_lower"]
    table = report.robustness.robustness_tests_table(study, tests)
    assert table.iloc[1, 1].endswith("(lower)") and table.iloc[2, 0] == "pump 1 gain step"
    f = report.robustness.robustness_tests_findings(study, tests)
    assert f["rb-tests-changed"] == "4 of 4" and f["rb-tests-changed-all"] == "yes"


def test_the_plant_findings_format_the_analysis_of_both_settings():
    from quadtank import plant

    analyses = {"min": plant.analyse(plant.MINIMUM_PHASE, plant.P_MINUS.v),
                "nmp": plant.analyse(plant.NONMINIMUM_PHASE, plant.P_PLUS.v)}
    v = plant.voltages_for_levels(12.0, 14.0)
    f = report.plant.plant_findings(analyses, v, plant.steady_state(v)[:2])
    assert f["min-mp"] == "yes" and f["nmp-mp"] == "no" and f["mp-consistent"] == "yes"
    assert f["nmp-rhp-zero"] > 0 and f["zeros-closed-form-err"] < 1e-8 and f["v-12-14-err"] < 1e-8
    assert f["hs-min"] == "(" + ", ".join(f"{x:.2f}" for x in analyses["min"].h) + ")"
    assert report.plant.plant_findings(analyses, v, [12.0, 14.5])["v-12-14-err"] == pytest.approx(0.5)


def test_the_filter_errors_are_formatted_per_tank():
    errors = {"random_walk": np.array([0.08, 0.07, 0.05, 0.04]), "rts": np.array([0.02, 0.02, 0.01, 0.01])}
    f = report.identification.estimate_errors(errors, 0.05, 4, 25)
    assert f["period"] == pytest.approx(0.2) and f["horizon-s"] == pytest.approx(5.0)
    assert f["kf-rts"] == "0.020, 0.020, 0.010, 0.010" and f["kf-random_walk-h1"] == pytest.approx(0.08)


def test_certificate_findings_set_what_the_grid_checks_beside_what_is_proven():
    from quadtank import koopman

    checked, proven = _Ident(0.99945, 8), _Ident(0.99833, 8, rate=0.99841, action="constrained", regressor="stable_ridge")
    none = koopman.Certificate(False, float("inf"), None, 0.99945, 0.0, 6.0)
    scores = {"checked": {"headline": {"bilinear_koopman": _scores(0.3, 99.407)}},
              "proven": {"headline": {"bilinear_koopman": _scores(0.2, 99.487)}}}
    f = report.generalisation.certificate_findings(checked, proven, none, scores)
    assert f == {"cert-free-worst": 0.99945, "cert-free-corner-rho": 0.99945, "cert-free-certified": "no",
                 "cert-free-min-vaf": "99.41", "cert-action": "constrained", "cert-regressor": "stable_ridge",
                 "cert-rho": 0.99841, "cert-worst": 0.99833, "cert-n-obs": 8, "cert-min-vaf": "99.49"}


def test_a_cluster_that_is_slower_is_not_called_a_speed_up():
    from quadtank.report import statistics

    faster = statistics.cluster_findings({"workers": [1, 2], "wall_time": [8.0, 5.0], "runs": 8, "identical": True})
    slower = statistics.cluster_findings({"workers": [1, 2], "wall_time": [5.0, 10.0], "runs": 8, "identical": True})
    assert faster["speed-dask-verdict"] == "a speed-up of 1.60"
    assert slower["speed-dask-verdict"] == "no speed-up (the larger cluster took 2.00 times as long)"
    assert slower["speed-dask-gain"] == "0.50"


def test_the_rig_chapters_tables_and_findings_format_what_was_compared():
    import pandas as pd

    from quadtank.report import rig

    compared = {"DPID": {"rmse_rig": 0.48701, "rmse_sim": 0.47031, "ratio": 1.0355, "steps": 1500,
                         "deadline_misses": 3, "bad_readings": 0, "latency_p50_ms": 2.271, "latency_p99_ms": 3.83,
                         "latency_max_ms": 7.444}}
    table = rig.comparison_table(compared)
    assert table.iloc[0].tolist() == ["DPID", "0.4870", "0.4703", "1.036"]
    deadlines = rig.deadline_table(compared)
    assert deadlines.iloc[0].tolist() == ["DPID", 1500, 3, 0, "2.27", "3.83", "7.44"]
    found = rig.rig_findings({"dpid": compared["DPID"]}, 20.0)
    assert found["rig-speed"] == "20" and found["rig-run-dpid-misses"] == 3 and found["rig-sim-dpid-rmse"] == "0.4703"
    assert all(k.startswith("rig-run-") for k in found if "misses" in k or "ratio" in k)
    trace = pd.DataFrame({"wall": [0.0, 0.5, 1.01, 1.5], "v1": [3.0, 3.0, 0.0, 0.0], "v2": [3.0, 3.0, 0.0, 0.0],
                          "watchdog_tripped": [False, False, True, True]})
    assert rig.watchdog_findings(trace, 1.0) == {"rig-watchdog": "1", "rig-run-trip-wall": "1.01",
                                                 "rig-run-pumps-after": "0.0"}
    quiet = trace.assign(watchdog_tripped=False)
    assert rig.watchdog_findings(quiet, 1.0)["rig-run-trip-wall"] == "never"
