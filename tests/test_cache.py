"""Where trained models, studies and batches live (quadtank.core.cache)."""

import os
import time
from pathlib import Path

import pytest

from quadtank.core import cache


def test_entries_live_in_the_cache_folder(tmp_path, monkeypatch):
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "c"))
    assert cache.cache_dir() == tmp_path / "c" and (tmp_path / "c").is_dir()
    assert cache.entry("pinn", "abc", ".pt") == tmp_path / "c" / "pinn" / "abc.pt"
    assert cache.optuna_storage() == f"sqlite:///{tmp_path / 'c' / 'optuna.db'}"
    assert cache.optuna_storage("postgresql://x/y") == "postgresql://x/y"


@pytest.mark.parametrize("kind, key", [("", "k"), ("pinn", ""), ("pinn", "../x"), ("pinn", ".hidden")])
def test_entry_names_are_plain(kind, key):
    with pytest.raises(ValueError):
        cache.entry(kind, key)


def test_the_import_closure_follows_every_import_and_only_those():
    closure = cache.import_closure("models.pinn")
    assert {"models.pinn", "plant", "plant.ode", "data.dataset", "models.base", "core.scales", "core.validate"} <= set(closure)
    assert not {"nmpc", "data.references", "report", "models", "models.evaluation"} & set(closure)
    assert {"data.references", "loop.simulator", "nmpc", "nmpc.solver", "controllers.registry",
            "controllers.pid"} <= set(cache.import_closure("studies.batch"))
    assert cache.import_closure("plant.ode") == ("core.validate", "plant.ode")  # a module, not its package
    with pytest.raises(ValueError, match="modules: quadtank has no module 'nope'"):
        cache.import_closure("nope")


_RUN = """
import json, sys
from quadtank.core import cache
from quadtank.loop import simulator
from quadtank.studies import batch
out = batch.run_batch(batch.RunSpec("steps", loop=simulator.LoopConfig(duration=20.0)), None, ("dpid",),
                      seeds=(0, 1), directory=sys.argv[1], n_jobs=1, progress=False)
print(json.dumps({"ran": out["ran"], "reused": out["reused"], "rmse": out["metrics"]["dpid"]["rmse"],
                  "pinn": cache.code_fingerprint("models.pinn"), "batch": cache.code_fingerprint("studies.batch")}))
"""


def test_an_edit_of_the_code_invalidates_exactly_the_results_it_can_change(tmp_path):
    """A temporary copy of the package, edited between runs: dependent runs are computed again, others reused."""
    import json
    import os
    import shutil
    import subprocess
    import sys

    package = tmp_path / "copy" / "quadtank"
    shutil.copytree(Path(cache.__file__).parent.parent, package, ignore=shutil.ignore_patterns("__pycache__"))
    runs = tmp_path / "runs"

    def run():
        env = {**os.environ, "PYTHONPATH": str(package.parent), cache.CACHE_ENV: str(tmp_path / "cache")}
        out = subprocess.run([sys.executable, "-c", _RUN, str(runs)], env=env, capture_output=True, text=True,
                             timeout=300, cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-2000:]
        return json.loads(out.stdout.splitlines()[-1])

    first = run()
    assert (first["ran"], first["reused"]) == (2, 0)
    again = run()
    assert (again["ran"], again["reused"]) == (0, 2) and again == {**first, "ran": 0, "reused": 2}
    # a module the runs do not depend on: they are reused
    (package / "report" / "glue.py").write_text((package / "report" / "glue.py").read_text() + "\n\ndef extra():\n    return 1\n")
    assert run()["reused"] == 2
    # a comment in a module they depend on changes nothing they compute: reused
    (package / "data" / "references.py").write_text((package / "data" / "references.py").read_text() + "\n# a comment\n")
    assert run()["reused"] == 2
    # the step cascade's first set-point in the copy's references: the runs are computed again, and differ
    source = (package / "data" / "references.py").read_text()
    edited = source.replace("levels=((12.0, 16.0),", "levels=((12.5, 16.0),", 1)
    assert edited != source
    (package / "data" / "references.py").write_text(edited)
    changed = run()
    assert (changed["ran"], changed["reused"]) == (2, 0)
    assert changed["rmse"] != first["rmse"]
    assert changed["pinn"] == first["pinn"] and changed["batch"] != first["batch"]  # the PINN does not read references


def test_info_and_clear_say_what_is_cached_and_remove_only_that(tmp_path, monkeypatch):
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "c"))
    cache.entry("pinn", "k", ".pt").parent.mkdir(parents=True)
    cache.entry("pinn", "k", ".pt").write_bytes(b"x" * 100)
    (cache.cache_dir() / "batch" / "d").mkdir(parents=True)
    (cache.cache_dir() / "batch" / "d" / "r.npz").write_bytes(b"y" * 10)
    (cache.cache_dir() / "notes.txt").write_text("mine")
    info = cache.summary()
    assert info["kinds"]["pinn"] == {"files": 1, "bytes": 100} and info["kinds"]["batch"] == {"files": 1, "bytes": 10}
    assert cache.clear(["pinn"]) == {"pinn": {"files": 1, "bytes": 100}}
    assert cache.summary()["kinds"]["pinn"]["files"] == 0 and cache.summary()["kinds"]["batch"]["files"] == 1
    cache.clear()
    assert all(v["files"] == 0 for v in cache.summary()["kinds"].values())
    assert (cache.cache_dir() / "notes.txt").read_text() == "mine"
    with pytest.raises(ValueError, match="kinds"):
        cache.clear(["models"])


def test_a_claimed_entry_is_computed_by_one_process_at_a_time_and_its_lock_goes_with_its_kind(tmp_path, monkeypatch):
    import subprocess
    import sys

    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "c"))
    hold = ("import sys, time\nfrom quadtank.core import cache\nwith cache.claim('pinn', 'k', 'the test'):\n"
            "    print('held', flush=True)\n    time.sleep(3.0)\n")
    other = subprocess.Popen([sys.executable, "-c", hold], stdout=subprocess.PIPE, text=True)
    assert other.stdout.readline().strip() == "held"
    start = time.perf_counter()
    with cache.claim("pinn", "k", "the test"):  # waits for the other process's block to end
        waited = time.perf_counter() - start
    other.wait(timeout=60)
    assert waited > 1.0, waited
    with cache.claim("pinn", "k", "the test"):  # free again: no wait
        pass
    assert list((cache.cache_dir() / "pinn-locks").glob("k.lock"))
    assert cache.summary()["kinds"]["pinn"] == {"files": 0, "bytes": 0}  # a lock is not an entry
    cache.clear(["pinn"])
    assert not (cache.cache_dir() / "pinn-locks").exists()
    for kind, key in (("batch", "k"), ("pinn", "../k")):
        with pytest.raises(ValueError, match="kind|key"), cache.claim(kind, key, "the test"):
            pass


def test_a_lock_held_too_long_or_a_fifo_in_its_place_ends_the_wait_with_a_message(tmp_path, monkeypatch, capsys):
    import fcntl

    from quadtank.core import cache as cache_module

    path = tmp_path / "entry.lock"
    with open(path, "a") as held:  # another open file: its flock conflicts even within this process
        fcntl.flock(held, fcntl.LOCK_EX)
        monkeypatch.setattr(cache_module, "LOCK_TIMEOUT", 0.5)
        with pytest.raises(ValueError, match="has held .* for over 0.5 s"):
            with cache_module.locked(path, waiting="waiting for the other one"):
                pass
    assert "waiting for the other one" in capsys.readouterr().err
    with cache_module.locked(path):  # released: taken at once
        pass
    os.mkfifo(tmp_path / "fifo.lock")
    with pytest.raises(ValueError, match="not a regular file"):
        with cache_module.locked(tmp_path / "fifo.lock"):
            pass
