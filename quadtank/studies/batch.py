r"""Multi-seed closed-loop batches (Sections V-G to V-I), parallel and resumable.

:func:`run_batch` runs every (controller, seed) pair of a scenario as an
independent closed loop, in parallel through joblib, and writes each run to
``directory`` as soon as it finishes (atomically, :func:`quadtank.loop.results.save`).
A batch that is interrupted resumes where it stopped: runs already on disk
are read back, not repeated. A batch in the cache (no ``directory`` given)
also reads back the runs of any other cached batch that made exactly the
same run: every finished run is filed under its request key
(:func:`run_key`) in one shared folder of the cache as well, so two
chapters that ask for the same closed loop run it once.

The parallel engine is joblib's. By default a local process pool (``loky``)
with ``n_jobs`` workers. With ``scheduler="tcp://HOST:8786"`` the runs go to
the workers of a dask.distributed cluster instead (joblib's dask backend);
the results are the same numbers, bit for bit. A cluster is two commands::

    dask scheduler --host HOST                     # prints its address
    dask worker tcp://HOST:8786 --nthreads 1       # on every machine, once per core

The workers need the package installed and ``directory`` reachable under
the same path (a shared folder); nothing else. Progress advances as runs
finish, in whatever order they do.

Each run is one loop on one compute thread (``threadpoolctl`` and torch
limit the BLAS, OpenMP and torch threads inside every run), so the real-time factors it reports are
single-core figures.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import shutil
import sys
import threading
import time

import joblib
import numpy as np
from tqdm.auto import tqdm

from quadtank import nmpc
from quadtank.controllers import pid
from quadtank.controllers.registry import CONTROLLER_NAMES, REGISTRY, make_controller
from quadtank.core import cache, scales
from quadtank.core.casadi_tools import can_compile
from quadtank.core.files import atomic_write, pending_temporaries, sweep_temporaries
from quadtank.core.hashing import content_hash, describe
from quadtank.core.threads import MAX_JOBS, check_jobs, compute_threads, thread_limit
from quadtank.core.validate import non_negative_int, positive_int
from quadtank.data import references
from quadtank.loop import results, simulator
from quadtank.studies import stats
from quadtank.studies.runspec import RunSpec

#: Seconds to wait for a dask scheduler to answer.
CONNECT_TIMEOUT = 10

__all__ = ["compare", "connect", "cluster_speedup", "run_batch", "run_key", "summarize", "bands",
           "METRICS", "BATCH_CONTROLLERS", "run_name", "MAX_SEEDS", "MAX_JOBS", "SHARED_RUNS"]

#: Most seeds one batch may run.
MAX_SEEDS = 10_000
#: The folder of the cache's batches where every run made in the cache is also filed under its request key.
SHARED_RUNS = "runs"
#: The metrics Table V reports.
METRICS = ("rmse", "nrmse", "ise", "rtf")
#: Controllers of the statistics chapter: the paper's three plus two yardsticks.
BATCH_CONTROLLERS = ("bilinear_koopman", "pinn", "dpid", "oracle", "linear_koopman")


def run_name(scenario: str, controller: str, seed: int) -> str:
    """File name of one run inside a batch directory.

    Parameters
    ----------
    scenario : str
        Scenario name.
    controller : str
        Controller name.
    seed : int
        Noise seed.

    Returns
    -------
    str
        ``"{scenario}-{controller}-seed{seed:03d}.npz"``.
    """
    return f"{scenario}-{controller}-seed{int(seed):03d}.npz"


def _shared(store: str | None, key: str) -> str | None:
    """The shared file of the run with request ``key`` (None when the batch shares nothing)."""
    return None if store is None else os.path.join(store, f"{key}.npz")


def _share(path: str, store: str | None, key: str, replace: bool = False) -> None:
    """File the run at ``path`` in the shared folder too: a hard link, or an atomic copy where links fail.

    With ``replace``, a file already there (one :func:`_adopt` could not trust) is replaced, atomically.
    """
    target = _shared(store, key)
    if target is None or (os.path.exists(target) and not replace):
        return
    if not replace:
        try:
            os.link(path, target)
            return
        except FileExistsError:  # another batch filed the same run meanwhile
            return
        except OSError:  # a file system without hard links: copied below
            pass
    with open(path, "rb") as src, atomic_write(target) as dst:
        shutil.copyfileobj(src, dst)


def _adopt(store: str | None, key: str, path: str):
    """The run with request ``key`` from the shared folder, copied to ``path``.

    Returns the run; None when there is none, and False when the file there cannot be trusted (damaged, or
    answering another request), so that the run made instead replaces it.
    """
    source = _shared(store, key)
    if source is None or not os.path.exists(source):
        return None
    try:
        stored = results.load(source)
    except ValueError:  # damaged: this batch runs it again and files its own
        return False
    if stored.request != key:
        return False
    with open(source, "rb") as src, atomic_write(path, follow=False) as dst:
        shutil.copyfileobj(src, dst)
    return stored


#: NMPC controllers this process has built for batch runs, by what they are built from: a later run that asks for
#: the same one takes it again, and every run starts it afresh (``reset``), so it computes what a new one would.
_BUILT: dict = {}
#: Controllers ``_BUILT`` keeps at most (the oldest is let go first).
MAX_BUILT = 32


def _controller(controller: str, fitted: dict | None, config: nmpc.NMPCConfig, dt: float,
                gains: pid.PIDGains | None):
    """The run's controller: an NMPC built before by this process for the same model and settings, or a new one."""
    if not REGISTRY[controller].needs_model:  # the DPID is built in microseconds
        return make_controller(controller, fitted, config, dt, gains=gains)
    model = (fitted or {}).get(controller)
    # per thread too: a dask worker started with several threads never hands one controller to two runs at once
    key = (threading.get_ident(), content_hash(controller=controller, model=describe(model), nmpc=describe(config),
                                               dt=float(dt)))
    if key not in _BUILT:
        if len(_BUILT) >= MAX_BUILT:
            del _BUILT[next(iter(_BUILT))]
        _BUILT[key] = make_controller(controller, fitted, config, dt, gains=gains)
    return _BUILT[key]


def _one(controller: str, fitted: dict | None, seed: int, spec: RunSpec, path: str, request: str,
         store: str | None = None) -> tuple:
    """Worker: build the controller, run the loop, write the run with its request key, return its metrics.

    In the cache (``store`` given), the run is made under a lock of its request in the shared folder, and
    filed there before the lock ends: a batch of another process that asks for the same run meanwhile
    waits, then copies it instead of running it again. Returns ``(controller, seed, metrics, ran)``.
    """
    guard = cache.locked(os.path.join(store, f"{request}.lock"),
                         f"batch: run {run_name(spec.scenario, controller, seed)}: another process is making it; "
                         "waiting for it to finish") if store is not None else contextlib.nullcontext()
    with guard:
        stored = _adopt(store, request, path)  # made by another process while this one waited
        if isinstance(stored, results.ClosedLoopResult):
            return controller, seed, results.performance(stored), False
        with thread_limit(1):  # one compute thread per worker (BLAS, OpenMP and torch), whatever the worker's settings
            ctrl = _controller(controller, fitted, spec.config, spec.loop.dt, spec.gains)
            res = simulator.run(ctrl, references.scenario(spec.scenario), spec.loop, seed=seed, scenario=spec.scenario,
                                progress=False, truth=simulator.SimulatedPlant(spec.params, change=spec.change))
        res.request = request
        results.save(res, path, follow=False)  # a link under a run's name is replaced, never written through
        _share(path, store, request, replace=stored is False)
    return controller, seed, results.performance(res), True


def run_key(controller: str, model, seed: int, spec: RunSpec) -> str:
    """A hash of everything one run depends on: the controller, its model, its seed and the batch's request.

    The model is described whole (:func:`quadtank.core.hashing.describe`): its
    matrices or weights, its plant parameters and operating point, its
    dictionary. A run on disk is reused only when its stored key equals the
    requested one.

    Parameters
    ----------
    controller : str
        Controller name.
    model : Model or None
        Its model (None for the DPID).
    seed : int
        Noise seed.
    spec : RunSpec
        The scenario, loop, NMPC settings, plant, plant change and DPID
        gains (the gains are part of a DPID run's key only when given).

    Returns
    -------
    str
        The key.
    """
    extra = {} if spec.gains is None or controller != "dpid" else {"gains": describe(spec.gains)}
    setpoints = _setpoints_digest(spec.scenario, spec.loop.duration, spec.loop.dt, spec.config.horizon)
    return content_hash(controller=controller, model=describe(model), scenario=spec.scenario, setpoints=setpoints,
                        seed=int(seed), loop=describe(spec.loop), nmpc=describe(spec.config),
                        plant=describe(spec.params), change=describe(spec.change),
                        code=cache.code_fingerprint("studies.batch"), **extra)


@functools.lru_cache(maxsize=64)
def _setpoints_digest(scenario: str, duration: float, dt: float, horizon: int) -> str:
    """A hash of the scenario's set-points at every sample a run can read, previews included: its content, not its
    name (once per scenario and length, not once per run; the set-points are module code, in the fingerprint too)."""
    n = int(round(duration / dt)) + 1 + horizon
    return content_hash(references.evaluate(references.scenario(scenario), np.arange(n) * dt))


def _key(fitted: dict | None, controllers, spec: RunSpec) -> str:
    """A short hash of everything the batch's runs depend on besides scenario and seed (the default folder's name)."""
    models = {name: describe((fitted or {}).get(name)) for name in sorted(controllers)}
    extra = {} if spec.gains is None or "dpid" not in controllers else {"gains": describe(spec.gains)}
    return content_hash(models=models, loop=describe(spec.loop), nmpc=describe(spec.config),
                        plant=describe(spec.params), change=describe(spec.change),
                        code=cache.code_fingerprint("studies.batch"), **extra)


def run_batch(spec: RunSpec, fitted: dict | None, controllers=BATCH_CONTROLLERS, seeds=range(10), directory=None,
              n_jobs: int | None = None, progress: bool | None = None, scheduler: str | None = None) -> dict:
    """Run (or resume) a batch of closed loops: every controller on every seed.

    Parameters
    ----------
    spec : RunSpec
        What every run is asked for: the scenario, the loop, the NMPC
        settings, the simulated plant (a mismatch when not the models' own;
        the estimator keeps the nominal one), a step in the plant during
        every run, and the DPID's gains (by default
        :func:`quadtank.controllers.pid.imc_tuning` of
        :data:`quadtank.controllers.pid.BOOK_TAU_C`). All of it is part of
        every run's key (:func:`run_key`).
    fitted : dict
        Models by name (:func:`quadtank.studies.book_models.control_models`);
        may be None when only ``"dpid"`` runs.
    controllers : sequence of str
        Names of :data:`quadtank.controllers.CONTROLLER_NAMES`.
    seeds : iterable of int
        Noise seeds; the same seed gives every controller the same noise.
    directory : path, optional
        Where the runs are written; by default a folder of the cache named
        after a hash of the models and settings, so a rerun resumes. In the
        cache, a run that another batch already made with the same request
        (:func:`run_key`) is copied from the cache's shared folder instead of
        being run again, and a run that a batch of another process is making
        is waited for and copied (each run is made under a lock of its key);
        a batch in a ``directory`` of its own runs everything it does not
        find there.
    n_jobs : int, optional
        Parallel workers (joblib); by default one per core this process may use
        (``$QUADTANK_THREADS`` when set: see :func:`quadtank.core.threads.compute_threads`),
        at most :data:`quadtank.core.threads.MAX_JOBS` whatever the environment says.
    progress : bool, optional
        Progress bar over the runs, advanced as each run finishes.
    scheduler : str, optional
        Address of a dask.distributed scheduler (``tcp://host:8786``): the
        runs go to its workers instead of the local process pool. The
        workers need the package and access to ``directory``; start them
        with one thread each (``dask worker ADDRESS --nthreads 1``).

    Returns
    -------
    dict
        ``{"directory": str, "scenario": str, "metrics": {controller: {metric: [value per seed]}},
        "seeds": [...], "ran": runs made here, "reused": runs read back or copied, "wall_time": s,
        "workers": local workers (None on a dask cluster)}``.
    """
    if not isinstance(spec, RunSpec):
        raise ValueError(f"spec must be a quadtank.studies.runspec.RunSpec, got {type(spec).__name__}")
    names, seeds = _checked_request(fitted, controllers, seeds)
    workers = min(compute_threads(), MAX_JOBS) if n_jobs is None else check_jobs(n_jobs)  # capped, whatever the env
    directory, store = _folders(spec, fitted, names, directory)
    client = connect(scheduler) if scheduler is not None else None
    own = {run_name(spec.scenario, name, seed) for name in names for seed in seeds}  # the only files it writes
    sweep_temporaries(directory, own)  # what a killed earlier batch left half-written of them, nothing else
    if store is not None:  # the cache's own folder
        sweep_temporaries(store)
    done, todo = _stored_runs(spec, fitted, names, seeds, directory, store)
    show = not scales.progress_disabled() if progress is None else progress
    start = time.perf_counter()
    try:
        ran = _run_todo(todo, spec, fitted, store, workers, client, show, done)
    except BaseException:  # SIGTERM or Ctrl-C included: a worker cut off mid-write leaves no temporary file
        _sweep_after_workers(directory, own)
        raise
    finally:
        if client is not None:
            client.close()
    metrics = {name: {m: [done[name, s][m] for s in seeds] for m in METRICS + ("solver_failures",)}
               for name in names}
    return {"directory": directory, "scenario": spec.scenario, "seeds": seeds, "metrics": metrics, "ran": ran,
            "reused": len(names) * len(seeds) - ran, "wall_time": time.perf_counter() - start,
            "workers": None if client is not None else workers}


def _checked_request(fitted: dict | None, controllers, seeds) -> tuple:
    """The batch's controller names and seeds, each checked before any run (and every model they need)."""
    names = tuple([controllers] if isinstance(controllers, str) else controllers)
    if not names or len(set(names)) != len(names):
        raise ValueError(f"controllers must name at least one controller, each once, got {names!r}")
    for name in names:
        if name not in REGISTRY:
            raise ValueError(f"controllers: unknown controller {name!r}; choose from {CONTROLLER_NAMES}")
    if isinstance(seeds, range) and len(seeds) > MAX_SEEDS:
        raise ValueError(f"seeds: at most {MAX_SEEDS} per batch, got {len(seeds)}")
    seeds = list(seeds)
    if len(seeds) > MAX_SEEDS:
        raise ValueError(f"seeds: at most {MAX_SEEDS} per batch, got {len(seeds)}")
    seeds = [non_negative_int(s, "seeds") for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct and at least one, got {seeds}")
    for name in names:
        if REGISTRY[name].needs_model and name not in (fitted or {}):
            raise ValueError(f"fitted must hold a {name!r} model for that controller")
    return names, seeds


def _folders(spec: RunSpec, fitted: dict | None, names: tuple, directory) -> tuple:
    """The batch's folder (by default one of the cache named after its request) and the cache's shared folder."""
    store = None  # a batch in a folder of its own shares nothing with the cache
    if directory is None:
        directory = os.fspath(cache.entry("batch", _key(fitted, names, spec)))
        store = os.fspath(cache.entry("batch", SHARED_RUNS))
    directory = os.fspath(directory)
    try:
        for folder in (directory, store) if store is not None else (directory,):
            os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"directory: cannot create {exc.filename} ({exc.strerror})") from None
    if not os.access(directory, os.W_OK | os.X_OK):
        raise ValueError(f"directory: {directory} is not writable")
    return directory, store


def _stored_runs(spec: RunSpec, fitted: dict | None, names: tuple, seeds: list, directory: str, store) -> tuple:
    """The runs already made for exactly this request (their metrics), and those still to make."""
    done, todo = {}, []
    for name in names:
        model = (fitted or {}).get(name) if REGISTRY[name].needs_model else None
        for seed in seeds:
            path = os.path.join(directory, run_name(spec.scenario, name, seed))
            key = run_key(name, model, seed, spec)
            if os.path.exists(path):
                try:
                    stored = results.load(path)
                except ValueError as exc:  # a damaged or foreign file is run again, never trusted
                    print(f"batch: {path} is run again: {str(exc).splitlines()[0]}", file=sys.stderr)
                else:
                    if stored.request == key:
                        done[name, seed] = results.performance(stored)
                        _share(path, store, key)
                        continue
                    print(f"batch: {path} is run again: it answers another request", file=sys.stderr)
            stored = _adopt(store, key, path)  # the same run, made by another batch of the cache
            if isinstance(stored, results.ClosedLoopResult):
                done[name, seed] = results.performance(stored)
                continue
            todo.append((name, seed, path, key))
    return done, todo


def _run_todo(todo: list, spec: RunSpec, fitted: dict | None, store, workers: int, client, show: bool,
              done: dict) -> int:
    """Make the runs still to make, slowest first, in the pool or on the cluster; their metrics go to ``done``.

    Returns the number of runs made here (a run another process made while this one waited for it is read back).
    """
    if not todo:
        return 0
    if can_compile(say=False):
        _compile_once({name for name, *_ in todo}, fitted, spec)
    todo = sorted(todo, key=lambda item: -_cost(item[0]))  # the slowest runs first, so the pool stays busy
    jobs = [joblib.delayed(_one)(name, fitted if REGISTRY[name].needs_model else None, seed, spec, path, key, store)
            for name, seed, path, key in todo]
    ran = 0
    bar = tqdm(total=len(todo), desc=f"batch {spec.scenario}", unit="run", disable=not show)
    backend = joblib.parallel_config(backend="dask", client=client) if client is not None else contextlib.nullcontext()
    with backend:
        local = min(workers, len(todo))  # never more processes than runs
        runner = joblib.Parallel(n_jobs=-1 if client is not None else local, return_as="generator_unordered")
        for name, seed, perf, made in runner(jobs):
            done[name, seed] = perf
            ran += made
            bar.update(1)
    bar.close()
    return ran


def _sweep_after_workers(directory: str, names: set, wait: float = 10.0) -> None:
    """Remove the temporaries of the runs ``names`` that stopped workers left, waiting (up to ``wait`` s) for them."""
    deadline = time.monotonic() + wait
    while True:
        sweep_temporaries(directory, names)
        if not pending_temporaries(directory, names) or time.monotonic() > deadline:
            return
        time.sleep(0.1)


def connect(address: str):
    """A dask.distributed client of the scheduler at ``address``, or a ``ValueError`` naming ``scheduler``.

    Parameters
    ----------
    address : str
        Scheduler address, e.g. ``tcp://127.0.0.1:8786``.

    Returns
    -------
    distributed.Client
        A connected client (not the default one); close it when done.
    """
    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"scheduler must be a scheduler address such as tcp://127.0.0.1:8786, got {address!r}")
    try:
        from distributed import Client
    except ImportError as exc:
        raise ValueError(f"scheduler: dask.distributed is not installed ({exc.name})") from None
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port

    try:  # an address that cannot be one is refused before a client exists (a failed one hangs as it is collected)
        scheme, location = parse_address(address.strip())
        if scheme in ("tcp", "tls"):
            parse_host_port(location)
    except ValueError as exc:
        raise ValueError(f"scheduler: {address!r} is not a scheduler address such as tcp://127.0.0.1:8786 "
                         f"({str(exc).splitlines()[0]})") from None
    try:
        return Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ValueError(f"scheduler: cannot connect to {address} ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0][:160] if str(exc) else 'no answer'})") from None


def cluster_speedup(fitted: dict | None, spec: RunSpec = RunSpec("sine"), controllers=("bilinear_koopman", "dpid"),
                    seeds=range(4), workers=(1, 2)) -> dict:
    """Time one batch on local dask.distributed clusters of 1 and 2 worker processes (one thread each).

    Each cluster is started on 127.0.0.1, runs the batch into a fresh
    temporary folder through ``run_batch(..., scheduler=...)``, and is shut
    down, whatever happens.

    Parameters
    ----------
    fitted : dict or None
        Models by name.
    spec : RunSpec
        The request of the batch's runs.
    controllers : sequence of str
        Controllers of the batch.
    seeds : iterable of int
        Seeds of the batch.
    workers : sequence of int
        Worker counts to time.

    Returns
    -------
    dict
        ``{"workers": [...], "wall_time": [s per cluster], "runs": n, "identical": bool}``;
        ``identical`` is True when every cluster gave the same metrics (timings aside).
    """
    import tempfile

    from distributed import LocalCluster

    seeds = list(seeds)
    times, metrics = [], []
    for n in workers:
        with tempfile.TemporaryDirectory() as tmp, \
                LocalCluster(n_workers=positive_int(n, "workers"), threads_per_worker=1, processes=True,
                             host="127.0.0.1", dashboard_address=None) as cluster:
            start = time.perf_counter()
            out = run_batch(spec, fitted, controllers, seeds, directory=tmp, progress=False,
                            scheduler=cluster.scheduler_address)
            times.append(time.perf_counter() - start)
            metrics.append({name: {m: v for m, v in per.items() if m != "rtf"} for name, per in out["metrics"].items()})
    return {"workers": list(workers), "wall_time": times, "runs": len(seeds) * len(controllers),
            "identical": all(m == metrics[0] for m in metrics)}


def _compile_once(names, fitted, spec: RunSpec):
    """Compile every library the runs need here, once, so that the workers only load them from the cache."""
    loop = spec.loop
    short = dataclasses.replace(loop, duration=2 * loop.dt)
    if spec.change is not None:  # a sample on either side of the change, so that both plants' steps are built
        short = dataclasses.replace(loop, duration=spec.change.time + 2 * loop.dt)
    for name in sorted(names):
        if REGISTRY[name].needs_model and not spec.config.compiles:
            continue  # an NMPC on CasADi's virtual machine has nothing to compile
        ctrl = _controller(name, fitted if REGISTRY[name].needs_model else None, spec.config, loop.dt, spec.gains)
        simulator.run(ctrl, references.scenario(spec.scenario), short,
                      truth=simulator.SimulatedPlant(spec.params, change=spec.change), progress=False)


def _cost(controller: str) -> float:
    """Rough relative run time, to start the slow runs first."""
    return {"pinn": 10.0, "oracle": 3.5, "bilinear_koopman": 2.0, "linear_koopman": 1.8}.get(controller, 0.5)


def summarize(batch: dict, confidence: float = 0.99) -> dict:
    """Table V: ``{controller: {metric: stats.summary(values)}}`` for the metrics of :data:`METRICS`.

    Parameters
    ----------
    batch : dict
        A result of :func:`run_batch`.
    confidence : float
        Level of the confidence intervals.

    Returns
    -------
    dict
        The summaries.
    """
    return {name: {m: stats.summary(values, confidence) for m, values in per.items() if m in METRICS}
            for name, per in batch["metrics"].items()}


def bands(batch: dict, controller: str) -> dict:
    """Mean and standard deviation over the seeds of a controller's time series, read from the batch files.

    Parameters
    ----------
    batch : dict
        A result of :func:`run_batch`.
    controller : str
        One of its controllers.

    Returns
    -------
    dict
        ``{"t", "r", "h_mean", "h_std", "u_mean", "u_std"}`` (each ``(n, 4)`` or ``(n, 2)``).
    """
    runs = [results.load(os.path.join(batch["directory"], run_name(batch["scenario"], controller, s)))
            for s in batch["seeds"]]
    H = np.stack([r.h for r in runs])
    U = np.stack([r.u for r in runs])
    ddof = 1 if len(runs) > 1 else 0
    return {"t": runs[0].t, "r": runs[0].r, "h_mean": H.mean(0), "h_std": H.std(0, ddof=ddof),
            "u_mean": U.mean(0), "u_std": U.std(0, ddof=ddof)}


def compare(batches: dict, pairs, metric: str = "rmse", alpha: float = 0.01) -> dict:
    """Pairs of controllers compared over the seeds of a batch (:func:`quadtank.studies.stats.compare`).

    Parameters
    ----------
    batches : dict
        :func:`run_batch` results by scenario.
    pairs : sequence of tuple
        ``(key, scenario, first, second, ...)``: each compares ``first``
        against ``second`` on ``scenario`` (further items are ignored, for
        example a label).
    metric : str
        Metric compared, one of :data:`METRICS`.
    alpha : float
        Level of the Welch and Mann-Whitney tests.

    Returns
    -------
    dict
        ``{key: comparison}``.
    """
    out = {}
    for key, scenario, a, b, *_ in pairs:
        if scenario not in batches:
            raise ValueError(f"pairs: no batch of scenario {scenario!r} (there are {sorted(batches)})")
        runs = batches[scenario]["metrics"]
        for name in (a, b):
            if name not in runs:
                raise ValueError(f"pairs: {name!r} is not in the {scenario} batch (it has {sorted(runs)})")
            if metric not in runs[name]:
                raise ValueError(f"metric must be one of {sorted(runs[name])}, got {metric!r}")
        out[key] = stats.compare(runs[a][metric], runs[b][metric], alpha)
    return out
