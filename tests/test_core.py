"""The shared validators, the atomic writer and the content hash (quadtank.core), property-based."""

import math
import os

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from quadtank.core import files, hashing, interrupts, threads, validate

numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6))


@given(numbers)
def test_positive_accepts_exactly_the_positive_finite_numbers(x):
    ok = math.isfinite(x) and x > 0
    if ok:
        assert validate.positive(x, "f") == float(x)
    else:
        with pytest.raises(ValueError, match="^f must be positive"):
            validate.positive(x, "f")


@given(numbers)
def test_non_negative_accepts_exactly_the_non_negative_finite_numbers(x):
    if math.isfinite(x) and x >= 0:
        assert validate.non_negative(x, "f") == float(x)
    else:
        with pytest.raises(ValueError, match="^f must be non-negative"):
            validate.non_negative(x, "f")


@given(st.one_of(numbers, st.booleans(), st.text(max_size=3), st.none()))
def test_positive_int_accepts_exactly_the_whole_positive_numbers(x):
    ok = (not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x) and x == int(x) and x >= 1)
    if ok:
        assert validate.positive_int(x, "n") == int(x)
    else:
        with pytest.raises(ValueError, match="^n must be a positive integer"):
            validate.positive_int(x, "n")


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=6))
def test_as_finite_array_never_lets_nan_through(values):
    if all(math.isfinite(v) for v in values):
        np.testing.assert_array_equal(validate.as_finite_array(values, "x"), values)
    else:
        with pytest.raises(ValueError, match="x must be finite"):
            validate.as_finite_array(values, "x")


def test_atomic_write_leaves_nothing_behind_on_failure(tmp_path):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with files.atomic_write(target) as fh:
            fh.write(b"partial")
            raise RuntimeError("interrupted")
    assert target.read_bytes() == b"old" and os.listdir(tmp_path) == ["out.bin"]
    with files.atomic_write(target) as fh:
        fh.write(b"new")
    assert target.read_bytes() == b"new" and os.listdir(tmp_path) == ["out.bin"]
    with pytest.raises(ValueError, match="mode"):
        with files.atomic_write(target, "a"):
            pass


def test_content_hash_depends_on_values_shape_and_settings():
    a = np.arange(6.0)
    key = hashing.content_hash(a, x=1)
    assert key == hashing.content_hash(a.copy(), x=1) and len(key) == 16
    assert key != hashing.content_hash(a.reshape(2, 3), x=1)
    assert key != hashing.content_hash(a, x=2)
    assert key != hashing.content_hash(a + 1e-12, x=1)


def test_a_deferred_sigterm_lands_where_it_is_allowed():
    import os
    import signal

    previous = interrupts.terminate_on_sigterm()
    try:
        reached = []
        with pytest.raises(SystemExit) as exit_info:
            with interrupts.sigterm_deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                reached.append("deferred")  # held back: the block goes on
                with interrupts.sigterm_allowed():
                    reached.append("never")
        assert reached == ["deferred"] and exit_info.value.code == 143
        assert interrupts.terminated()
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_compute_threads_splits_the_budget_between_workers(monkeypatch):
    monkeypatch.setenv(threads.THREADS_ENV, "6")
    assert threads.compute_threads() == 6
    assert threads.compute_threads(2) == 3
    assert threads.compute_threads(4) == 1
    assert threads.compute_threads(50) == 1
    monkeypatch.delenv(threads.THREADS_ENV)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert threads.compute_threads() == 3
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert threads.compute_threads() == len(os.sched_getaffinity(0))


@pytest.mark.parametrize("value", ["0", "-2", "two", "1.5"])
def test_compute_threads_rejects_a_bad_budget_naming_the_variable(monkeypatch, value):
    monkeypatch.setenv(threads.THREADS_ENV, value)
    with pytest.raises(ValueError, match="QUADTANK_THREADS"):
        threads.compute_threads()


def test_thread_limit_limits_torch_and_blas_and_restores_them():
    torch = pytest.importorskip("torch")
    import threadpoolctl

    before = torch.get_num_threads()
    with threads.thread_limit(1) as n:
        assert n == 1 and torch.get_num_threads() == 1
        assert all(p["num_threads"] == 1 for p in threadpoolctl.threadpool_info())
        with threads.thread_limit(8) as inner:  # a section inside keeps the smaller limit
            assert inner == 1 and torch.get_num_threads() == 1
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before


def test_check_jobs_bounds_the_worker_count():
    assert threads.check_jobs(1) == 1
    assert threads.check_jobs(threads.MAX_JOBS) == threads.MAX_JOBS
    for bad in (0, -1, threads.MAX_JOBS + 1, 2.5, True):
        with pytest.raises(ValueError, match="n_jobs"):
            threads.check_jobs(bad)


def test_output_goes_only_to_a_regular_file_or_a_new_name(tmp_path):
    os.mkfifo(tmp_path / "fifo")
    for bad, why in (("/dev/null", "not a regular file"), (str(tmp_path / "fifo"), "not a regular file"),
                     (str(tmp_path), "is a directory"), ("/proc/quadtank-x", "cannot write in /proc")):
        with pytest.raises(ValueError, match=f"--out: .*{why}"):
            files.writable_path(bad, "--out")
    assert files.writable_path(tmp_path / "new" / "file.csv", "--out")  # a new name in a new folder
    assert os.path.exists("/dev/null") and not os.path.isfile("/dev/null")  # the device is still a device


def test_a_symbolic_link_is_followed_to_the_file_it_names(tmp_path):
    (tmp_path / "real.txt").write_text("old")
    os.symlink(tmp_path / "real.txt", tmp_path / "link.txt")
    with files.atomic_write(tmp_path / "link.txt", "w") as fh:
        fh.write("new")
    assert os.path.islink(tmp_path / "link.txt") and (tmp_path / "real.txt").read_text() == "new"


def test_only_the_package_s_own_stale_temporaries_are_swept(tmp_path):
    mine = tmp_path / ".notes.999999.abc.tmp"  # a user's file that merely looks like a temporary
    mine.write_text("keep")
    stale = tmp_path / f".out.csv.999999.{files.TEMPORARY_MARK}abc.tmp"  # a killed writer's, process gone
    stale.write_text("half")
    live = tmp_path / f".out.csv.{os.getpid()}.{files.TEMPORARY_MARK}def.tmp"  # this process's own, in use
    live.write_text("busy")
    with files.atomic_write(tmp_path / "out.csv", "w") as fh:  # the next write of the same file sweeps
        fh.write("whole")
    assert not stale.exists() and mine.read_text() == "keep" and live.exists()
    assert (tmp_path / "out.csv").read_text() == "whole"
    assert files.sweep_temporaries(tmp_path) == 0


def test_keep_freed_memory_is_set_once_and_says_whether_it_holds():
    glibc = hasattr(os, "confstr") and "CS_GNU_LIBC_VERSION" in os.confstr_names
    first = threads.keep_freed_memory()
    assert first is threads.keep_freed_memory()
    if glibc:
        assert first is True
