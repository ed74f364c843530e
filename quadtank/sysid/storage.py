"""Where Optuna studies live: SQLite, journal or PostgreSQL, one creator at a time."""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import time
import warnings
from dataclasses import dataclass

import optuna

from quadtank.core import cache, scales
from quadtank.core.files import open_regular, writable_path
from quadtank.core.interrupts import sigterm_allowed, sigterm_deferred
from quadtank.core.threads import check_jobs, compute_threads, thread_limit
from quadtank.core.validate import non_negative_int, positive_int

__all__ = ["MAX_TRIALS", "StudySettings", "check_storage"]


#: Seconds between a running trial's heartbeats, and after which a silent one counts as failed.
HEARTBEAT, GRACE = 20, 60

MAX_TRIALS = 10_000  # most completed trials a study is asked to hold [-]

SQLITE_TIMEOUT = 60  # one attempt's wait for a SQLite study file's write lock [s]

LOCK_WAIT = 600  # how long a study file locked by another process is waited for, in all [s]

#: Prefix of a file-based study storage (Optuna's journal): ``journal:/path/to/study.log``.
JOURNAL = "journal:"


@dataclass(frozen=True)
class StudySettings:
    """Where a study lives and how its trials run: storage, name, sampler seed and parallel trials.

    Examples
    --------
    >>> StudySettings(n_jobs=2).seed
    0
    >>> StudySettings(study_name="")
    Traceback (most recent call last):
    ...
    ValueError: study_name must be None or a non-empty string, got ''
    """

    storage: str | None = None  # an Optuna storage URL or journal:PATH; None: a SQLite file in the cache
    study_name: str | None = None  # None: a name from a hash of the data and settings
    seed: int = 0  # seed of the TPE sampler [-]
    n_jobs: int = 1  # parallel trials (Optuna threads), at most quadtank.core.threads.MAX_JOBS [-]

    def __post_init__(self):
        for name in ("storage", "study_name"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, str) or not value):
                raise ValueError(f"{name} must be None or a non-empty string, got {value!r}")
        non_negative_int(self.seed, "seed")
        check_jobs(self.n_jobs)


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


def _check_journal(path: str) -> None:
    """Refuse a journal file with a complete line that is not a JSON object (a torn last line is Optuna's to drop)."""
    import json

    if not os.path.exists(path):
        return
    with open_regular(path, "storage") as fh:
        for number, line in enumerate(fh, start=1):
            if not line.endswith(b"\n"):
                break  # a write cut off mid-line: Optuna ignores it
            try:
                ok = isinstance(json.loads(line), dict)
            except ValueError:
                ok = False
            if not ok:
                raise ValueError(f"storage: {path} is not a readable Optuna journal (line {number} is not one of "
                                 "its records)")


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
        writable_path(path, "storage")  # a folder, a device, a FIFO or a place that takes no files: refused now
        _check_journal(path)
        try:
            journal = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(path))
            journal.get_all_studies()  # the whole log is read now: a damaged one is named before any work
            return journal
        except (ValueError, KeyError, TypeError, OSError) as exc:  # a journal whose lines are not Optuna's
            raise ValueError(f"storage: {path} is not a readable Optuna journal ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else 'damaged'})") from None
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
def sole_creator(storage: str | None, name: str):
    """Hold the lock of the cache's study ``name``: one process runs it at a time; others wait, then read it.

    Processes that share a study split its trials (see :func:`run_trials`), and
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


def name_of_study(kind: str, key: str, study_name: str | None) -> str:
    """The name of the study of ``kind`` on the data and settings hashed in ``key``: ``study_name`` if given."""
    return study_name or f"{kind}-{key}"


def open_study(kind: str, key: str, storage: str | None, seed: int, study_name: str | None, first: dict):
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
    name = name_of_study(kind, key, study_name)
    url = cache.optuna_storage(storage)
    with _creation_lock(url):  # two processes creating one SQLite file would collide
        store = _storage(storage)
        try:
            store.create_new_study([optuna.study.StudyDirection.MINIMIZE], name)
            created = True
        except optuna.exceptions.DuplicatedStudyError:
            created = False
        study = optuna.load_study(study_name=name, storage=store)
        if created:  # "kind" is written last: a study that has it is bound and has its first trial queued
            study.set_user_attr("key", key)
            study.enqueue_trial(first)
            study.set_user_attr("kind", kind)
    bound = study.user_attrs
    for _ in range(100):  # another process created it a moment ago and is binding it
        if bound.get("kind") and bound.get("key"):
            break
        time.sleep(0.05)
        bound = study.user_attrs
    if (bound.get("kind"), bound.get("key")) != (kind, key):
        raise ValueError(f"study_name: {name!r} already holds a {bound.get('kind')} study of other data or settings; "
                         "choose another name")
    # seeded by the trials there were before this call (the first trial queued just now is not one of them)
    study.sampler = optuna.samplers.TPESampler(seed=seed + len(study.trials) - (1 if created else 0))
    return study, isinstance(store, optuna.storages.RDBStorage)


def unique_trial(study, trial, seed: int):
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


def run_trials(study, heartbeat: bool, objective, n_trials: int, n_jobs: int, progress: bool):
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
    show = not scales.progress_disabled() if progress is None else bool(progress)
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
