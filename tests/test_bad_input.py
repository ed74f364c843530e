"""Off the paper's path: a bad request is refused with a clear error, and a result is never silently wrong.

One test per class of defect: runs reused for a request they do not
answer, NaN turned into a number, an invalid controller output reaching the
plant, a record that is not a record, studies that mix, surprise work, and
unbounded work from one argument.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from quadtank import controllers, estimation, models, nmpc, plant
from quadtank.cli import main
from quadtank.core import roles
from quadtank.data import dataset, references
from quadtank.loop import results, simulator
from quadtank.studies import batch
from quadtank.studies.runspec import RunSpec
from quadtank.sysid import identification, storage, tuning
from quadtank.sysid.storage import StudySettings

SHORT = simulator.LoopConfig(duration=20.0)


def _cli(*args):
    """Run the command line in a subprocess: (return code, stdout, stderr)."""
    proc = subprocess.run([sys.executable, "-m", "quadtank", *args], capture_output=True, text=True, timeout=600)
    return proc.returncode, proc.stdout, proc.stderr


# ----- batches reuse a run only for the request it answers -------------------------------------------
def test_a_batch_reruns_runs_that_do_not_match_the_request(tmp_path, fitted):
    lin = {"linearization": fitted["linearization"]}
    a = batch.run_batch(RunSpec("sine", loop=SHORT), lin, ("linearization", "dpid"), seeds=(0, 1), directory=tmp_path,
                        n_jobs=1, progress=False)
    assert (a["ran"], a["reused"]) == (4, 0)
    same = batch.run_batch(RunSpec("sine", loop=SHORT), lin, ("linearization", "dpid"), seeds=(0, 1), directory=tmp_path,
                           n_jobs=1, progress=False)
    assert (same["ran"], same["reused"]) == (0, 4) and same["metrics"] == a["metrics"]
    longer = batch.run_batch(RunSpec("sine", loop=simulator.LoopConfig(duration=30.0)), lin, ("dpid",), seeds=(0, 1),
                             directory=tmp_path, n_jobs=1, progress=False)
    assert (longer["ran"], longer["reused"]) == (2, 0)  # 20 s runs never stand in for 30 s ones
    assert results.load(tmp_path / batch.run_name("sine", "dpid", 0)).steps == 150


def test_the_run_key_covers_the_model_and_its_plant():
    loop, cfg = simulator.LoopConfig(), nmpc.NMPCConfig()
    key = lambda m, **kw: batch.run_key("oracle", m, kw.get("seed", 0),  # noqa: E731
                                        RunSpec(kw.get("scenario", "steps"), kw.get("loop", loop), cfg))
    mp = models.PlantModel(plant.MINIMUM_PHASE, dt=0.2, substeps=4)
    nmp = models.PlantModel(plant.NONMINIMUM_PHASE, dt=0.2, substeps=4)
    assert key(mp) == key(models.PlantModel(plant.MINIMUM_PHASE, dt=0.2, substeps=4))
    assert key(mp) != key(nmp)
    lin = [models.LinearizedModel(plant.linearize(plant.steady_state(v), v, dt=0.2)) for v in ([3.0, 3.0], [2.0, 4.0])]
    assert key(lin[0]) != key(lin[1])
    assert key(mp) != key(mp, seed=1) and key(mp) != key(mp, scenario="sine")
    assert key(mp) != key(mp, loop=simulator.LoopConfig(estimator="random_walk"))
    assert key(mp) != key(mp, loop=simulator.LoopConfig(sigma_y=0.2))


def test_a_damaged_run_file_is_run_again(tmp_path, capsys):
    out = batch.run_batch(RunSpec("sine", loop=SHORT), None, ("dpid",), seeds=(0, 1), directory=tmp_path, n_jobs=1,
                          progress=False)
    path = tmp_path / batch.run_name("sine", "dpid", 1)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match="not a readable quadtank closed-loop result"):
        results.load(path)
    again = batch.run_batch(RunSpec("sine", loop=SHORT), None, ("dpid",), seeds=(0, 1), directory=tmp_path, n_jobs=1,
                            progress=False)
    assert (again["ran"], again["reused"]) == (1, 1)
    assert again["metrics"]["dpid"]["rmse"] == out["metrics"]["dpid"]["rmse"]
    assert f"batch: {path} is run again: path: {path} is not a readable" in capsys.readouterr().err


@pytest.mark.parametrize("kwargs, field", [(dict(seeds=[0.5, 1.7]), "seeds"), (dict(seeds=[-1, 2]), "seeds"),
                                           (dict(seeds=range(10**9)), "seeds"), (dict(n_jobs=1000), "n_jobs"),
                                           (dict(controllers=("pinn",)), "fitted")])
def test_batch_arguments_are_checked_before_any_run(tmp_path, kwargs, field):
    args = {"controllers": ("dpid",), "seeds": (0, 1), **kwargs}
    with pytest.raises(ValueError, match=field):
        batch.run_batch(RunSpec("sine", loop=SHORT), None, args.pop("controllers"), directory=tmp_path, **args)
    assert list(tmp_path.iterdir()) == []


# ----- NaN never turns into a number ----------------------------------------------------------------
def test_the_plant_keeps_nan_a_nan():
    step = plant.step_function(dt=0.2)
    assert np.all(np.isnan(np.array(step([12.0, 12.0, 2.0, 2.0], [np.nan, np.nan]))))
    assert np.isnan(np.array(step([12.0, np.nan, 2.0, 2.0], [3.0, 3.0]))[1])
    with pytest.raises(ValueError, match="finite"):  # the numpy backend refuses NaN outright
        plant.rk4(np.array([np.nan, 1.0, 1.0, 1.0]), np.array([3.0, 3.0]), 0.2)
    # the numbers are unchanged where they are numbers: an empty tank stays empty, a full one drains
    out = np.array(step([0.0, 12.0, 0.0, 2.0], [0.0, 0.0])).ravel()
    assert out[0] == 0.0 and out[2] == 0.0 and 0.0 < out[1] < 12.0 and np.all(np.isfinite(out))


@pytest.mark.parametrize("make", [lambda: estimation.LoopEKF(plant.P_MINUS.h, 0.2),
                                  lambda: estimation.LoopRandomWalk(plant.P_MINUS.h),
                                  lambda: estimation.LoopRaw(plant.P_MINUS.h)])
def test_estimators_reject_a_nan_measurement(make):
    est = make()
    with pytest.raises(ValueError, match="z must be finite"):
        est.step([np.nan, 12.0, 2.0, 2.0], [3.0, 3.0])
    assert np.all(np.isfinite(est.x))


@pytest.mark.parametrize("kwargs, field", [(dict(u_low=6.0, u_high=1.0), "u_low"), (dict(u_low=np.nan), "u_low"),
                                           (dict(u_high=np.inf), "u_high"), (dict(duration=0.2), "duration"),
                                           (dict(duration=1e9), "duration"), (dict(dt=100.0), "dt")])
def test_loop_settings_are_checked(kwargs, field):
    with pytest.raises(ValueError, match=field):
        simulator.LoopConfig(**kwargs)


class _Bad:
    """A controller that returns what a broken solver might."""

    name, dt, preview, du_max = "bad", 0.2, 0, 0.5

    def __init__(self, output):
        self.output = output

    def reset(self, h, u):
        self.k = 0

    def control(self, h_est, u_prev, r_window):
        self.k += 1
        if self.k % 2 == 0:
            return roles.Decision(u_prev.copy())  # every other sample a valid decision
        if self.output == "raise":
            raise RuntimeError("solver exploded")
        u = {"nan": [np.nan, 3.0], "box": [7.0, 3.0], "slew": u_prev + 1.0}[self.output]
        return roles.Decision(np.asarray(u, dtype=float))


@pytest.mark.parametrize("output, status", [("nan", "non-finite"), ("box", "outside"), ("slew", "slew"),
                                            ("raise", "raised RuntimeError")])
def test_an_invalid_controller_output_never_reaches_the_plant(output, status):
    res = simulator.run(_Bad(output), references.step_cascade, SHORT)
    assert res.failures == 50 and all(status in s for s in res.status[::2])
    assert np.all(np.isfinite(res.u)) and np.all(np.isfinite(res.h))
    np.testing.assert_array_equal(res.u, np.tile(plant.P_MINUS.v, (100, 1)))  # held, within every limit
    assert results.constraint_violation(res) == {"bounds": 0.0, "slew": 0.0}


# ----- a record is a record -------------------------------------------------------------------------
def _record(tmp_path, edit):
    data = dataset.generate(dataset.ExcitationConfig(duration=20.0, split=10.0))
    a = edit(data.to_array())
    path = tmp_path / "r.csv"
    path.write_text(",".join(dataset.COLUMNS) + "\n" + "\n".join(",".join(f"{x:.10g}" for x in row) for row in a))
    return path


@pytest.mark.parametrize("edit, message", [
    (lambda a: a[::-1], "increase"),
    (lambda a: np.vstack([a[:5], a[6:]]), "uniform"),
    (lambda a: np.where(np.arange(a.shape[1]) == 9, -1.0, a), "non-negative"),
    (lambda a: a[:50], "split"),
])
def test_a_csv_that_is_not_a_record_is_refused(tmp_path, edit, message):
    with pytest.raises(ValueError, match=message):
        dataset.IdentificationData.from_csv(_record(tmp_path, edit), split=10.0)


def test_empty_and_truncated_csv_files_get_one_clear_message(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(ValueError, match="empty file"):
        dataset.IdentificationData.from_csv(empty)
    path = _record(tmp_path, lambda a: a)
    path.write_text(path.read_text()[:-20])
    with pytest.raises(ValueError, match="truncated"):
        dataset.IdentificationData.from_csv(path, split=10.0)


# ----- studies do not mix, and a resumed study continues ---------------------------------------------
def test_a_study_name_is_bound_to_its_kind_data_and_settings(data, tmp_path):
    storage = f"sqlite:///{tmp_path / 's.db'}"
    h_est = identification.estimate(data, "random_walk")
    tuning.tune_koopman(data, h_est, n_trials=2, settings=StudySettings(storage=storage, study_name="mine"))
    with pytest.raises(ValueError, match="study_name: 'mine' already holds a koopman study"):
        tuning.tune_koopman(data, identification.estimate(data, "none"), n_trials=2,
                            settings=StudySettings(storage=storage, study_name="mine"))
    with pytest.raises(ValueError, match="study_name"):
        tuning.tune_pinn(data, h_est, n_trials=1, settings=StudySettings(storage=storage, study_name="mine"), adam_epochs=1,
                         lbfgs_iterations=0)


def test_a_resumed_study_proposes_new_candidates(data, tmp_path):
    storage = f"sqlite:///{tmp_path / 'r.db'}"
    h_est = identification.estimate(data, "random_walk")
    tuning.tune_koopman(data, h_est, n_trials=4, settings=StudySettings(storage=storage))
    study = tuning.tune_koopman(data, h_est, n_trials=8, settings=StudySettings(storage=storage))
    params = [tuple(sorted(t.params.items())) for t in study.trials]
    assert len(params) == 8 and len(set(params)) == 8


@pytest.mark.parametrize("url", ["postgresql://nobody@127.0.0.1:1/none", "notadb://x", "sqlite:////no/such/dir/x.db"])
def test_a_bad_storage_url_is_one_clear_error(data, url):
    with pytest.raises(ValueError, match="^storage: "):
        tuning.tune_koopman(data, identification.estimate(data, "none"), n_trials=1, settings=StudySettings(storage=url))


# ----- no surprise work; bounded work ---------------------------------------------------------------
def test_an_oracle_nmpc_builds_no_study_and_no_pinn(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("QUADTANK_CACHE", str(tmp_path / "cache"))
    assert main(["control", "--controller", "oracle", "--scenario", "steps", "--fast", "--duration", "10",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["steps"] == 50
    assert not (tmp_path / "cache" / "pinn").exists() and not (tmp_path / "cache" / "optuna.db").exists()


@pytest.mark.parametrize("args, field", [
    (["control", "--controller", "pinn", "--scenario", "steps", "--seed", "-1"], "seed"),
    (["control", "--controller", "dpid", "--scenario", "steps", "--duration", "0.05"], "duration"),
    (["control", "--controller", "dpid", "--scenario", "steps", "--duration", "0"], "duration"),
    (["batch", "--scenario", "steps", "--controllers", "dpid", "--duration", "0"], "duration"),
    (["batch", "--scenario", "steps", "--controllers", "dpid", "--seeds", "1000000000"], "seeds"),
    (["batch", "--scenario", "steps", "--controllers", "dpid", "--jobs", "1000"], "jobs"),
    (["control", "--controller", "dpid", "--scenario", "steps", "--offset-free"], "--offset-free"),
    (["control", "--controller", "dpid", "--scenario", "steps", "--duration", "0.7"], "duration"),
    (["control", "--controller", "dpid", "--scenario", "steps", "--plant-params", '{"height": 1}'], "above the tanks' rim"),
    (["control", "--controller", "dpid", "--scenario", "steps", "--plant-params", '{"height": 1e-9}'], "h0: the loop"),
    (["control", "--controller", "dpid", "--scenario", "steps", "--plant-params", '{"k1": 1e300}', "--duration", "20"],
     "params: the simulated plant diverged"),
    (["control", "--controller", "dpid", "--scenario", "steps", "--plant-params", '{"height": 14.0}'],
     "reference: a set-point of 16 cm is at or above the tanks' rim"),
])
def test_bad_arguments_end_with_rc_2_and_one_line(args, field):
    rc, out, err = _cli(*args)
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and field in lines[0], err


def test_unbounded_work_is_refused_with_the_limit():
    with pytest.raises(ValueError, match=f"at most {nmpc.MAX_HORIZON}"):
        nmpc.NMPCConfig(horizon=2000)
    with pytest.raises(ValueError, match="substeps"):
        estimation.LoopEKF(plant.P_MINUS.h, dt=1e9)
    with pytest.raises(ValueError, match="dt"):
        plant.simulate(plant.P_MINUS.h, [[3.0, 3.0]], dt=100.0)
    assert controllers.make_controller("dpid").name == "dpid"


# ----- output paths, damaged caches and files -------------------------------------------------------
@pytest.mark.parametrize("option", ["--out", "--save", "--dir"])
def test_an_unusable_output_path_is_refused_before_the_work(tmp_path, option):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    target = {"--out": str(blocker / "r.csv"), "--save": str(tmp_path), "--dir": str(blocker)}[option]
    args = {"--out": ["data", "--out", target],
            "--save": ["control", "--controller", "dpid", "--scenario", "steps", "--save", target],
            "--dir": ["batch", "--scenario", "steps", "--controllers", "dpid", "--seeds", "2", "--dir", target]}[option]
    rc, out, err = _cli(*args)
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert option.strip("-") in err and ".tmp" not in err


def test_a_cache_folder_that_is_a_file_is_named(tmp_path, monkeypatch):
    from quadtank.core import cache

    bad = tmp_path / "file"
    bad.write_text("")
    monkeypatch.setenv(cache.CACHE_ENV, str(bad))
    with pytest.raises(ValueError, match="QUADTANK_CACHE: .* is a file"):
        cache.cache_dir()


def test_a_damaged_study_cache_is_set_aside_and_rebuilt(data, tmp_path, monkeypatch, capsys):
    from quadtank.core import cache

    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "c"))
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "optuna.db").write_bytes(b"not a database" * 100)
    study = tuning.tune_koopman(data, identification.estimate(data, "none"), n_trials=1)
    assert len(study.trials) == 1
    assert any(p.name.startswith("optuna.db.damaged-") for p in (tmp_path / "c").iterdir())
    assert "is damaged (" in capsys.readouterr().err


def test_a_locked_study_cache_is_waited_for_never_set_aside(tmp_path, monkeypatch, capsys):
    import sqlite3

    from quadtank.core import cache

    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "c"))
    url = cache.optuna_storage()
    storage._storage(url)  # the tables exist
    monkeypatch.setattr("quadtank.sysid.storage.SQLITE_TIMEOUT", 0.2)
    monkeypatch.setattr("quadtank.sysid.storage.LOCK_WAIT", 0.5)
    holder = sqlite3.connect(tmp_path / "c" / "optuna.db", isolation_level=None)
    holder.execute("BEGIN EXCLUSIVE")  # another process writing
    try:
        with pytest.raises(ValueError, match="storage: .* stayed locked by another process"):
            storage._storage(url)
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    assert "is locked by another process; waiting" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "c").iterdir() if "damaged" in p.name] == []
    storage._storage(url)  # and it opens once the lock is gone


def test_a_damaged_pinn_file_is_one_clear_error(tmp_path):
    import torch

    from quadtank.models import pinn

    path = tmp_path / "net.pt"
    torch.save({"format": "quadtank-pinn-1", "weights": []}, path)
    with pytest.raises(ValueError, match="damaged PINN file: it lacks"):
        pinn.load(path)
    path.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a readable quadtank PINN file") as err:
        pinn.load(path)
    assert "weights_only=False" not in str(err.value) and "pickle" not in str(err.value)


# ----- physics and requests checked at the door ------------------------------------------------------
@pytest.mark.parametrize("call, message", [
    (lambda: plant.derivatives([12.0, -5.0, 2.0, 2.0], [3.0, 3.0]), "h: levels lie in"),
    (lambda: plant.derivatives([12.0, 1e300, 2.0, 2.0], [3.0, 3.0]), "h: levels lie in"),
    (lambda: plant.derivatives([True, False, True, True], [3.0, 3.0]), "h must hold real numbers, got booleans"),
    (lambda: plant.derivatives(plant.P_MINUS.h, [1e300, 3.0]), "v: pump voltages are at most"),
    (lambda: plant.derivatives(plant.P_MINUS.h, [3.0 + 1j, 3.0]), "v must hold real numbers, got complex"),
    (lambda: plant.simulate(plant.P_MINUS.h, [[-1.0, 3.0]], dt=0.2), "v: pump voltages cannot be negative"),
    (lambda: plant.simulate([-1.0, 1.0, 1.0, 1.0], [[3.0, 3.0]], dt=0.2), "h0: levels lie in"),
    (lambda: plant.rk4([1e300, 1.0, 1.0, 1.0], [3.0, 3.0], 0.2), "h: levels lie in"),
    (lambda: simulator.LoopConfig(u0=(-1.0, 3.0)), "u0 must be two voltages in"),
    (lambda: simulator.LoopConfig(u0=(3.0, 5.0), u_high=4.0), "never clipped"),
    (lambda: simulator.LoopConfig(u_high=1e300), "u_high at most"),
    (lambda: simulator.LoopConfig(h0=(1e300, 1.0, 1.0, 1.0)), "h0 must be four levels"),
    (lambda: simulator.LoopConfig(duration=0.7), "whole number of samples"),
    (lambda: nmpc.NMPCConfig(u_high=1e300), "u_high: pump voltages are at most"),
    (lambda: nmpc.NMPCConfig(level_max=1e-300), "level_max must be a level"),
    (lambda: nmpc.NMPCConfig(mode="converged", max_iter=10**9), "max_iter must be at most"),
    (lambda: nmpc.NMPCConfig(mode="converged", tol=1e-300), "tol must be at least"),
    (lambda: dataset.ExcitationConfig(v_high=1e300), "v_high <="),
    (lambda: references.sinusoid(1e300), "t: a sinusoid.s times lie within"),
])
def test_quantities_outside_their_domain_are_refused(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_the_torch_path_refuses_the_voltages_the_numpy_path_refuses():
    import torch

    h = torch.tensor([[12.0, 12.0, 2.0, 2.0]], dtype=torch.float64)
    for v in ([-1.0, 3.0], [3.0, 11.0]):
        with pytest.raises(ValueError, match="v: pump voltages lie in"):
            plant.derivatives(h, torch.tensor([v], dtype=torch.float64))
    rates = plant.derivatives(h, torch.tensor([[3.0, 3.0]], dtype=torch.float64)).numpy()
    np.testing.assert_allclose(rates, plant.derivatives(h.numpy(), [3.0, 3.0]), rtol=1e-12)


def test_a_stage_below_an_empty_tank_integrates_as_before():
    """RK4's stages may dip below 0 near an empty tank: the rates see max(h, 0), as they always did."""
    h = np.array([0.0, 1e-4, 0.0, 0.0])
    out = plant.rk4(h, [0.0, 0.0], 0.2)
    assert np.all(out >= 0) and np.all(np.isfinite(out))


def test_a_plant_change_that_no_sample_meets_is_refused():
    change = simulator.PlantChange(9.9, plant.MINIMUM_PHASE)  # the last sample of a 10 s run is at 9.8 s
    with pytest.raises(ValueError, match="never applied"):
        simulator.run(controllers.make_controller("dpid"), references.step_cascade,
                      simulator.LoopConfig(duration=10.0), truth=simulator.SimulatedPlant(change=change))


def test_a_fit_with_fewer_transitions_than_unknowns_or_overflowing_regressors_is_refused():
    from quadtank import koopman

    h = np.tile(plant.P_MINUS.h, (3, 1)) + np.arange(3)[:, None]
    with pytest.raises(ValueError, match="2 transitions cannot determine 14 unknowns"):
        koopman.fit_bilinear(h, np.full((3, 2), 3.0), koopman.Dictionary(koopman.PAPER_FAMILIES[:1]), alpha=1e-8)
    rng = np.random.default_rng(1)
    huge = (plant.P_MINUS.h + rng.normal(0, 1, (200, 4))) * 1e300
    with pytest.raises(ValueError, match="the lifted record reaches .* its squares overflow"):
        koopman.fit_bilinear(huge, rng.uniform(0, 6, (200, 2)), koopman.Dictionary(koopman.PAPER_FAMILIES[:1]))


def test_a_roster_without_its_student_column_is_refused(tmp_path):
    from quadtank import course

    roster = tmp_path / "roster.csv"
    roster.write_text("name\nAda\nBo\n")
    with pytest.raises(ValueError, match="no 'student' column"):
        course.release("edmd", tmp_path / "out", roster, secret="k")
    assert not (tmp_path / "out").exists()
    import os

    os.mkfifo(tmp_path / "fifo.csv")
    with pytest.raises(ValueError, match="not a regular file \\(a FIFO\\)"):
        course.release("edmd", tmp_path / "out", tmp_path / "fifo.csv", secret="k")


def test_batch_workers_are_capped_whatever_the_environment_says(tmp_path, monkeypatch):
    monkeypatch.setenv("QUADTANK_THREADS", "100")
    got = batch.run_batch(RunSpec("sine", loop=SHORT), None, ("dpid",), seeds=(0,), directory=tmp_path,
                          progress=False)
    assert got["workers"] == 64 and got["ran"] == 1  # the documented cap (and one process for its one run)


def test_stability_checks_are_bounded_and_take_voltages_only():
    from quadtank import koopman

    d = koopman.Dictionary(koopman.PAPER_FAMILIES[:1])
    many = koopman.BilinearKoopman(d, 0.9 * np.eye(4), np.zeros((12, 4, 4)), np.zeros((4, 12)), np.eye(4), 0.2)
    with pytest.raises(ValueError, match="over 12 inputs is a grid of"):
        koopman.worst_spectral_radius(many, 0.0, 6.0, n=3)  # 531 441 points: refused before the first one
    two = koopman.BilinearKoopman(d, 0.9 * np.eye(4), np.zeros((2, 4, 4)), np.zeros((4, 2)), np.eye(4), 0.2)
    for low, high in ((-1.0, 6.0), (0.0, 1e300), (True, 6.0)):
        with pytest.raises(ValueError, match="pump voltages"):
            koopman.worst_spectral_radius(two, low, high)
        with pytest.raises(ValueError, match="pump voltages"):
            koopman.certify(two, low, high)
    with pytest.raises(ValueError, match="tol must be in"):
        koopman.certify(two, 0.0, 6.0, tol=1e-300)
    assert koopman.worst_spectral_radius(two, 0.0, 6.0, n=3)[0] == pytest.approx(0.9)


def test_a_link_under_a_runs_name_is_replaced_never_written_through(tmp_path):
    mine = tmp_path / "notes.txt"
    mine.write_text("my own file\n")
    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / batch.run_name("sine", "dpid", 0)).symlink_to(mine)
    (runs / batch.run_name("sine", "dpid", 1)).symlink_to("/dev/null")
    got = batch.run_batch(RunSpec("sine", loop=SHORT), None, ("dpid",), seeds=(0, 1), directory=runs, n_jobs=1,
                          progress=False)
    assert got["ran"] == 2 and mine.read_text() == "my own file\n"
    for seed in (0, 1):
        path = runs / batch.run_name("sine", "dpid", seed)
        assert not path.is_symlink() and results.load(path).seed == seed


@pytest.mark.parametrize("args, said", [
    (["assignments", "release", "edmd", "--out", "{file}"], "--out: {file} is a file, not a folder"),
    (["assignments", "release", "edmd", "--out", "/proc/1/rel"], "--out: "),
    (["assignments", "grade", "edmd", "{tmp}", "--out", "{tmp}/s.csv", "--feedback", "{file}"],
     "--feedback: {file} is a file, not a folder"),
    (["assignments", "grade", "edmd", "{tmp}", "--out", "{tmp}/s.csv", "--feedback", "/proc/fb"], "--feedback: "),
    (["data", "--out", "{tmp}/" + "r" * 240 + ".csv"], "too long to be written atomically"),
])
def test_output_folders_and_names_that_cannot_be_written_are_refused_first(tmp_path, args, said):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    fill = {"file": str(blocker), "tmp": str(tmp_path)}
    rc, out, err = _cli(*[a.format(**fill) for a in args])
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert said.format(**fill) in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_a_record_that_is_not_a_regular_file_is_refused_without_blocking(tmp_path):
    import os

    os.mkfifo(tmp_path / "record.csv")
    with pytest.raises(ValueError, match="not a regular file \\(a FIFO\\)"):
        dataset.IdentificationData.from_csv(tmp_path / "record.csv")
    with pytest.raises(ValueError, match="not a regular file \\(a directory\\)"):
        dataset.IdentificationData.from_csv(tmp_path)


def test_a_batch_sweeps_only_what_it_left_of_its_own_runs(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    dead = 999_999_999  # no process has this pid
    users = runs / f".notes.txt.{dead}.quadtank-tmp-abc.tmp"  # the package's pattern, another file's name
    stale = runs / f".{batch.run_name('sine', 'dpid', 0)}.{dead}.quadtank-tmp-xyz.tmp"  # a killed write of a run
    users.write_text("mine")
    stale.write_text("half a run")
    batch.run_batch(RunSpec("sine", loop=SHORT), None, ("dpid",), seeds=(0,), directory=runs, n_jobs=1, progress=False)
    assert users.read_text() == "mine" and not stale.exists()


def test_the_dpid_takes_no_jit_and_runs_on_the_virtual_machine():
    from quadtank.controllers import pid

    rc, out, err = _cli("control", "--controller", "dpid", "--scenario", "steps", "--duration", "20", "--no-jit",
                        "--json")
    assert rc == 0, err
    assert json.loads(out)["steps"] == 100
    assert not pid.DecentralizedPID(jit=False).policy(2).compiled
    with pytest.raises(ValueError, match="jit must be"):
        pid.DecentralizedPID(jit="yes")


def test_a_memory_limit_no_kernel_can_start_in_is_refused_before_grading(tmp_path):
    rc, out, err = _cli("assignments", "grade", "edmd", str(tmp_path), "--out", str(tmp_path / "s.csv"),
                        "--memory", "300")
    assert rc == 2 and "memory_mb must be at least 2048 MiB" in err and not (tmp_path / "s.csv").exists()


def test_a_directory_where_a_cache_entry_belongs_is_set_aside_and_the_entry_made(tmp_path, monkeypatch, capsys):
    from quadtank.core import cache, casadi_tools, scales

    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "cache"))
    data = dataset.generate(dataset.ExcitationConfig.at(scales.FAST, seed=3))
    first = identification.estimate(data, "ekf")
    [entry] = (tmp_path / "cache" / "estimates").glob("ekf-*.npy")
    entry.unlink()
    entry.mkdir()
    np.testing.assert_array_equal(identification.estimate(data, "ekf"), first)
    assert entry.is_file() and "set aside" in capsys.readouterr().err
    import casadi as ca

    x = ca.SX.sym("x", 2)
    fun = ca.Function("five_sum", [x], [5 * ca.sum1(x)])
    folder = tmp_path / "lib"
    try:
        casadi_tools.compiler()
    except ValueError:
        return
    casadi_tools.compiled(fun, folder)
    [library] = folder.glob("five_sum-*.so")
    library.unlink()
    library.mkdir()
    casadi_tools._LOADED.clear()
    assert float(casadi_tools.compiled(fun, folder)([1.0, 2.0])) == 15.0 and library.is_file()


def test_a_full_disk_is_one_line_and_leaves_no_temporary_file(tmp_path, monkeypatch, capsys):
    """ENOSPC in the middle of a write: rc 1, one line naming the error, and nothing half-written left."""
    import errno

    from quadtank.data import dataset as ds

    def full(self, path):
        with ds.atomic_write(path, "w") as fh:
            fh.write("t,")
            raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(ds.IdentificationData, "to_csv", full)
    assert main(["data", "--out", str(tmp_path / "r.csv")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"error: {tmp_path / 'r.csv'}: No space left on device" and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("where, said", [("{tmp}", "is a directory"), ("/dev/null", "is not a regular file"),
                                         ("/proc/1/x", "is not writable"), ("{tmp}/bad.log", "not a readable Optuna")])
def test_a_journal_storage_that_is_no_journal_is_one_line_naming_the_storage(tmp_path, where, said):
    (tmp_path / "bad.log").write_text("garbage\n")
    rc, out, err = _cli("tune", "--model", "koopman", "--trials", "1", "--fast", "--storage",
                        "journal:" + where.format(tmp=tmp_path))
    assert rc == 2 and len(err.strip().splitlines()) == 1 and err.startswith("error: storage: ") and said in err, err


def test_a_scheduler_address_that_cannot_be_one_is_refused_at_once():
    """No client is made, so none hangs as it is collected (the 'Exception ignored' traceback it printed)."""
    rc, out, err = _cli("batch", "--scenario", "steps", "--controllers", "dpid", "--seeds", "2", "--scheduler", "garbage")
    assert rc == 2 and err.strip().splitlines() == [
        "error: scheduler: 'garbage' is not a scheduler address such as tcp://127.0.0.1:8786 "
        "(missing port number in address 'garbage')"]


def test_a_fit_to_a_constant_record_is_flagged_rank_deficient():
    from quadtank import koopman

    d = koopman.Dictionary(koopman.PAPER_FAMILIES[:1])
    flat = koopman.fit_bilinear(np.tile(plant.P_MINUS.h, (200, 1)), np.full((200, 2), 3.0), d, alpha=1e-8)
    assert flat.fit_info.rank_deficient and flat.fit_info.rank < flat.fit_info.singular_values.size
    rng = np.random.default_rng(4)
    varied = koopman.fit_bilinear(plant.P_MINUS.h + rng.normal(0, 1, (200, 4)), rng.uniform(0, 6, (200, 2)), d,
                                  alpha=1e-8)
    assert not varied.fit_info.rank_deficient


def test_the_plants_equations_name_what_is_wrong_with_their_arguments():
    with pytest.raises(ValueError, match="params must be a quadtank.plant.QuadTankParams, got dict"):
        plant.derivatives(plant.P_MINUS.h, plant.P_MINUS.v, {"A1": 28})
    with pytest.raises(ValueError, match=r"h and v must broadcast: levels of shape \(3, 4\) and voltages of shape "
                                         r"\(5, 2\)"):
        plant.derivatives(np.full((3, 4), 10.0), np.full((5, 2), 3.0))
