"""Optuna studies of the Koopman and PINN settings (quadtank.tuning)."""

import time

import optuna
import pytest

from quadtank import identification, pinn, tuning

TINY = pinn.PINNConfig(hidden_layers=2, width=16, adam_epochs=30, lbfgs_iterations=5, learning_rate=1e-2)


def test_koopman_study_starts_from_table_ii_and_resumes(data, tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    h_est = identification.estimate(data, "random_walk")
    study = tuning.tune_koopman(data, h_est, n_trials=3, storage=storage)
    assert study.trials[0].params == {"m": 8, "sigma": 20.0, "alpha": 8.8e-7}
    # an interrupted or repeated run only adds the missing trials
    again = tuning.tune_koopman(data, h_est, n_trials=5, storage=storage)
    assert again.study_name == study.study_name
    complete = [t for t in again.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 5
    same = tuning.tune_koopman(data, h_est, n_trials=5, storage=storage)
    assert len(same.trials) == len(again.trials)
    cfg = tuning.koopman_config(again)
    assert cfg.m == again.best_params["m"]
    # the objective never looks beyond the training window
    tampered = h_est.copy()
    tampered[data.t > data.split + 1e-9] = 0.0
    other = tuning.tune_koopman(data, tampered, n_trials=1, storage=storage)
    assert other.study_name == study.study_name



def test_pinn_study_runs_with_a_short_schedule(data, tmp_path):
    storage = f"sqlite:///{tmp_path / 'pinn.db'}"
    h_est = identification.estimate(data, "random_walk")
    setup = identification.Setup(pinn=TINY)
    study = tuning.tune_pinn(data, h_est, n_trials=2, setup=setup, adam_epochs=10, lbfgs_iterations=2, storage=storage)
    assert len(study.trials) == 2 and study.trials[0].params["width"] == 16
    cfg = tuning.pinn_config(study, TINY)
    assert cfg.adam_epochs == TINY.adam_epochs


@pytest.mark.filterwarnings("ignore:Heartbeat of storage:UserWarning", "ignore::optuna.exceptions.ExperimentalWarning")
def test_a_trial_whose_worker_died_is_failed_and_the_study_still_reaches_its_count(data, tmp_path, monkeypatch):
    storage = f"sqlite:///{tmp_path / 'dead.db'}"
    h_est = identification.estimate(data, "random_walk")
    study = tuning.tune_koopman(data, h_est, n_trials=2, storage=storage)
    # a worker that started a trial, beat once and was killed
    rdb = optuna.storages.RDBStorage(storage, heartbeat_interval=1, grace_period=1)
    dead = optuna.load_study(study_name=study.study_name, storage=rdb).ask()
    rdb.record_heartbeat(dead._trial_id)
    time.sleep(2.5)
    monkeypatch.setattr(tuning, "GRACE", 1)
    resumed = tuning.tune_koopman(data, h_est, n_trials=4, storage=storage)
    states = {t.number: t.state for t in resumed.trials}
    assert states[dead.number] == optuna.trial.TrialState.FAIL
    assert sum(s == optuna.trial.TrialState.COMPLETE for s in states.values()) == 4


_RACE = """
import sys, time
from quadtank import dataset, identification, tuning
data = dataset.generate(dataset.ExcitationConfig.fast(seed=7))
h_est = identification.estimate(data, "random_walk")
start = float(sys.argv[1])
while time.time() < start:  # both processes open the new file at the same moment
    time.sleep(0.001)
tuning.tune_koopman(data, h_est, n_trials=2, progress=False)
"""


def test_two_processes_creating_the_study_cache_at_once_both_finish(tmp_path):
    """Optuna's first use of a SQLite file creates its tables; two processes doing it at once must not collide."""
    import os
    import subprocess
    import sys

    from quadtank import cache

    env = {**os.environ, cache.CACHE_ENV: str(tmp_path / "shared")}
    start = time.time() + 8.0
    procs = [subprocess.Popen([sys.executable, "-c", _RACE, str(start)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err[-500:] for _, err in outs]
    assert not list((tmp_path / "shared").glob("optuna.db.damaged-*"))
    studies = optuna.get_all_study_summaries(f"sqlite:///{tmp_path / 'shared' / 'optuna.db'}")
    assert len(studies) == 1 and studies[0].n_trials >= 2
