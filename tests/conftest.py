"""Fixtures shared by the test modules, and the suite's environment.

Progress bars stay silent in tests because this file sets ``TQDM_DISABLE``
(the package itself never guesses whether it runs under pytest). Every test
gets its own cache folder, so no test reads a model or a study another test,
or a previous run, left behind.
"""

import os

import numpy as np
import pytest

os.environ.setdefault("TQDM_DISABLE", "1")
if os.environ.get("PYTEST_XDIST_WORKER"):
    # one compute thread per test worker: two workers with two torch/BLAS threads each oversubscribe two cores
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from quadtank import cache, dataset, models, plant  # noqa: E402


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path, monkeypatch):
    """A fresh ``$QUADTANK_CACHE`` for every test."""
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "cache"))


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
