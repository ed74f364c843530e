"""Fixtures shared by the test modules, and the suite's environment.

Progress bars stay silent in tests because this file sets ``TQDM_DISABLE``
(the package itself never guesses whether it runs under pytest). Every test
gets its own cache folder, so no test reads a model or a study another test,
or a previous run, left behind. Only the compiled libraries are shared by
the session's tests: each is named by the hash of its C source and checked
against the hash of its bytes before it is loaded, so sharing them changes
no result, and the NMPCs, compiled by default, are compiled once per
session instead of once per test.
"""

import os
import subprocess
import sys
import time

import numpy as np
import pytest

os.environ.setdefault("TQDM_DISABLE", "1")
if os.environ.get("PYTEST_XDIST_WORKER"):
    # one compute thread per test worker: two workers with two torch/BLAS threads each oversubscribe two cores
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from quadtank import (
    models,
    plant,  # noqa: E402
)
from quadtank.core import cache
from quadtank.data import dataset


@pytest.fixture(scope="session")
def _compiled_libraries(tmp_path_factory):
    return tmp_path_factory.mktemp("compiled")


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch, _compiled_libraries):
    """A fresh ``$QUADTANK_CACHE`` for every test (beside its ``tmp_path``), its compiled libraries the session's."""
    folder = tmp_path_factory.mktemp("cache")
    (folder / "compiled").symlink_to(_compiled_libraries, target_is_directory=True)
    monkeypatch.setenv(cache.CACHE_ENV, str(folder))


@pytest.fixture
def at_once():
    """Run a Python script in several processes that start its work at the same moment, each on its own cache.

    The script waits until the time (``time.time()``) given as its first argument, after its imports. The
    fixture is a function ``run(script, caches, timeout=300)``: one process per cache folder of ``caches``,
    all of which must succeed; it returns their ``(stdout, stderr)``.
    """

    def run(script: str, caches, timeout: float = 300.0) -> list:
        when = time.time() + 12.0  # after every import, even on a busy machine
        procs = []
        try:
            for folder in caches:
                procs.append(subprocess.Popen([sys.executable, "-c", script, str(when)],
                                              env={**os.environ, cache.CACHE_ENV: os.fspath(folder)},
                                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
            outs = [p.communicate(timeout=timeout) for p in procs]
        finally:  # a timeout or a failed start leaves no process behind
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
        assert [p.returncode for p in procs] == [0] * len(procs), [err[-500:] for _, err in outs]
        return outs

    return run


@pytest.fixture(scope="module")
def data():
    """A short identification record (fast mode, seed 7)."""
    return dataset.generate(dataset.ExcitationConfig.fast(seed=7))


@pytest.fixture(scope="module")
def fitted():
    """Two models of the plant at the controller's 0.2 s period: the oracle and the linearisation."""
    u0 = np.array(plant.P_MINUS.v)
    return {"oracle": models.PlantModel(dt=0.2, substeps=4),
            "linearization": models.LinearizedModel(plant.linearize(plant.steady_state(u0), u0, dt=0.2))}


# ----- real servers on this machine, started and stopped by the tests ---------------------------------
def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(procs):
    """Terminate, then kill, every process (and wait for it): nothing outlives the test."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=20)
        except Exception:  # noqa: BLE001 - a server that ignores SIGTERM is killed
            p.kill()
            p.wait(timeout=20)


@pytest.fixture
def dask_scheduler(tmp_path):
    """A dask.distributed scheduler and two one-thread worker processes on 127.0.0.1; yields the address."""
    import json
    import subprocess
    import sys
    import time
    from pathlib import Path

    from distributed import Client

    dask = str(Path(sys.executable).parent / "dask")
    info = tmp_path / "scheduler.json"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(_free_port()),
                               "--no-dashboard", "--scheduler-file", str(info)], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.time() + 60
        while not info.exists() and time.time() < deadline:
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen([dask, "worker", address, "--nthreads", "1", "--nworkers", "1",
                                           "--no-dashboard", "--memory-limit", "0",
                                           "--local-directory", str(tmp_path / "workers")], env=env,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        _stop(procs[1:])
        _stop(procs[:1])


@pytest.fixture
def postgres_url():
    """A PostgreSQL server initialised in a temporary folder, listening on 127.0.0.1; yields its URL.

    As root the server runs as the ``postgres`` user (PostgreSQL refuses to run as root). The test
    command installs Debian's ``postgresql`` package when it is missing; without its binaries the
    test is skipped with that message.
    """
    import glob
    import shutil
    import subprocess
    import tempfile
    import time

    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if not found:
        pytest.skip("PostgreSQL server binaries not found: install Debian's postgresql package "
                    "(scripts/test.sh does so as root)")
    bindir = os.path.dirname(found[-1])
    folder = tempfile.mkdtemp(prefix="quadtank-pg-", dir="/tmp")
    as_user = []
    if os.geteuid() == 0:
        import pwd

        user = pwd.getpwnam("postgres")
        os.chown(folder, user.pw_uid, user.pw_gid)
        as_user = ["runuser", "-u", "postgres", "--"]
    data = os.path.join(folder, "data")
    subprocess.run(as_user + [f"{bindir}/initdb", "-D", data, "-A", "trust", "-U", "postgres", "--no-sync"],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    port = _free_port()
    server = subprocess.Popen(as_user + [f"{bindir}/postgres", "-D", data, "-h", "127.0.0.1", "-p", str(port),
                                         "-k", folder, "-c", "fsync=off"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        import psycopg

        deadline = time.time() + 60
        while True:
            try:
                psycopg.connect(host="127.0.0.1", port=port, user="postgres", dbname="postgres").close()
                break
            except psycopg.OperationalError:
                if time.time() > deadline or server.poll() is not None:
                    raise
                time.sleep(0.2)
        yield f"postgresql://postgres@127.0.0.1:{port}/postgres"
    finally:
        _stop([server])
        shutil.rmtree(folder, ignore_errors=True)
