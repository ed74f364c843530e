"""Where Optuna studies live (quadtank.sysid.storage): one creator at a time, shared SQLite, journal and PostgreSQL studies."""

import time

import optuna

from quadtank.sysid import storage


def _tune_cmd(url, trials):
    import sys

    return [sys.executable, "-m", "quadtank", "tune", "--model", "koopman", "--space", "paper", "--fast", "--trials",
            str(trials), "--storage", url, "--json"]


_RACE = """
import sys, time
from quadtank.data import dataset
from quadtank.sysid import identification, tuning
data = dataset.generate(dataset.ExcitationConfig.fast(seed=7))
h_est = identification.estimate(data, "random_walk")
start = float(sys.argv[1])
while time.time() < start:  # both processes open the new file at the same moment
    time.sleep(0.001)
tuning.tune_koopman(data, h_est, n_trials=2, progress=False)
"""


def test_two_processes_creating_the_study_cache_at_once_both_finish(tmp_path, at_once):
    """Optuna's first use of a SQLite file creates its tables; two processes doing it at once must not collide."""
    at_once(_RACE, [tmp_path / "shared"] * 2)
    assert not list((tmp_path / "shared").glob("optuna.db.damaged-*"))
    studies = optuna.get_all_study_summaries(f"sqlite:///{tmp_path / 'shared' / 'optuna.db'}")
    assert len(studies) == 1 and studies[0].n_trials >= 2


_ALONE = _RACE.replace("tuning.tune_koopman(data, h_est, n_trials=2, progress=False)\n", """import json
study = tuning.tune_koopman(data, h_est, n_trials=5, progress=False)
print(json.dumps([t.params for t in study.trials]))
""")


def test_two_processes_asking_for_one_cached_study_get_the_study_one_process_alone_runs(tmp_path, at_once):
    """The cache's study runs in one process at a time: its trials do not depend on what ran beside it."""
    import json

    # the third process has a cache of its own: it runs the study alone
    outs = at_once(_ALONE, [tmp_path / "shared", tmp_path / "shared", tmp_path / "alone"])
    trials = [json.loads(out.strip().splitlines()[-1]) for out, _ in outs]
    assert len(trials[2]) == 5
    assert trials[0] == trials[1] == trials[2]  # not split between the two: the sequence one process alone runs
    assert sum("waiting for it to finish" in err for _, err in outs[:2]) == 1
    assert list((tmp_path / "shared" / storage.STUDY_LOCKS).glob("*.lock"))


def test_tune_workers_share_one_postgresql_study_and_survive_a_killed_worker(postgres_url, monkeypatch, capsys):
    """A real PostgreSQL server: two tune processes split one study exactly; a worker killed by SIGTERM mid-trial
    leaves a trial that is failed, run again, and the study still reaches its count."""
    import signal
    import subprocess

    from quadtank.cli import main

    both = [subprocess.Popen(_tune_cmd(postgres_url, 6), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in both]
    assert [p.returncode for p in both] == [0, 0], [err[-400:] for _, err in outs]
    (name,) = [s.study_name for s in optuna.get_all_study_summaries(postgres_url)]
    study = optuna.load_study(study_name=name, storage=postgres_url)
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 6  # exactly the requested count, not one per worker
    assert len({tuple(sorted(t.params.items())) for t in complete}) == 6  # no trial ran twice
    assert sum(t.params == {"m": 8, "sigma": 20.0, "alpha": 8.8e-7} for t in study.trials) == 1  # queued once

    # far more trials than it will run: on an idle machine a fast-scale trial lasts a few tens of milliseconds, and a
    # worker with only a few to run could finish them all between two looks at the study
    worker = subprocess.Popen(_tune_cmd(postgres_url, 1000), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while time.time() < deadline and worker.poll() is None:  # wait until it is inside a trial of its own
        if any(t.state == optuna.trial.TrialState.RUNNING for t in study.get_trials(deepcopy=False)):
            break
        time.sleep(0.02)
    worker.send_signal(signal.SIGTERM)
    worker.communicate(timeout=120)
    assert worker.returncode == 143  # SIGTERM ends a tune worker quietly
    killed = [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.RUNNING]
    assert len(killed) == 1, [t.state for t in study.trials]
    target = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.get_trials(deepcopy=False)) + 6

    monkeypatch.setattr("quadtank.sysid.storage.HEARTBEAT", 1)
    monkeypatch.setattr("quadtank.sysid.storage.GRACE", 2)  # this worker gives up on a silent trial after 2 s
    assert main(_tune_cmd(postgres_url, target)[3:]) == 0
    capsys.readouterr()
    trials = optuna.load_study(study_name=name, storage=postgres_url).trials
    assert sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials) == target
    dead = trials[killed[0].number]
    assert dead.state == optuna.trial.TrialState.FAIL
    rerun = [t for t in trials if t.system_attrs.get("failed_trial") == dead.number]
    assert len(rerun) == 1 and rerun[0].state == optuna.trial.TrialState.COMPLETE
    assert dead.params.items() <= rerun[0].params.items()  # whatever the dead trial had chosen, the rerun keeps


def test_a_journal_file_study_is_shared_by_processes_without_a_server(tmp_path):
    import subprocess

    url = f"journal:{tmp_path / 'study.log'}"
    procs = [subprocess.Popen(_tune_cmd(url, 5), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err[-400:] for _, err in outs]
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(tmp_path / "study.log")))
    (summary,) = optuna.get_all_study_summaries(storage)
    trials = optuna.load_study(study_name=summary.study_name, storage=storage).trials
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    # without a heartbeat only complete trials are counted: at least the count, at most one extra per process
    assert 5 <= len(complete) <= 6
    assert sum(t.params == {"m": 8, "sigma": 20.0, "alpha": 8.8e-7} for t in trials) == 1
