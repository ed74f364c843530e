"""Multi-seed batches (quadtank.studies.batch): parallel, stored per seed, resumable."""

import os

import numpy as np
import pytest

from quadtank import controllers, models, plant
from quadtank.data import references
from quadtank.loop import results, simulator
from quadtank.studies import batch
from quadtank.studies.runspec import RunSpec

LOOP = simulator.LoopConfig(duration=40.0)


@pytest.fixture(scope="module")
def fitted():
    u0 = np.array(plant.P_MINUS.v)
    return {"linearization": models.LinearizedModel(plant.linearize(plant.steady_state(u0), u0, dt=0.2))}


def test_batch_runs_every_pair_in_parallel_and_matches_single_runs(tmp_path, fitted):
    out = batch.run_batch(RunSpec("sine", loop=LOOP), fitted, ("linearization", "dpid"), seeds=(0, 1, 2),
                          directory=tmp_path / "runs", n_jobs=2, progress=False)
    assert out["ran"] == 6 and out["reused"] == 0
    assert sorted(os.listdir(tmp_path / "runs")) == sorted(batch.run_name("sine", c, s)
                                                  for c in ("linearization", "dpid") for s in (0, 1, 2))
    # a run in a worker is the same run as in this process (same seed, same numbers)
    single = simulator.run(controllers.make_controller("linearization", fitted), references.sinusoid,
                             LOOP, seed=1)
    assert out["metrics"]["linearization"]["rmse"][1] == pytest.approx(results.performance(single)["rmse"],
                                                                     rel=1e-12)
    table = batch.summarize(out)
    assert table["dpid"]["rmse"]["n"] == 3 and set(table["dpid"]) == set(batch.METRICS)
    b = batch.bands(out, "dpid")
    assert b["h_mean"].shape == (200, 4) and np.all(b["h_std"] >= 0)


def test_an_interrupted_batch_resumes_without_rerunning_finished_seeds(tmp_path):
    first = batch.run_batch(RunSpec("steps", loop=LOOP), None, ("dpid",), seeds=(0, 1), directory=tmp_path, n_jobs=1,
                            progress=False)
    stamp = os.path.getmtime(tmp_path / batch.run_name("steps", "dpid", 0))
    # seed 1's file is damaged (as by a crash of another tool); seed 2 is new
    (tmp_path / batch.run_name("steps", "dpid", 1)).write_bytes(b"not an npz")
    second = batch.run_batch(RunSpec("steps", loop=LOOP), None, ("dpid",), seeds=(0, 1, 2), directory=tmp_path, n_jobs=1,
                             progress=False)
    assert second["ran"] == 2 and second["reused"] == 1
    assert os.path.getmtime(tmp_path / batch.run_name("steps", "dpid", 0)) == stamp
    assert second["metrics"]["dpid"]["rmse"][:2] == pytest.approx(first["metrics"]["dpid"]["rmse"])


def test_batch_checks_its_arguments(tmp_path):
    with pytest.raises(ValueError, match="controllers"):
        batch.run_batch(RunSpec("steps", loop=LOOP), None, ("mpc",), seeds=(0,), directory=tmp_path)
    with pytest.raises(ValueError, match="seeds"):
        batch.run_batch(RunSpec("steps", loop=LOOP), None, ("dpid",), seeds=(0, 0), directory=tmp_path)
    with pytest.raises(ValueError, match="scenario"):
        batch.run_batch(RunSpec("ramp", loop=LOOP), None, ("dpid",), seeds=(0,), directory=tmp_path)
    for names in ((), ("dpid", "dpid")):
        with pytest.raises(ValueError, match="controllers must name at least one controller, each once"):
            batch.run_batch(RunSpec("steps", loop=LOOP), None, names, seeds=(0,), directory=tmp_path)




def test_a_batch_on_a_dask_cluster_equals_the_local_batch_bit_for_bit(tmp_path, fitted, dask_scheduler):
    """A real scheduler and two worker processes on 127.0.0.1; every stored series equals the local run's."""
    loop = simulator.LoopConfig(duration=30.0)
    names = ("linearization", "dpid")
    local = batch.run_batch(RunSpec("steps", loop=loop), fitted, names, range(3), directory=tmp_path / "local", n_jobs=2)
    remote = batch.run_batch(RunSpec("steps", loop=loop), fitted, names, range(3), directory=tmp_path / "dask",
                             scheduler=dask_scheduler)
    assert local["ran"] == remote["ran"] == 6
    for name in names:  # every metric but the timings (real-time factor) is the same number
        for metric in ("rmse", "nrmse", "ise", "solver_failures"):
            assert remote["metrics"][name][metric] == local["metrics"][name][metric], (name, metric)
    for name in names:
        for seed in range(3):
            a = results.load(tmp_path / "local" / batch.run_name("steps", name, seed))
            b = results.load(tmp_path / "dask" / batch.run_name("steps", name, seed))
            for field in ("h", "y", "h_est", "u", "v", "success"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    # the same request on the cluster again: every run is read back
    again = batch.run_batch(RunSpec("steps", loop=loop), fitted, names, range(3), directory=tmp_path / "dask",
                            scheduler=dask_scheduler)
    assert again["ran"] == 0 and again["reused"] == 6


def test_an_unreachable_scheduler_is_one_clear_error(tmp_path, monkeypatch):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(batch, "CONNECT_TIMEOUT", 2)
    with pytest.raises(ValueError, match="scheduler"):
        batch.run_batch(RunSpec("steps"), None, ("dpid",), range(2), directory=tmp_path, scheduler=f"tcp://127.0.0.1:{port}")
    with pytest.raises(ValueError, match="scheduler"):
        batch.run_batch(RunSpec("steps"), None, ("dpid",), range(2), directory=tmp_path, scheduler="  ")
    assert not list(tmp_path.glob("*.npz"))


def test_cluster_speedup_times_local_clusters_that_agree(fitted):
    timing = batch.cluster_speedup(fitted, RunSpec("steps", simulator.LoopConfig(duration=20.0)),
                                   ("linearization", "dpid"), range(2), workers=(1, 2))
    assert timing["workers"] == [1, 2] and len(timing["wall_time"]) == 2 and all(t > 0 for t in timing["wall_time"])
    assert timing["identical"] and timing["runs"] == 4


def test_compare_tests_each_pair_of_controllers_on_its_scenario():
    rng = np.random.default_rng(0)
    metrics = lambda mean: {"rmse": list(mean + 0.001 * rng.standard_normal(10)), "rtf": [1.0] * 10}  # noqa: E731
    batches = {"steps": {"metrics": {"a": metrics(0.30), "b": metrics(0.40)}},
               "sine": {"metrics": {"a": metrics(0.20), "b": metrics(0.20)}}}
    out = batch.compare(batches, [("steps-ab", "steps", "a", "b", "label"), ("sine-ab", "sine", "a", "b")])
    assert set(out) == {"steps-ab", "sine-ab"}
    assert out["steps-ab"]["a_lower"] and out["steps-ab"]["ratio"] == pytest.approx(0.75, rel=0.01)
    assert not out["sine-ab"]["a_lower"]
    for pairs, metric, field in (([("k", "ramp", "a", "b")], "rmse", "scenario"), ([("k", "steps", "a", "c")], "rmse", "'c'"),
                                 ([("k", "steps", "a", "b")], "ise", "metric")):
        with pytest.raises(ValueError, match=field):
            batch.compare(batches, pairs, metric)


def test_batches_in_the_cache_share_identical_runs_and_nothing_else(tmp_path, fitted):
    """A run another cached batch made with the same request is read back, not run again; any other is run."""
    from quadtank import nmpc
    from quadtank.core import cache

    first = batch.run_batch(RunSpec("steps", loop=LOOP), fitted, ("linearization", "dpid"), seeds=(0, 1), n_jobs=1,
                            progress=False)
    assert first["ran"] == 4
    store = cache.entry("batch", batch.SHARED_RUNS)
    key = {s: batch.run_key("dpid", None, s, RunSpec("steps", LOOP, nmpc.NMPCConfig())) for s in (0, 1, 2)}
    assert all((store / f"{key[s]}.npz").exists() for s in (0, 1))
    # another batch (another folder: other controllers) asks for two of those runs and a new one
    second = batch.run_batch(RunSpec("steps", loop=LOOP), fitted, ("dpid",), seeds=(0, 1, 2), n_jobs=1, progress=False)
    assert second["directory"] != first["directory"]
    assert second["ran"] == 1 and second["reused"] == 2
    assert second["metrics"]["dpid"]["rmse"][:2] == first["metrics"]["dpid"]["rmse"]
    for s in (0, 1, 2):
        assert results.load(os.path.join(second["directory"], batch.run_name("steps", "dpid", s))).request == key[s]
    # a run that differs in anything (here the loop's length) is not one of them
    shorter = batch.run_batch(RunSpec("steps", loop=simulator.LoopConfig(duration=30.0)), fitted, ("dpid",), seeds=(0,),
                              n_jobs=1, progress=False)
    assert shorter["ran"] == 1
    # a damaged shared file is never trusted: the run is made again and its file replaces the damaged one
    os.remove(os.path.join(second["directory"], batch.run_name("steps", "dpid", 2)))
    (store / f"{key[2]}.npz").unlink()
    (store / f"{key[2]}.npz").write_bytes(b"not an npz")
    again = batch.run_batch(RunSpec("steps", loop=LOOP), fitted, ("dpid",), seeds=(0, 1, 2), n_jobs=1, progress=False)
    assert again["ran"] == 1 and again["reused"] == 2
    assert results.load(store / f"{key[2]}.npz").request == key[2]
    # a batch in a folder of its own neither reads the shared runs nor adds to them
    filed = sorted(os.listdir(store))
    own = batch.run_batch(RunSpec("steps", loop=LOOP), fitted, ("dpid",), seeds=(0, 3), directory=tmp_path / "own", n_jobs=1,
                          progress=False)
    assert own["ran"] == 2 and sorted(os.listdir(store)) == filed
    assert own["metrics"]["dpid"]["rmse"][0] == first["metrics"]["dpid"]["rmse"][0]


@pytest.mark.parametrize("offset_free", [False, True])
def test_a_controller_a_worker_builds_again_gives_the_run_a_new_one_would(tmp_path, offset_free):
    """A batch takes an NMPC it built for an earlier run again; every run starts it afresh, so the bits are the same."""
    from quadtank import nmpc

    fitted = {"oracle": models.PlantModel(dt=0.2, substeps=4)}
    config = nmpc.NMPCConfig(offset_free=offset_free)
    loop = simulator.LoopConfig(duration=40.0, estimator="ekf_disturbance" if offset_free else "ekf")
    # seed 1 runs first on a new controller, seed 0 then on the same one, in this process (one worker); offset-free,
    # a disturbance estimate left over from the last run would change every input
    out = batch.run_batch(RunSpec("sine", loop=loop, config=config), fitted, ("oracle",), seeds=(1, 0), directory=tmp_path,
                          n_jobs=1, progress=False)
    assert out["ran"] == 2
    for seed in (0, 1):
        fresh = simulator.run(controllers.make_controller("oracle", fitted, config), references.sinusoid, loop,
                              seed=seed, scenario="sine")
        again = results.load(tmp_path / batch.run_name("sine", "oracle", seed))
        np.testing.assert_array_equal(again.u, fresh.u)
        np.testing.assert_array_equal(again.h, fresh.h)


_SAME_BATCH = """
import json, sys, time
from quadtank.loop import simulator
from quadtank.studies import batch
start = float(sys.argv[1])
while time.time() < start:  # both processes ask for the batch at the same moment
    time.sleep(0.001)
out = batch.run_batch(batch.RunSpec("steps", loop=simulator.LoopConfig(duration=4000.0)), None, ("dpid",),
                      seeds=(0, 1, 2), n_jobs=1, progress=False)
print(json.dumps({"ran": out["ran"], "reused": out["reused"], "rmse": out["metrics"]["dpid"]["rmse"]}))
"""


def test_two_processes_asking_for_one_batch_in_the_cache_make_each_run_once(tmp_path, at_once):
    """Each run is made under a lock of its request: the process that waited copies it, and both get its numbers."""
    import json

    outs = at_once(_SAME_BATCH, [tmp_path / "c"] * 2)
    got = [json.loads(out.splitlines()[-1]) for out, _ in outs]
    assert sum(g["ran"] for g in got) == 3 and sum(g["reused"] for g in got) == 3
    assert got[0]["rmse"] == got[1]["rmse"]
    assert any("another process is making it; waiting for it to finish" in err for _, err in outs)
