r"""Hyperparameter studies with Optuna (Section V-C, Table II).

Both studies score a candidate inside the *training* window only: the model
is fitted on its first 80 % (0-2000 s of the 0-2500 s window) and the
objective is the mean, over the four tanks, of the free-run RMSE on the last
20 % (2000-2500 s). The scored window of Table III (2500-5000 s) is never
seen.

- :func:`tune_koopman`: number of RBF centres, bandwidth and ridge penalty;
  with ``space="dictionary"`` also the elementwise families
  (:data:`quadtank.koopman.FAMILY_SETS`) and no RBF at all, and a candidate
  whose worst spectral radius over the input box is 1 or more has
  :data:`PENALTY` added to its score (it could diverge in a free run).
- :func:`tune_pinn`: depth, width, learning rate and the physics and
  initial-condition weights, on a short training schedule.

Studies persist in an Optuna storage: by default a SQLite file in the cache
folder (:func:`quadtank.cache.optuna_storage`), so an interrupted study
resumes where it stopped and only the missing trials run. Pass ``storage``
(for example ``postgresql://user@host/db``) to run the same study from many
workers at once; each stops when the study holds ``n_trials`` completed
trials. The study name includes a hash of the data and settings, so studies
of different data never mix. In the default cache file a study runs in one
process at a time: another process that asks for the same study waits for it
and then reads it, so its trials are those one process alone would run,
whatever else runs beside it (two chapters executed side by side, say).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import time
import warnings
from dataclasses import asdict, replace

import numpy as np
import optuna

from . import cache, dataset, evaluation, koopman, nmpc, pid, pinn, plant, results, settings, simulator
from ._checks import (
    check_jobs,
    compute_threads,
    content_hash,
    positive,
    positive_int,
    sigterm_allowed,
    sigterm_deferred,
    thread_limit,
)
from .identification import DEFAULT_KOOPMAN, KoopmanConfig, Setup

__all__ = ["tune_dpid", "summary", "check_storage", "MAX_TRIALS", "tune_koopman", "tune_pinn", "koopman_config", "pinn_config",
           "TUNING_SPLIT", "PENALTY", "KOOPMAN_SPACES"]

#: Fraction of the training window used for fitting inside a study.
TUNING_SPLIT = 0.8
#: Objective value of a candidate whose free run diverges [cm].
PENALTY = 100.0
#: Search spaces of :func:`tune_koopman`: Table II's (RBFs, bandwidth, penalty) and one with the dictionary as well.
KOOPMAN_SPACES = ("paper", "dictionary")
#: Points per input of the grid on which ``space="dictionary"`` checks the spectral radius (0.5 V apart) [-].
STABILITY_GRID = 13


def _windows(data: dataset.IdentificationData, h_est, stride: int):
    """The fitting part of the training window and the scored rest, on the model's grid."""
    t_fit = data.t[0] + TUNING_SPLIT * (data.split - data.t[0])
    a, b = data.index(t_fit), data.index(data.split)
    h_est = np.asarray(h_est, dtype=float)
    grid = evaluation.on_grid(data.window(data.t[a], data.t[b]), h_est[a: b + 1], stride)
    return h_est[: a + 1], data.v[:a], grid


def _objective_value(model, grid: evaluation.Grid) -> float:
    _, scores = evaluation.holdout(model, grid, grid.t[0])
    values = [min(s["rmse"], PENALTY) for s in scores.values()]
    return float(np.mean(values))


#: Seconds between a running trial's heartbeats, and after which a silent one counts as failed.
HEARTBEAT, GRACE = 20, 60
MAX_TRIALS = 10_000  # most completed trials a study is asked to hold [-]
SQLITE_TIMEOUT = 60  # one attempt's wait for a SQLite study file's write lock [s]
LOCK_WAIT = 600  # how long a study file locked by another process is waited for, in all [s]
#: Prefix of a file-based study storage (Optuna's journal): ``journal:/path/to/study.log``.
JOURNAL = "journal:"


def check_storage(url: str) -> None:
    """Open a study storage once, so that a bad URL is refused before any work starts.

    Parameters
    ----------
    url : str
        An Optuna RDB URL or ``journal:PATH``.

    Raises
    ------
    ValueError
        Naming ``storage``: an unknown scheme, a missing driver, an
        unreachable server, a folder that does not exist.
    """
    _storage(url)


def _storage(url: str | None):
    """The study's storage: a URL checked up front; a damaged default cache file is set aside and rebuilt.

    A SQLite file locked by another process is waited for (up to ``LOCK_WAIT`` s), never set aside.
    """
    url = cache.optuna_storage(url)
    default = url == cache.optuna_storage()
    if url.startswith(JOURNAL):
        path = url[len(JOURNAL):]
        folder = os.path.dirname(os.path.abspath(path))
        if not path or not os.path.isdir(folder):
            raise ValueError(f"storage: {url!r} needs a file in an existing folder (journal:PATH)")
        return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(path))
    import sqlalchemy.exc

    waited = 0.0
    while True:
        try:
            return _open_rdb(url)
        except ImportError as exc:
            missing = exc.name or getattr(exc.__cause__, "name", None) or "a database driver"
            raise ValueError(f"storage: the driver for {url.split(':')[0]} is not installed ({missing})") from None
        except sqlalchemy.exc.OperationalError as exc:
            if "database is locked" not in str(exc):
                raise ValueError(f"storage: cannot open {url} ({type(exc).__name__}: "
                                 f"{str(exc).splitlines()[0][:160]})") from None
            # another process holds the file's write lock (each attempt waits SQLITE_TIMEOUT s): wait, never rename
            waited += SQLITE_TIMEOUT
            if waited >= LOCK_WAIT:
                raise ValueError(f"storage: {url} stayed locked by another process for {waited:.0f} s") from None
            print(f"storage: {url} is locked by another process; waiting for it", file=sys.stderr)
        except sqlalchemy.exc.SQLAlchemyError as exc:  # a bad URL, an unreachable server, a damaged file
            damaged = isinstance(exc, sqlalchemy.exc.DatabaseError) and any(
                word in str(exc) for word in ("file is not a database", "malformed"))
            if not (default and damaged):
                raise ValueError(f"storage: cannot open {url} ({type(exc).__name__}: "
                                 f"{str(exc).splitlines()[0][:160]})") from None
            path = cache.cache_dir() / "optuna.db"
            broken = path.with_name(f"optuna.db.damaged-{int(time.time())}")
            path.replace(broken)
            print(f"the study cache {path} is damaged ({str(exc).splitlines()[0][:120]}); it is kept as "
                  f"{broken.name} and a new one is started", file=sys.stderr)
            return _storage(None)


def _serialise_transactions(engine) -> None:
    """Start every SQLite transaction with ``BEGIN IMMEDIATE``, which takes the file's write lock.

    SQLite has no ``SELECT ... FOR UPDATE``: two threads or processes that
    both read a queued trial as waiting would both claim it and run it, and
    the second to finish fails ("Cannot tell a COMPLETE trial"). Taking the
    write lock when a transaction begins makes the read and the claim one
    step; the other waits (up to the 60 s timeout) and sees the trial taken.
    """
    import sqlalchemy

    def connect(dbapi_connection, record):
        dbapi_connection.isolation_level = None  # the driver starts no transaction of its own: "begin" below does

    def begin(connection):
        connection.exec_driver_sql("BEGIN IMMEDIATE")

    sqlalchemy.event.listen(engine, "connect", connect)
    sqlalchemy.event.listen(engine, "begin", begin)
    engine.dispose()  # connections opened while the schema was made were opened without the hooks


def _open_rdb(url: str):
    """Optuna's RDB storage with heartbeats; tried again while another process creates the same tables."""
    for attempt in range(6):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                # a trial whose process died is failed once its heartbeat is GRACE s old, and run again once
                retry = optuna.storages.RetryHeartbeatStaleTrialCallback(1)
                sqlite = url.startswith("sqlite:")
                connect = {"connect_args": {"timeout": SQLITE_TIMEOUT}} if sqlite else None
                storage = optuna.storages.RDBStorage(url, heartbeat_interval=HEARTBEAT, grace_period=GRACE,
                                                     heartbeat_stale_trial_callback=retry, engine_kwargs=connect)
                if sqlite:
                    _serialise_transactions(storage.engine)
                return storage
        except Exception as exc:
            racing = "already exists" in str(exc) or "UniqueViolation" in str(exc)
            if not racing or attempt == 5:
                raise
            time.sleep(0.2 * (attempt + 1))


@contextlib.contextmanager
def _creation_lock(url: str):
    """Hold an exclusive lock beside a SQLite study file while its schema and the study are created.

    Optuna creates its tables on first use; two processes doing so at once
    on one SQLite file fail ("table alembic_version already exists"). Server
    databases (PostgreSQL, MySQL) handle this themselves: no lock there.
    """
    prefix = "sqlite:///"
    if not url.startswith(prefix) or url == prefix + ":memory:":
        yield
        return
    path = url[len(prefix):]
    if not os.path.isdir(os.path.dirname(os.path.abspath(path))):  # the storage itself reports the bad folder
        yield
        return
    with cache.locked(path + ".lock"):
        yield


#: Folder of the cache's per-study locks, beside its study file (the lock folder of the cache's "studies" kind).
STUDY_LOCKS = next(name for name in cache.KINDS["studies"] if name.endswith("-locks"))


@contextlib.contextmanager
def _sole(storage: str | None, name: str):
    """Hold the lock of the cache's study ``name``: one process runs it at a time; others wait, then read it.

    Processes that share a study split its trials (see :func:`_run`), and
    which trial each proposes depends on when each asks, so the study would
    depend on what else runs at that moment. The cache's own studies
    (``storage`` None) are therefore run by one process at a time. A
    storage of the caller's own (a server, a journal or SQLite file) keeps
    the sharing, which is what spreading a study over workers needs.
    """
    if storage is not None:
        yield
        return
    with cache.claim("studies", hashlib.sha256(name.encode()).hexdigest()[:24], f"study {name}"):
        yield


def _study_name(kind: str, key: str, study_name: str | None) -> str:
    """The name of the study of ``kind`` on the data and settings hashed in ``key``: ``study_name`` if given."""
    return study_name or f"{kind}-{key}"


def _study(kind: str, key: str, storage: str | None, seed: int, study_name: str | None, first: dict):
    """Create or resume the study of ``kind`` on the data and settings hashed in ``key``.

    A study is bound to both: resuming one of another kind, other data or
    other settings under the same name is refused. Only the process that
    creates the study binds it and queues its first trial ``first``, so
    processes that start together never duplicate it. The sampler is seeded
    by ``seed`` and the number of trials already in the study, so a resumed
    study continues rather than proposing the same candidates again. Trials
    of a process that died stay RUNNING only until their heartbeat is
    :data:`GRACE` seconds old; then Optuna marks them failed and queues them
    again (RDB storages; Optuna's journal storage has no heartbeat).
    """
    name = _study_name(kind, key, study_name)
    url = cache.optuna_storage(storage)
    with _creation_lock(url):  # two processes creating one SQLite file would collide
        store = _storage(storage)
        try:
            store.create_new_study([optuna.study.StudyDirection.MINIMIZE], name)
            created = True
        except optuna.exceptions.DuplicatedStudyError:
            created = False
        study = optuna.load_study(study_name=name, storage=store)
        if created:
            study.set_user_attr("kind", kind)
            study.set_user_attr("key", key)
            study.enqueue_trial(first)
    bound = study.user_attrs
    for _ in range(100):  # another process created it a moment ago and is binding it
        if bound.get("kind"):
            break
        time.sleep(0.05)
        bound = study.user_attrs
    if (bound.get("kind"), bound.get("key")) != (kind, key):
        raise ValueError(f"study_name: {name!r} already holds a {bound.get('kind')} study of other data or settings; "
                         "choose another name")
    # seeded by the trials there were before this call (the first trial queued just now is not one of them)
    study.sampler = optuna.samplers.TPESampler(seed=seed + len(study.trials) - (1 if created else 0))
    return study, isinstance(store, optuna.storages.RDBStorage)


def _unique(study, trial, seed: int):
    """Prune ``trial`` when another trial of the study already has (or is running) its parameters.

    Two processes that open a study at the same moment seed their samplers
    alike and would propose the same candidates; the one that finds its
    candidate taken reseeds its sampler from its own trial number, so the
    processes part ways. A single process never meets this (its sampler
    does not repeat itself), so its study is the same as before.
    """
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.RUNNING)
    for other in study.get_trials(deepcopy=False, states=states):
        if other.number != trial.number and other.params == trial.params:
            study.sampler = optuna.samplers.TPESampler(seed=seed + trial.number)
            raise optuna.TrialPruned(f"trial {other.number} has the same parameters")


def _run(study, heartbeat: bool, objective, n_trials: int, n_jobs: int, progress: bool):
    """Run trials until the study holds ``n_trials`` complete ones, shared with any other process on it.

    Each trial takes a slot when it starts: if the complete and running
    trials numbered before it already fill ``n_trials``, it is pruned
    without work. So processes that share a study split the trials, and
    the count of complete trials is exact (with an RDB storage; the journal
    storage has no heartbeat, so there only complete trials are counted and
    a race may add one trial per extra process).
    """
    n_trials = positive_int(n_trials, "n_trials")
    if n_trials > MAX_TRIALS:
        raise ValueError(f"n_trials must be at most {MAX_TRIALS}, got {n_trials}")
    n_jobs = check_jobs(n_jobs)
    show = not settings.progress_disabled() if progress is None else bool(progress)
    counted = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.RUNNING) if heartbeat else \
        (optuna.trial.TrialState.COMPLETE,)

    def slotted(trial):
        # a SIGTERM lands only here, inside the trial's heartbeat: never between Optuna's creation of the trial
        # and its first heartbeat (such a trial would look alive forever), nor in the middle of its bookkeeping
        with sigterm_allowed():
            taken = sum(t.number < trial.number for t in study.get_trials(deepcopy=False, states=counted))
            if taken >= n_trials:
                raise optuna.TrialPruned("the study already has its trials")
            return objective(trial)

    stop = optuna.study.MaxTrialsCallback(int(n_trials), states=(optuna.trial.TrialState.COMPLETE,))
    # Optuna's n_jobs trials are threads of this process: they share its cores, one share each. With one job the
    # trial runs in the main thread, where a SIGTERM must wait for its heartbeat; other threads never see signals
    deferred = sigterm_deferred() if n_jobs == 1 else contextlib.nullcontext()
    with deferred, thread_limit(compute_threads(n_jobs)):
        while True:
            trials = study.get_trials(deepcopy=False)
            complete = sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
            if complete >= n_trials:
                return study
            running = sum(t.state == optuna.trial.TrialState.RUNNING for t in trials) if heartbeat else 0
            free = n_trials - complete - running
            if free <= 0:  # other processes hold the last slots: wait for them (or for their heartbeats to lapse)
                with sigterm_allowed():
                    time.sleep(1.0)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                    optuna.storages.fail_stale_trials(study)
                continue
            study.optimize(slotted, n_trials=free, n_jobs=n_jobs, callbacks=[stop], show_progress_bar=show)


def tune_koopman(data: dataset.IdentificationData, h_est, n_trials: int = 60, setup: Setup = Setup(),
                 storage: str | None = None, study_name: str | None = None, seed: int = 0, n_jobs: int = 1,
                 progress: bool = False, space: str = "paper") -> optuna.Study:
    """Tune ``m``, ``sigma`` and ``alpha`` of the bilinear Koopman model (and its dictionary).

    The first trial of a new study is Table II (8 centres, sigma = 20,
    alpha = 8.8e-7), so the study shows how the paper's setting ranks.
    ``space="paper"`` tunes 2-16 RBFs on the paper's elementwise
    observables. ``space="dictionary"`` tunes the elementwise families as
    well (``families``), allows no RBF (``m = 0``, when ``sigma`` is not
    asked for) and requires stability: a candidate whose worst spectral
    radius over the input box [0, 6]^2 (on a grid 0.5 V apart) is 1 or more
    has :data:`PENALTY` added to its score, which ranks it behind every
    stable one. Its trials record ``worst_spectral_radius``.

    Parameters
    ----------
    data : IdentificationData
        The record; only its training window is used.
    h_est : array_like, shape (n, 4)
        Level estimates [cm].
    n_trials : int
        Completed trials the study should hold.
    setup : Setup
        Stride and centre seed.
    storage : str, optional
        Optuna storage URL (a SQLite file in the cache by default).
    study_name : str, optional
        Name of the study (by default one from a hash of the data and settings).
    seed : int
        Seed of the TPE sampler.
    n_jobs : int
        Parallel trials (Optuna threads), at most ``MAX_JOBS``. They share the
        process's compute threads (``$QUADTANK_THREADS``, else its cores)
        evenly, at least one each.
    progress : bool
        Optuna's progress bar.
    space : {"paper", "dictionary"}
        The search space (:data:`KOOPMAN_SPACES`).

    Returns
    -------
    optuna.Study
        The study.
    """
    check_jobs(n_jobs)
    if space not in KOOPMAN_SPACES:
        raise ValueError(f"space must be one of {KOOPMAN_SPACES}, got {space!r}")
    h_fit, u_fit, grid = _windows(data, h_est, setup.stride)
    wide = space == "dictionary"
    key = content_hash(h_fit, u_fit, grid.h_est, kind="koopman", stride=setup.stride, seed=setup.koopman.centres_seed,
                       code=cache.code_fingerprint("tuning"), **({"space": space} if wide else {}))
    first = {"m": koopman.PAPER_M, "sigma": koopman.PAPER_SIGMA, "alpha": koopman.PAPER_ALPHA}

    def objective(trial):
        families = trial.suggest_categorical("families", sorted(koopman.FAMILY_SETS)) if wide else "paper"
        m = trial.suggest_int("m", 0 if wide else 2, 16)
        sigma = trial.suggest_float("sigma", 1.0, 200.0, log=True) if m else koopman.PAPER_SIGMA
        cfg = KoopmanConfig(m=m, sigma=sigma, alpha=trial.suggest_float("alpha", 1e-10, 1e-1, log=True),
                            centres_seed=setup.koopman.centres_seed, families=families)
        _unique(study, trial, seed)
        model = koopman.fit_bilinear(h_fit, u_fit, cfg.dictionary(h_fit), cfg.alpha, cfg.alpha_out, data.dt, setup.stride)
        trial.set_user_attr("spectral_radius", koopman.spectral_radius(model.A))
        value = _objective_value(model, grid)
        if wide:
            worst = koopman.worst_spectral_radius(model, n=STABILITY_GRID)[0]
            trial.set_user_attr("worst_spectral_radius", worst)
            if worst >= 1.0:  # ranked behind every stable candidate, yet still by its score
                value += PENALTY
        return value

    with _sole(storage, _study_name("koopman", key, study_name)):
        study, heartbeat = _study("koopman", key, storage, seed, study_name,
                                  {"families": "paper", **first} if wide else first)
        return _run(study, heartbeat, objective, n_trials, n_jobs, progress)


def tune_pinn(data: dataset.IdentificationData, h_est, n_trials: int = 12, setup: Setup = Setup(),
              adam_epochs: int = 400, lbfgs_iterations: int = 100, storage: str | None = None,
              study_name: str | None = None, seed: int = 0, n_jobs: int = 1, progress: bool = False) -> optuna.Study:
    """Tune depth, width, learning rate and loss weights of the PINN on a short schedule.

    The first trial of a new study is Table II's architecture (4 x 48) with
    the package's default learning rate and weights.

    Parameters
    ----------
    data : IdentificationData
        The record; only its training window is used.
    h_est : array_like, shape (n, 4)
        Level estimates [cm].
    n_trials : int
        Completed trials the study should hold.
    setup : Setup
        Stride, base PINN settings and plant parameters of the residual.
    adam_epochs, lbfgs_iterations : int
        The short schedule of every trial.
    storage : str, optional
        Optuna storage URL (a SQLite file in the cache by default).
    study_name : str, optional
        Name of the study (by default one from a hash of the data and settings).
    seed : int
        Seed of the TPE sampler.
    n_jobs : int
        Parallel trials (Optuna threads), at most ``MAX_JOBS``. They share the
        process's compute threads (``$QUADTANK_THREADS``, else its cores)
        evenly, at least one each.
    progress : bool
        Optuna's progress bar.

    Returns
    -------
    optuna.Study
        The study.
    """
    check_jobs(n_jobs)
    h_fit, u_fit, grid = _windows(data, h_est, setup.stride)
    key = content_hash(h_fit, u_fit, grid.h_est, kind="pinn", stride=setup.stride, adam=adam_epochs,
                       lbfgs=lbfgs_iterations, base=asdict(setup.pinn), code=cache.code_fingerprint("tuning"))
    base = setup.pinn

    def objective(trial):
        cfg = replace(base, hidden_layers=trial.suggest_int("hidden_layers", 2, 5),
                      width=trial.suggest_int("width", 16, 64, step=16),
                      learning_rate=trial.suggest_float("learning_rate", 1e-4, 1e-2, log=True),
                      w_phys=trial.suggest_float("w_phys", 1e-2, 1e2, log=True),
                      w_ic=trial.suggest_float("w_ic", 1e-3, 1.0, log=True),
                      adam_epochs=adam_epochs, lbfgs_iterations=lbfgs_iterations)
        _unique(study, trial, seed)
        model = pinn.train(h_fit, u_fit, data.dt, setup.stride, cfg, setup.params, progress=False)
        return _objective_value(model, grid)

    with _sole(storage, _study_name("pinn", key, study_name)):
        study, heartbeat = _study("pinn", key, storage, seed, study_name,
                                  {"hidden_layers": base.hidden_layers, "width": base.width,
                                   "learning_rate": base.learning_rate, "w_phys": base.w_phys, "w_ic": base.w_ic})
        return _run(study, heartbeat, objective, n_trials, n_jobs, progress)


def summary(study: optuna.Study) -> dict:
    """How a study went: its first and best objective, its trial count and how many trials were penalised.

    Parameters
    ----------
    study : optuna.Study
        A study of :func:`tune_koopman` or :func:`tune_pinn`.

    Returns
    -------
    dict
        ``first`` (the first finished trial's) and ``best`` (objective values), ``n`` (complete trials:
        not the ones pruned without work because the study already had its
        trials or another trial had their parameters, which processes that
        share a study leave behind) and ``unstable`` (finished trials at or
        above :data:`PENALTY`: diverged or unstable fits).
    """
    done = [t for t in study.trials if t.value is not None]
    if not done:
        raise ValueError(f"study: {study.study_name!r} has no finished trial")
    complete = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    return {"first": float(done[0].value), "best": float(study.best_value), "n": complete,
            "unstable": sum(t.value >= PENALTY for t in done)}


def koopman_config(study: optuna.Study, base: KoopmanConfig = KoopmanConfig()) -> KoopmanConfig:
    """The best trial of a Koopman study as a :class:`KoopmanConfig`.

    Parameters
    ----------
    study : optuna.Study
        A study of :func:`tune_koopman`.
    base : KoopmanConfig
        Settings the study does not tune.

    Returns
    -------
    KoopmanConfig
        The best settings; when every trial diverged in its free run (each
        scored at :data:`PENALTY`), no setting of the study is usable and the
        package's default (:data:`quadtank.identification.DEFAULT_KOOPMAN`)
        is returned instead, and said so on stderr.
    """
    if study.best_value >= PENALTY:
        n = sum(t.value is not None for t in study.trials)
        print(f"koopman: every one of the study's {n} trials diverged in its free run; the default Koopman settings "
              f"({DEFAULT_KOOPMAN.describe()}) are used instead", file=sys.stderr)
        return DEFAULT_KOOPMAN
    p = study.best_params
    return replace(base, m=int(p["m"]), sigma=float(p.get("sigma", base.sigma)), alpha=float(p["alpha"]),
                   families=str(p.get("families", base.families)))


def pinn_config(study: optuna.Study, base: pinn.PINNConfig = pinn.PINNConfig()) -> pinn.PINNConfig:
    """The best trial of a PINN study, with ``base``'s (full) schedule.

    Parameters
    ----------
    study : optuna.Study
        A study of :func:`tune_pinn`.
    base : PINNConfig
        Settings the study does not tune.

    Returns
    -------
    PINNConfig
        The best settings.
    """
    p = study.best_params
    return replace(base, hidden_layers=int(p["hidden_layers"]), width=int(p["width"]),
                   learning_rate=float(p["learning_rate"]), w_phys=float(p["w_phys"]), w_ic=float(p["w_ic"]))


def tune_dpid(tau_c=(0.5, 1.0, 2.0, 5.0, 10.0, 20.0), reference=pid.TUNING_STEPS, seeds=(1000, 1001),
              config: simulator.LoopConfig = simulator.LoopConfig(duration=800.0),
              nmpc_config: nmpc.NMPCConfig = nmpc.NMPCConfig(),
              params: plant.QuadTankParams = plant.MINIMUM_PHASE, pairing: str = "diagonal",
              point: plant.OperatingPoint = plant.P_MINUS) -> dict:
    """Sweep the IMC closed-loop time constant of the DPID on :data:`quadtank.pid.TUNING_STEPS`.

    Each candidate runs in closed loop (same estimator, noise and limits as
    the scenarios, seeds distinct from theirs) and is scored by
    :func:`quadtank.nmpc.objective`, the NMPC's own cost.

    Parameters
    ----------
    tau_c : sequence of float
        Candidate closed-loop time constants [s].
    reference : callable
        The tuning reference.
    seeds : sequence of int
        Noise seeds; each candidate's score is the mean over them.
    config : LoopConfig
        Closed-loop settings.
    nmpc_config : NMPCConfig
        Bounds, slew limit and the cost weights of the score.
    params : QuadTankParams
        The plant.
    pairing : {"diagonal", "crossed"}
        Which input each loop drives.
    point : OperatingPoint
        Where the loops are linearised.

    Returns
    -------
    dict
        ``{"tau_c": [...], "objective": [...], "rmse": [...], "best": tau}``.
    """
    taus = [positive(t, "tau_c") for t in tau_c]
    if not taus:
        raise ValueError("tau_c must hold at least one candidate")
    if pairing not in pid.PAIRINGS:
        raise ValueError(f"pairing must be one of {tuple(pid.PAIRINGS)}, got {pairing!r}")
    scores, rmses = [], []
    for tau in taus:
        ctrl = pid.DecentralizedPID(pid.imc_tuning(tau, point.h, point.v, params, pairing), config.dt, nmpc_config.u_low,
                                nmpc_config.u_high, nmpc_config.du_max)
        runs = [simulator.run(ctrl, reference, config, seed=s, params=params, progress=False, estimator_params=params)
                for s in seeds]
        scores.append(float(np.mean([nmpc.objective(r, nmpc_config) for r in runs])))
        rmses.append(float(np.mean([results.performance(r)["rmse"] for r in runs])))
    return {"tau_c": taus, "objective": scores, "rmse": rmses, "best": taus[int(np.argmin(scores))]}
