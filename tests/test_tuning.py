"""Optuna studies of the Koopman and PINN settings (quadtank.sysid)."""

import time

import optuna
import pytest

from quadtank.loop import simulator
from quadtank.models import pinn
from quadtank.sysid import experiment, identification, tuning
from quadtank.sysid.storage import StudySettings

TINY = pinn.PINNConfig(hidden_layers=2, width=16, adam_epochs=30, lbfgs_iterations=5, learning_rate=1e-2)


def test_koopman_dictionary_study_ranks_every_unstable_candidate_behind_the_stable_ones(tmp_path):
    from quadtank.data import dataset

    storage = f"sqlite:///{tmp_path / 'study.db'}"
    data = dataset.generate(dataset.ExcitationConfig())  # on the short test record every candidate is unstable
    h_est = identification.estimate(data, "rts")
    study = tuning.tune_koopman(data, h_est, n_trials=1, settings=StudySettings(storage=storage), space="dictionary")
    assert study.trials[0].params == {"families": "paper", "m": 8, "sigma": 20.0, "alpha": 8.8e-7}
    study.enqueue_trial({"families": "torricelli", "m": 0, "alpha": 1e-8})  # the default: stable on this record
    study = tuning.tune_koopman(data, h_est, n_trials=6, settings=StudySettings(storage=storage), space="dictionary")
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
    paper = tuning.tune_koopman(data, h_est, n_trials=1, settings=StudySettings(storage=storage))
    assert paper.study_name != study.study_name and "families" not in paper.trials[0].params
    with pytest.raises(ValueError, match="space"):
        tuning.tune_koopman(data, h_est, n_trials=1, settings=StudySettings(storage=storage), space="wide")


def test_koopman_study_starts_from_table_ii_and_resumes(data, tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    h_est = identification.estimate(data, "random_walk")
    study = tuning.tune_koopman(data, h_est, n_trials=3, settings=StudySettings(storage=storage))
    assert study.trials[0].params == {"m": 8, "sigma": 20.0, "alpha": 8.8e-7}
    # an interrupted or repeated run only adds the missing trials
    again = tuning.tune_koopman(data, h_est, n_trials=5, settings=StudySettings(storage=storage))
    assert again.study_name == study.study_name
    complete = [t for t in again.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 5
    same = tuning.tune_koopman(data, h_est, n_trials=5, settings=StudySettings(storage=storage))
    assert len(same.trials) == len(again.trials)
    cfg = tuning.koopman_config(again)
    assert cfg.m == again.best_params["m"]
    # the objective never looks beyond the training window
    tampered = h_est.copy()
    tampered[data.t > data.split + 1e-9] = 0.0
    other = tuning.tune_koopman(data, tampered, n_trials=1, settings=StudySettings(storage=storage))
    assert other.study_name == study.study_name


def test_pinn_study_runs_with_a_short_schedule(data, tmp_path):
    storage = f"sqlite:///{tmp_path / 'pinn.db'}"
    h_est = identification.estimate(data, "random_walk")
    setup = experiment.Setup(pinn=TINY)
    study = tuning.tune_pinn(data, h_est, n_trials=2, setup=setup, adam_epochs=10, lbfgs_iterations=2,
                             settings=StudySettings(storage=storage))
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
    study = tuning.tune_pinn(data, h_est, n_trials=2, setup=experiment.Setup(pinn=TINY), adam_epochs=5,
                             lbfgs_iterations=1, settings=StudySettings(storage=f"sqlite:///{tmp_path / 'pinn.db'}", n_jobs=2))
    assert sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials) == 2
    assert seen == [1, 1]  # two trials at once on a budget of two threads: one each


@pytest.mark.parametrize("n_jobs", [0, -1, 65, 1.5])
def test_a_bad_trial_count_in_parallel_is_refused_before_any_work(data, n_jobs, monkeypatch):
    with pytest.raises(ValueError, match="n_jobs"):
        StudySettings(n_jobs=n_jobs)


@pytest.mark.parametrize("field, kwargs", [("seed", {"seed": -1}), ("seed", {"seed": 2.5}), ("storage", {"storage": 3}),
                                           ("storage", {"storage": ""}), ("study_name", {"study_name": ""})])
def test_study_settings_are_checked_when_made(field, kwargs):
    with pytest.raises(ValueError, match=field):
        StudySettings(**kwargs)


def test_a_study_refuses_settings_that_are_not_study_settings_before_any_work(data, monkeypatch):
    monkeypatch.setattr(tuning, "_windows", lambda *a: pytest.fail("work started"))
    h_est = identification.estimate(data, "random_walk")
    for tune in (tuning.tune_koopman, tuning.tune_pinn):
        with pytest.raises(ValueError, match="settings must be a quadtank.sysid.storage.StudySettings"):
            tune(data, h_est, n_trials=2, settings={"n_jobs": 2})


@pytest.mark.filterwarnings("ignore:Heartbeat of storage:UserWarning", "ignore::optuna.exceptions.ExperimentalWarning")
def test_a_trial_whose_worker_died_is_failed_and_the_study_still_reaches_its_count(data, tmp_path, monkeypatch):
    storage = f"sqlite:///{tmp_path / 'dead.db'}"
    h_est = identification.estimate(data, "random_walk")
    study = tuning.tune_koopman(data, h_est, n_trials=2, settings=StudySettings(storage=storage))
    # a worker that started a trial, beat once and was killed
    rdb = optuna.storages.RDBStorage(storage, heartbeat_interval=1, grace_period=1)
    dead = optuna.load_study(study_name=study.study_name, storage=rdb).ask()
    rdb.record_heartbeat(dead._trial_id)
    time.sleep(2.5)
    monkeypatch.setattr("quadtank.sysid.storage.GRACE", 1)
    resumed = tuning.tune_koopman(data, h_est, n_trials=4, settings=StudySettings(storage=storage))
    states = {t.number: t.state for t in resumed.trials}
    assert states[dead.number] == optuna.trial.TrialState.FAIL
    assert sum(s == optuna.trial.TrialState.COMPLETE for s in states.values()) == 4


def test_a_study_whose_every_trial_diverged_gives_the_default_settings_and_says_so(capsys):
    study = optuna.create_study()
    for m in (2, 3, 4):
        study.add_trial(optuna.trial.create_trial(params={"m": m, "alpha": 1e-6}, value=tuning.PENALTY,
                                                  distributions={"m": optuna.distributions.IntDistribution(0, 8),
                                                                 "alpha": optuna.distributions.FloatDistribution(1e-9, 1e-3)}))
    assert tuning.koopman_config(study) == experiment.DEFAULT_KOOPMAN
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
