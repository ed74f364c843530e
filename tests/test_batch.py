"""Multi-seed batches (quadtank.batch): parallel, stored per seed, resumable."""

import os

import numpy as np
import pytest

from quadtank import batch, controllers, models, plant, references, results, simulator

LOOP = simulator.LoopConfig(duration=40.0)


@pytest.fixture(scope="module")
def fitted():
    u0 = np.array(plant.P_MINUS.v)
    return {"linearization": models.LinearizedModel(plant.linearize(plant.steady_state(u0), u0, dt=0.2))}


def test_batch_runs_every_pair_in_parallel_and_matches_single_runs(tmp_path, fitted):
    out = batch.run_batch("sine", fitted, ("linearization", "dpid"), seeds=(0, 1, 2), directory=tmp_path,
                          loop=LOOP, n_jobs=2, progress=False)
    assert out["ran"] == 6 and out["reused"] == 0
    assert sorted(os.listdir(tmp_path)) == sorted(batch.run_name("sine", c, s)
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
    first = batch.run_batch("steps", None, ("dpid",), seeds=(0, 1), directory=tmp_path, loop=LOOP, n_jobs=1,
                            progress=False)
    stamp = os.path.getmtime(tmp_path / batch.run_name("steps", "dpid", 0))
    # seed 1's file is damaged (as by a crash of another tool); seed 2 is new
    (tmp_path / batch.run_name("steps", "dpid", 1)).write_bytes(b"not an npz")
    second = batch.run_batch("steps", None, ("dpid",), seeds=(0, 1, 2), directory=tmp_path, loop=LOOP, n_jobs=1,
                             progress=False)
    assert second["ran"] == 2 and second["reused"] == 1
    assert os.path.getmtime(tmp_path / batch.run_name("steps", "dpid", 0)) == stamp
    assert second["metrics"]["dpid"]["rmse"][:2] == pytest.approx(first["metrics"]["dpid"]["rmse"])


def test_batch_checks_its_arguments(tmp_path):
    with pytest.raises(ValueError, match="controllers"):
        batch.run_batch("steps", None, ("mpc",), seeds=(0,), directory=tmp_path, loop=LOOP)
    with pytest.raises(ValueError, match="seeds"):
        batch.run_batch("steps", None, ("dpid",), seeds=(0, 0), directory=tmp_path, loop=LOOP)
    with pytest.raises(ValueError, match="scenario"):
        batch.run_batch("ramp", None, ("dpid",), seeds=(0,), directory=tmp_path, loop=LOOP)


