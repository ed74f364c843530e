"""SIGTERM leaves nothing behind: no half-written file, no orphaned worker, and a resumed batch equals a clean one."""

import json
import os
import signal
import subprocess
import sys
import time

import psutil
import pytest


def _start(*args, cwd):
    return subprocess.Popen([sys.executable, "-m", "quadtank", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for(predicate, timeout=120.0, step=0.002):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return False


def test_sigterm_during_a_write_leaves_no_temporary_file(tmp_path):
    target = tmp_path / "record.csv"
    proc = _start("data", "--out", str(target), cwd=tmp_path)
    temporary = lambda: [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]  # noqa: E731
    assert _wait_for(lambda: temporary() or proc.poll() is not None), "the writer never started"
    assert temporary(), "the write finished before it could be interrupted"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    assert os.listdir(tmp_path) == [], "a killed write left files behind"


def test_sigint_ends_with_one_line_and_rc_130_leaving_nothing(tmp_path):
    target = tmp_path / "record.csv"
    proc = _start("data", "--out", str(target), cwd=tmp_path)
    temporary = lambda: [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]  # noqa: E731
    assert _wait_for(lambda: temporary() or proc.poll() is not None), "the writer never started"
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130
    err = proc.stderr.read()
    assert err.strip().splitlines()[-1] == "interrupted" and "Traceback" not in err, err
    assert os.listdir(tmp_path) == [], "an interrupted write left files behind"


def _batch(directory, cwd, seeds=6):
    return ("batch", "--scenario", "sine", "--controllers", "dpid", "--seeds", str(seeds), "--duration", "1500",
            "--jobs", "2", "--dir", str(directory), "--json")


def test_sigterm_stops_a_batch_and_its_workers_and_the_batch_resumes(tmp_path):
    runs = tmp_path / "runs"
    proc = _start(*_batch(runs, tmp_path), cwd=tmp_path)
    parent = psutil.Process(proc.pid)
    workers = []
    done = lambda: runs.is_dir() and any(p.endswith(".npz") for p in os.listdir(runs))  # noqa: E731
    assert _wait_for(lambda: done() or proc.poll() is not None, step=0.01)
    workers = parent.children(recursive=True) if proc.poll() is None else []
    if proc.poll() is not None:
        pytest.fail("the batch finished before it could be interrupted")
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    gone, alive = psutil.wait_procs(workers, timeout=30)
    assert not alive, f"workers outlived their parent: {alive}"
    assert not [p for p in os.listdir(runs) if not p.endswith(".npz")], "temporary files were left behind"
    finished = len(os.listdir(runs))
    assert 1 <= finished < 6
    resumed = subprocess.run([sys.executable, "-m", "quadtank", *_batch(runs, tmp_path)], capture_output=True,
                             text=True, timeout=600)
    clean = subprocess.run([sys.executable, "-m", "quadtank", *_batch(tmp_path / "clean", tmp_path)],
                           capture_output=True, text=True, timeout=600)
    a, b = json.loads(resumed.stdout), json.loads(clean.stdout)
    assert a["reused"] == finished and a["ran"] == 6 - finished
    for metric in ("rmse", "nrmse", "ise"):
        assert a["controllers"]["dpid"][metric]["values"] == b["controllers"]["dpid"][metric]["values"]


_STRANDED = """
import os, signal, sys, threading, time
from quadtank.cli import main

def _record_heartbeat():  # what Optuna's heartbeat thread looks like when a SIGTERM cut its trial off mid-start
    time.sleep(3600)

threading.Thread(target=_record_heartbeat).start()
threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
sys.exit(main(["data", "--out", sys.argv[1]]))
"""


def test_sigterm_ends_the_command_even_when_a_heartbeat_thread_was_stranded(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", _STRANDED, str(tmp_path / "record.csv")], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err[-500:]
    assert os.listdir(tmp_path) == []


@pytest.mark.filterwarnings("ignore::optuna.exceptions.ExperimentalWarning")
def test_sigterm_stops_a_study_with_parallel_trials_and_leaves_none_running(tmp_path):
    import optuna

    storage = f"sqlite:///{tmp_path / 'study.db'}"
    args = ("tune", "--model", "koopman", "--fast", "--trials", "40", "--jobs", "2", "--storage", storage,
            "--study-name", "s", "--json")

    def complete():
        try:
            trials = optuna.load_study(study_name="s", storage=storage).get_trials(deepcopy=False)
        except Exception:  # not created yet
            return 0
        return sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials)

    proc = _start(*args, cwd=tmp_path)
    assert _wait_for(lambda: complete() >= 2, timeout=300, step=0.2), proc.stderr.read()[-2000:] if proc.poll() else ""
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, err[-1000:]
    trials = optuna.load_study(study_name="s", storage=storage).get_trials(deepcopy=False)
    assert not any(t.state == optuna.trial.TrialState.RUNNING for t in trials)
    assert complete() < 40
    again = subprocess.run([sys.executable, "-m", "quadtank", *args], cwd=tmp_path, capture_output=True, text=True,
                           timeout=600)
    assert again.returncode == 0, again.stderr[-1000:]
    assert json.loads(again.stdout)["trials"] == 40 == complete()
    params = [tuple(sorted(t.params.items())) for t in optuna.load_study(study_name="s", storage=storage).trials
              if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(set(params)) == len(params)  # no trial ran twice
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".")]
