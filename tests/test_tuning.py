"""Optuna studies of the Koopman and PINN settings (quadtank.tuning)."""

import time

import optuna
import pytest

from quadtank import identification, pinn, simulator, tuning

TINY = pinn.PINNConfig(hidden_layers=2, width=16, adam_epochs=30, lbfgs_iterations=5, learning_rate=1e-2)


def test_koopman_dictionary_study_ranks_every_unstable_candidate_behind_the_stable_ones(tmp_path):
    from quadtank import dataset

    storage = f"sqlite:///{tmp_path / 'study.db'}"
    data = dataset.generate(dataset.ExcitationConfig())  # on the short test record every candidate is unstable
    h_est = identification.estimate(data, "rts")
    study = tuning.tune_koopman(data, h_est, n_trials=1, storage=storage, space="dictionary")
    assert study.trials[0].params == {"families": "paper", "m": 8, "sigma": 20.0, "alpha": 8.8e-7}
    study.enqueue_trial({"families": "torricelli", "m": 0, "alpha": 1e-8})  # the default: stable on this record
    study = tuning.tune_koopman(data, h_est, n_trials=6, storage=storage, space="dictionary")
    done = [t for t in study.trials if t.value is not None]
    stable = [t for t in done if t.user_attrs["worst_spectral_radius"] < 1.0]
    unstable = [t for t in done if t.user_attrs["worst_spectral_radius"] >= 1.0]
    assert all(t.value >= tuning.PENALTY for t in unstable)
    assert stable and all(t.value < tuning.PENALTY for t in stable)
    assert all(s.value < u.value for s in stable for u in unstable)
    assert all("sigma" not in t.params for t in done if t.params["m"] == 0)
    cfg = tuning.koopman_config(study)
    assert cfg.families == study.best_params["families"] and cfg.m == study.best_params["m"]
    # a study of the other space is another study
    paper = tuning.tune_koopman(data, h_est, n_trials=1, storage=storage)
    assert paper.study_name != study.study_name and "families" not in paper.trials[0].params
    with pytest.raises(ValueError, match="space"):
        tuning.tune_koopman(data, h_est, n_trials=1, storage=storage, space="wide")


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


def test_parallel_trials_share_the_cores_one_thread_each(data, tmp_path, monkeypatch):
    torch = pytest.importorskip("torch")
    monkeypatch.setenv("QUADTANK_THREADS", "2")
    seen = []
    train = pinn.train

    def spy(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return train(*args, **kwargs)

    monkeypatch.setattr(pinn, "train", spy)
    h_est = identification.estimate(data, "random_walk")
    study = tuning.tune_pinn(data, h_est, n_trials=2, setup=identification.Setup(pinn=TINY), adam_epochs=5,
                             lbfgs_iterations=1, storage=f"sqlite:///{tmp_path / 'pinn.db'}", n_jobs=2)
    assert sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials) == 2
    assert seen == [1, 1]  # two trials at once on a budget of two threads: one each


@pytest.mark.parametrize("n_jobs", [0, -1, 65, 1.5])
def test_a_bad_trial_count_in_parallel_is_refused_before_any_work(data, n_jobs, monkeypatch):
    monkeypatch.setattr(tuning, "_windows", lambda *a: pytest.fail("work started"))
    h_est = identification.estimate(data, "random_walk")
    for tune in (tuning.tune_koopman, tuning.tune_pinn):
        with pytest.raises(ValueError, match="n_jobs"):
            tune(data, h_est, n_trials=2, n_jobs=n_jobs)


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
    assert list((tmp_path / "shared" / tuning.STUDY_LOCKS).glob("*.lock"))


def _tune_cmd(url, trials):
    import sys

    return [sys.executable, "-m", "quadtank", "tune", "--model", "koopman", "--space", "paper", "--fast", "--trials",
            str(trials), "--storage", url, "--json"]


def test_tune_workers_share_one_postgresql_study_and_survive_a_killed_worker(postgres_url, monkeypatch, capsys):
    """A real PostgreSQL server: two tune processes split one study exactly; a worker killed by SIGTERM mid-trial
    leaves a trial that is failed, run again, and the study still reaches its count."""
    import signal
    import subprocess

    from quadtank.__main__ import main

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

    worker = subprocess.Popen(_tune_cmd(postgres_url, 12), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while time.time() < deadline:  # wait until it is inside a trial of its own
        if any(t.state == optuna.trial.TrialState.RUNNING for t in study.get_trials(deepcopy=False)):
            break
        time.sleep(0.02)
    worker.send_signal(signal.SIGTERM)
    worker.communicate(timeout=120)
    assert worker.returncode == 143  # SIGTERM ends a tune worker quietly
    killed = [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.RUNNING]
    assert len(killed) == 1, [t.state for t in study.trials]

    monkeypatch.setattr(tuning, "HEARTBEAT", 1)
    monkeypatch.setattr(tuning, "GRACE", 2)  # this worker gives up on a silent trial after 2 s
    assert main(_tune_cmd(postgres_url, 12)[3:]) == 0
    capsys.readouterr()
    trials = optuna.load_study(study_name=name, storage=postgres_url).trials
    assert sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials) == 12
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


def test_a_study_whose_every_trial_diverged_gives_the_default_settings_and_says_so(capsys):
    study = optuna.create_study()
    for m in (2, 3, 4):
        study.add_trial(optuna.trial.create_trial(params={"m": m, "alpha": 1e-6}, value=tuning.PENALTY,
                                                  distributions={"m": optuna.distributions.IntDistribution(0, 8),
                                                                 "alpha": optuna.distributions.FloatDistribution(1e-9, 1e-3)}))
    assert tuning.koopman_config(study) == identification.DEFAULT_KOOPMAN
    assert "every one of the study's 3 trials diverged" in capsys.readouterr().err


def test_objective_and_dpid_sweep_prefer_the_tighter_loop():
    sweep = tuning.tune_dpid(tau_c=(1.0, 20.0), seeds=(1000,), config=simulator.LoopConfig(duration=400.0))
    assert sweep["best"] == 1.0
    assert sweep["objective"][0] < sweep["objective"][1] and sweep["rmse"][0] < sweep["rmse"][1]


def test_summary_counts_the_penalised_trials():
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for value in (3.0, tuning.PENALTY, 1.5, 2.0 * tuning.PENALTY):
        study.add_trial(optuna.trial.create_trial(params={}, distributions={}, value=value))
    assert tuning.summary(study) == {"first": 3.0, "best": 1.5, "n": 4, "unstable": 2}
    # a trial pruned without work (a slot another process took, or a repeated candidate) is not a trial run
    study.add_trial(optuna.trial.create_trial(params={}, distributions={}, state=optuna.trial.TrialState.PRUNED))
    assert tuning.summary(study)["n"] == 4
    # the first figure is the first finished trial's, even when a pruned slot comes before it
    late = optuna.create_study()
    late.add_trial(optuna.trial.create_trial(params={}, distributions={}, state=optuna.trial.TrialState.PRUNED))
    late.add_trial(optuna.trial.create_trial(params={}, distributions={}, value=2.5))
    assert tuning.summary(late) == {"first": 2.5, "best": 2.5, "n": 1, "unstable": 0}
    with pytest.raises(ValueError, match="study"):
        tuning.summary(optuna.create_study())
