"""The command line, python -m quadtank (quadtank.__main__)."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import optuna
import pytest

from quadtank.cli import main
from quadtank.core import cache, casadi_tools
from quadtank.data import dataset, signals
from quadtank.loop import results
from quadtank.sysid import experiment, tuning


def test_cli_writes_dataset(tmp_path, capsys):
    out = tmp_path / "data.csv"
    assert main(["data", "--out", str(out), "--seed", "3"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["samples"] == 100001 and report["seed"] == 3
    d = dataset.IdentificationData.from_csv(out)
    np.testing.assert_allclose(d.v_cmd[0], signals.make_rng(3).uniform(0, 6, 2), rtol=1e-9)



def test_cli_rejects_bad_seed(tmp_path):
    r = subprocess.run([sys.executable, "-m", "quadtank", "data", "--out", str(tmp_path / "x.csv"), "--seed", "-1"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "seed" in r.stderr
    assert not (tmp_path / "x.csv").exists()



def test_cli_identify_prints_table_iii_json(capsys):
    assert main(["identify", "--fast", "--json", "--seed", "3"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_observables"] == 8 and out["protocol"] == "paper" and out["filter"] == "rts"
    assert out["koopman"]["families"] == "torricelli"
    assert out["pinn"]["scaling"] == "box" and out["pinn"]["collocation"] == 2000  # the collocation PINN, fast mode
    assert main(["identify", "--fast", "--json", "--seed", "3", "--pinn", "table2", "--no-pinn"]) == 0
    assert json.loads(capsys.readouterr().out)["pinn"]["scaling"] == "data"
    # the short test record cannot pin down a model stable over the whole box: it is kept and its radius reported
    assert out["stability"] == {"mode": "off", "action": "kept", "regressor": "ridge",
                                "requested_worst_spectral_radius": out["worst_spectral_radius"]}
    assert set(out["models"]) >= {"bilinear_koopman", "linear_koopman", "linearization", "pinn"}
    assert set(out["models"]["pinn"]) == {"h1", "h2", "h3", "h4"}
    assert set(out["depths"]) == {"one_step", "horizon", "free_run"}
    assert out["headline_depth"]["pinn"] == "one_step_training"



def test_cli_identify_table_ii_is_replaced_when_unstable_unless_stability_is_off(capsys):
    """On the paper's record (no PINN): Table II's unstable model is kept only when asked to."""
    args = ["identify", "--json", "--protocol", "holdout", "--koopman", "table2", "--no-pinn"]
    assert main(args + ["--stability", "off"]) == 0
    kept = json.loads(capsys.readouterr().out)
    assert "pinn" not in kept["models"] and "pinn" not in kept["fit_seconds"]
    assert kept["n_observables"] == 32 and kept["stability"]["action"] == "kept" and kept["worst_spectral_radius"] > 1.0
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["stability"] == {"mode": "enforce", "action": "fallback", "regressor": "ridge",
                                "requested_worst_spectral_radius": kept["worst_spectral_radius"]}
    assert out["certificate"]["certified"] is True
    assert out["worst_spectral_radius"] < 1.0 and out["koopman"]["families"] == "torricelli" and out["n_observables"] == 8
    assert min(s["vaf"] for s in out["models"]["bilinear_koopman"].values()) >= 99.0 and not out["diverged"]


def test_cli_identify_can_tune_the_koopman_settings_first(capsys, tmp_path):
    storage = f"sqlite:///{tmp_path / 'cli.db'}"
    assert main(["identify", "--fast", "--json", "--seed", "3", "--filter", "rts", "--koopman-trials", "2",
                 "--storage", storage]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    study = optuna.load_study(study_name=optuna.get_all_study_names(storage)[0], storage=storage)
    assert len(study.trials) == 2 and out["filter"] == "rts"
    assert study.trials[0].params["families"] == "paper"  # the dictionary space, from Table II
    # on the short record both trials run away in their free run: no setting of the study is usable,
    # so the default settings are used, and said so
    assert study.best_value >= tuning.PENALTY
    assert "every one of the study's 2 trials diverged" in captured.err
    assert out["koopman"] == dataclasses.asdict(experiment.DEFAULT_KOOPMAN)
    assert main(["identify", "--fast", "--json", "--koopman-trials", "-1"]) == 2
    assert "--koopman-trials must be between 0 and" in capsys.readouterr().err



def test_cli_reports_bad_arguments_cleanly():
    proc = subprocess.run([sys.executable, "-m", "quadtank", "identify", "--protocol", "bogus"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "invalid choice" in proc.stderr



def test_cli_control_prints_table_v_metrics(capsys):
    assert main(["control", "--controller", "dpid", "--scenario", "steps", "--duration", "100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("rmse", "nrmse", "ise", "rtf", "solve_time_median_ms", "solver_failures", "steps"):
        assert key in out
    assert out["steps"] == 500 and out["solver_failures"] == 0
    assert main(["control", "--controller", "dpid", "--scenario", "sine", "--duration", "-5", "--json"]) == 2



def test_cli_control_with_an_identified_model_in_fast_mode(capsys, tmp_path, monkeypatch):
    """The whole path: fast record, Optuna-tuned Koopman settings, fit, NMPC, closed loop, saved run."""

    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "cache"))
    path = tmp_path / "run.npz"
    assert main(["control", "--controller", "bilinear_koopman", "--scenario", "sine", "--fast", "--json",
                 "--save", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["steps"] == 300 and out["solver_failures"] == 0 and out["mode"] == "rti"
    assert out["constraint_violation"]["bounds"] == 0.0 and out["constraint_violation"]["slew"] <= 1e-12
    res = results.load(path)
    assert results.performance(res)["rmse"] == pytest.approx(out["rmse"])



def test_cli_batch_prints_table_v(capsys, tmp_path):
    import json

    from quadtank.cli import main

    assert main(["batch", "--scenario", "sine", "--seeds", "3", "--controllers", "dpid", "--duration", "40",
                 "--dir", str(tmp_path), "--jobs", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    row = out["controllers"]["dpid"]
    for metric in ("rmse", "nrmse", "ise", "rtf"):
        assert set(row[metric]) == {"mean", "std", "ci99", "values"} and len(row[metric]["values"]) == 3
        assert row[metric]["ci99"][0] <= row[metric]["mean"] <= row[metric]["ci99"][1]
    assert main(["batch", "--scenario", "sine", "--seeds", "1", "--controllers", "dpid", "--json"]) == 2


def test_cli_control_runs_either_real_time_iteration_with_the_same_result(capsys):
    args = ["control", "--controller", "linearization", "--scenario", "steps", "--duration", "30", "--json"]
    assert main(args) == 0
    fused = json.loads(capsys.readouterr().out)
    assert main(args + ["--rti", "sqpmethod"]) == 0
    reference = json.loads(capsys.readouterr().out)
    # compiled by default where a C compiler is found; sqpmethod's derivatives only when asked
    assert (fused["rti"], reference["rti"]) == ("fused", "sqpmethod")
    assert (fused["jit"], reference["jit"]) == (casadi_tools.can_compile(say=False), False)
    assert main(args + ["--no-jit"]) == 0
    interpreted = json.loads(capsys.readouterr().out)
    assert interpreted["jit"] is False and interpreted["rmse"] == pytest.approx(fused["rmse"], rel=1e-9)
    assert fused["rmse"] == pytest.approx(reference["rmse"], rel=1e-9)
    assert fused["solver_failures"] == reference["solver_failures"] == 0


def test_cli_jit_without_a_compiler_is_one_clear_error(tmp_path):
    import os

    env = {**os.environ, "PATH": str(tmp_path), "CC": ""}
    r = subprocess.run([sys.executable, "-m", "quadtank", "control", "--controller", "oracle", "--scenario", "sine",
                        "--jit", "--duration", "4"], capture_output=True, text=True, env=env)
    assert r.returncode == 2 and r.stderr.startswith("error: jit") and len(r.stderr.strip().splitlines()) == 1


def test_cli_control_on_a_changed_plant_with_the_offset_free_nmpc(capsys):
    args = ["control", "--controller", "linearization", "--scenario", "steps", "--duration", "300", "--json",
            "--plant-params", '{"k1": 3.0, "k2": 3.0}']
    assert main(args) == 0
    paper = json.loads(capsys.readouterr().out)
    assert main(args + ["--offset-free"]) == 0
    free = json.loads(capsys.readouterr().out)
    assert paper["plant_params"] == free["plant_params"] == {"k1": 3.0, "k2": 3.0}
    assert (paper["offset_free"], paper["estimator"]) == (False, "ekf")
    assert (free["offset_free"], free["estimator"]) == (True, "ekf_disturbance")
    assert free["solver_failures"] == 0 and free["rmse"] < paper["rmse"]


@pytest.mark.parametrize("overrides, message", [
    ('{"k9": 3.0}', "unknown field 'k9'"),
    ('{"k1": -3.0}', "k1 must be positive"),
    ('{"gamma1": 1.5}', "gamma1 must lie in"),
    ('{"a1": NaN}', "a1 must be positive and finite"),
    ("[1, 2]", "must be a JSON object"),
    ("{a1: 1}", "must be a JSON object"),
    ('{"a1": 0.08, "a1": 0.09}', "field 'a1' is given twice"),
    ('{"A1": 0.001}', "tank 1 drains with a time constant of"),
])
def test_cli_refuses_bad_plant_overrides_in_one_line(overrides, message):
    for command in (["control", "--controller", "dpid", "--scenario", "steps"],
                    ["batch", "--scenario", "steps", "--controllers", "dpid", "--seeds", "2"]):
        proc = subprocess.run([sys.executable, "-m", "quadtank", *command, "--plant-params", overrides],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and message in proc.stderr, proc.stderr
        assert proc.stderr.startswith("error: --plant-params")


def test_cli_batch_keys_its_runs_by_the_plant_and_the_formulation(capsys, tmp_path):
    base = ["batch", "--scenario", "steps", "--seeds", "2", "--controllers", "dpid", "--duration", "30",
            "--dir", str(tmp_path), "--jobs", "1", "--json"]
    assert main(base) == 0
    assert json.loads(capsys.readouterr().out)["ran"] == 2
    changed = base + ["--plant-params", '{"a1": 0.08}']
    assert main(changed) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["ran"], out["reused"]) == (2, 0)  # another plant: the nominal runs are not reused
    assert main(changed) == 0
    assert json.loads(capsys.readouterr().out)["reused"] == 2
    assert main(changed + ["--offset-free"]) == 0
    assert json.loads(capsys.readouterr().out)["ran"] == 2


def test_cli_runs_the_nonminimum_phase_setting_with_its_crossed_dpid(capsys, tmp_path):
    args = ["control", "--controller", "dpid", "--scenario", "long_steps", "--duration", "60", "--json", "--plant",
            "nonminimum"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plant"] == "nonminimum" and out["solver_failures"] == 0
    base = ["batch", "--scenario", "long_steps", "--seeds", "2", "--controllers", "dpid", "--duration", "30",
            "--dir", str(tmp_path), "--jobs", "1", "--json"]
    assert main(base) == 0
    assert json.loads(capsys.readouterr().out)["ran"] == 2
    assert main(base + ["--plant", "nonminimum"]) == 0  # another plant, start and DPID: nothing reused
    out = json.loads(capsys.readouterr().out)
    assert (out["ran"], out["reused"], out["plant"]) == (2, 0, "nonminimum")
    saved = tmp_path / "run.npz"
    assert main(["control", "--controller", "oracle", "--scenario", "long_steps", "--duration", "20", "--plant",
                 "nonminimum", "--offset-free", "--steady-weight", "1e6", "--save", str(saved), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["steady_weight"] == 1e6 and out["offset_free"] is True
    from quadtank import plant
    from quadtank.loop import results

    run = results.load(str(saved))
    np.testing.assert_allclose(run.h[0], plant.steady_state(plant.P_PLUS.v, plant.NONMINIMUM_PHASE), atol=1e-9)


@pytest.mark.parametrize("extra, message", [
    (["--plant", "upside"], "--plant: invalid choice"),
    (["--steady-weight", "-1"], "--steady-weight: must be a finite number >= 0"),
    (["--steady-weight", "nan"], "--steady-weight: must be a finite number >= 0"),
    (["--plant-params", '{"gamma1": 0.3, "gamma2": 0.3}'], "leaves the minimum-phase setting"),
])
def test_cli_refuses_a_bad_setting_in_one_line(extra, message):
    proc = subprocess.run([sys.executable, "-m", "quadtank", "control", "--controller", "dpid", "--scenario", "steps",
                           *extra], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr


def test_cli_cache_info_and_clear(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("QUADTANK_CACHE", str(tmp_path / "c"))
    assert main(["batch", "--scenario", "steps", "--seeds", "2", "--controllers", "dpid", "--duration", "10",
                 "--json"]) == 0
    capsys.readouterr()
    assert main(["cache", "info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["folder"] == str(tmp_path / "c") and info["kinds"]["batch"]["files"] == 2
    assert info["kinds"]["batch"]["bytes"] > 0
    assert main(["cache", "clear", "--kind", "batch", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["removed"]["batch"]["files"] == 2
    assert main(["cache", "info", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["kinds"]["batch"]["files"] == 0
    assert main(["cache", "info", "--kind", "pinn"]) == 2
    assert capsys.readouterr().err.strip() == "error: --kind: only with clear"


@pytest.mark.parametrize("extra", [["--mode", "converged"], ["--rti", "sqpmethod"], ["--steady-weight", "10"],
                                   ["--offset-free"]])
def test_cli_refuses_an_nmpc_option_for_the_dpid(extra, capsys):
    assert main(["control", "--controller", "dpid", "--scenario", "steps", "--duration", "5", *extra]) == 2
    assert capsys.readouterr().err.strip() == f"error: {extra[0]}: an NMPC option; the DPID does not take it"


def test_cli_runs_the_dpid_behind_the_disturbance_ekf_when_asked_by_name(capsys):
    """--offset-free is an NMPC formulation (refused for the DPID); the estimator is chosen by its own option."""
    assert main(["control", "--controller", "dpid", "--scenario", "steps", "--duration", "5", "--estimator",
                 "ekf_disturbance", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["offset_free"] is False and out["estimator"] == "ekf_disturbance"


@pytest.mark.parametrize("argv, message", [
    (["identify", "--storage", "garbage://x", "--koopman-trials", "2"], "error: storage: cannot open garbage://x"),
    (["identify", "--storage", "sqlite:////tmp/x.db"], "error: --storage: it holds the Koopman study"),
    (["identify", "--koopman-trials", "1000000000"], "error: --koopman-trials must be between 0 and 10000"),
    (["tune", "--model", "koopman", "--trials", "1000000000"], "error: --trials must be between 1 and 10000"),
    (["tune", "--model", "koopman", "--storage", "garbage://x"], "error: storage: cannot open garbage://x"),
])
def test_cli_refuses_a_bad_study_request_before_any_work(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1, err


def test_cli_identify_in_fast_mode_honours_an_explicit_stability_request(capsys):
    assert main(["identify", "--fast", "--no-pinn", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["stability"]["mode"] == "off"  # the short record's default
    # what is proven, beside what the grid checks: nothing, for a model that grows at a corner of the box
    assert out["worst_spectral_radius"] > 1.0 and out["certificate"]["certified"] is False
    assert out["certificate"]["rho"] is None and out["certificate"]["corner_spectral_radius"] > 1.0
    # asked for explicitly, stability is enforced: the same settings fitted under the certificate's constraint
    assert main(["identify", "--fast", "--no-pinn", "--stability", "enforce", "--json"]) == 0
    enforced = json.loads(capsys.readouterr().out)
    assert enforced["stability"] == {"mode": "enforce", "action": "constrained", "regressor": "stable_ridge",
                                     "requested_worst_spectral_radius": out["worst_spectral_radius"]}
    assert enforced["certificate"]["certified"] is True and enforced["worst_spectral_radius"] < 1.0
    assert enforced["koopman"] == out["koopman"] and enforced["n_observables"] == out["n_observables"]
    assert enforced["certificate"]["rho"] < 1.0 and not enforced["diverged"]


@pytest.mark.parametrize("variable, value, message", [
    ("QUADTANK_THREADS", "x", "$QUADTANK_THREADS must be a positive integer"),
    ("QUADTANK_PINN_SEED", "-3", "QUADTANK_PINN_SEED must be a non-negative integer"),
    ("QUADTANK_FAST", "maybe", "QUADTANK_FAST must be"),
])
def test_cli_checks_the_environment_before_any_work(variable, value, message, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(variable, value)
    out = tmp_path / "record.csv"
    assert main(["data", "--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith(f"error: {message}") and not out.exists()
