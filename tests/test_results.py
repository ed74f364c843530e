"""Closed-loop results: Table V's metrics, save and load (quadtank.loop.results)."""

import dataclasses
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadtank import controllers
from quadtank.data import references
from quadtank.loop import results, simulator

SHORT = simulator.LoopConfig(duration=120.0)


def test_performance_uses_table_v_arithmetic():
    n = 100
    t = 0.2 * np.arange(n)
    r = np.column_stack([np.where(t < 10, 10.0, 16.0), np.full(n, 12.0)])
    h = np.zeros((n, 4))
    h[:, :2] = r + np.column_stack([np.full(n, 0.3), np.full(n, -0.4)])
    res = results.ClosedLoopResult(t, r, h, h, h, np.ones((n, 2)), np.ones((n, 2)), np.full(n, 1e-3),
                                       np.ones(n, bool), np.array(["ok"] * n), wall_time=0.5)
    perf = results.performance(res)
    rmse = np.sqrt((0.09 + 0.16) / 2)
    assert perf["rmse"] == pytest.approx(rmse)
    assert perf["nrmse"] == pytest.approx(rmse / 6.0)  # Table V: 0.4403 / 6 = 0.0734
    assert perf["ise"] == pytest.approx(n * (0.09 + 0.16) * 0.2)
    assert perf["rtf"] == pytest.approx(n * 0.2 / 0.5)
    assert perf["solve_time_median_ms"] == pytest.approx(1.0)
    assert (perf["solver_failures"], perf["steps"]) == (0, 100)



def test_results_are_saved_atomically_and_load_without_pickles(tmp_path, fitted):
    res = simulator.run(controllers.make_controller("dpid"), references.sinusoid, SHORT, seed=2, scenario="sine")
    path = tmp_path / "run.npz"
    results.save(res, path)
    assert sorted(os.listdir(tmp_path)) == ["run.npz"]
    back = results.load(path)
    np.testing.assert_array_equal(back.h, res.h)
    np.testing.assert_array_equal(back.status, res.status)
    assert (back.controller, back.scenario, back.seed) == ("dpid", "sine", 2)
    assert results.performance(back) == results.performance(res)
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not a quadtank"):
        results.load(tmp_path / "other.npz")


def test_steady_offset_averages_each_segments_window():
    t = 0.2 * np.arange(1500)  # 300 s: two segments of 150 s
    r = np.where(t[:, None] < 150.0, 10.0, 12.0) * np.ones((1, 2))
    h = np.zeros((t.size, 4))
    h[:, :2] = r + np.where(t[:, None] % 150.0 >= 145.0, 1.0, 0.02)  # settled at 0.02 cm, then 1 cm in the last 5 s
    res = results.ClosedLoopResult(t, r, h, h, h, np.zeros((t.size, 2)), np.zeros((t.size, 2)), np.zeros(t.size),
                                   np.ones(t.size, bool), np.array(["ok"] * t.size), 1.0)
    assert results.steady_offset(res, 150.0, 50.0, before=5.0)["offset"] == pytest.approx(0.02)
    whole = results.steady_offset(res, 150.0, 50.0)
    assert whole["offset"] == pytest.approx((45 * 0.02 + 5 * 1.0) / 50) and whole["segments"] == 2
    for kwargs, field in (({"hold": 0.0}, "hold"), ({"hold": 150.0, "tail": 160.0}, "tail"),
                          ({"hold": 150.0, "before": -1.0}, "before"), ({"hold": 400.0}, "hold")):
        with pytest.raises(ValueError, match=field):
            results.steady_offset(res, **kwargs)


@pytest.mark.parametrize("change, problem", [
    (lambda r: r.h.__setitem__((3, 0), np.nan), "h holds NaN"),
    (lambda r: setattr(r, "dt", -1.0), "dt must be positive"),
    (lambda r: setattr(r, "t", r.t[::-1].copy()), "t must be finite, non-negative and strictly increasing"),
    (lambda r: setattr(r, "u", r.u[:-5]), "u has shape"),
    (lambda r: setattr(r, "success", r.success[:-1]), "success has shape"),
    (lambda r: setattr(r, "wall_time", float("nan")), "wall_time must be non-negative"),
])
def test_load_refuses_a_run_that_cannot_be(tmp_path, change, problem):
    res = simulator.run(controllers.make_controller("dpid"), references.sinusoid, simulator.LoopConfig(duration=4.0),
                        seed=0, scenario="sine")
    change(res)
    results.save(res, tmp_path / "bad.npz")
    with pytest.raises(ValueError, match=f"is a damaged quadtank closed-loop result: {problem}"):
        results.load(tmp_path / "bad.npz")


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    """A short DPID run, saved: its path and the archive's fields."""
    res = simulator.run(controllers.make_controller("dpid"), references.sinusoid, simulator.LoopConfig(duration=4.0),
                        seed=0, scenario="sine")
    path = tmp_path_factory.mktemp("run") / "run.npz"
    results.save(res, path)
    with np.load(path) as f:
        return path, {k: f[k] for k in f.files}


@pytest.mark.parametrize("change, problem", [
    (lambda r: setattr(r, "success", np.full(r.t.shape, 2)), "success must be a series of booleans"),
    (lambda r: setattr(r, "h", r.h - 88.0), "h must be levels in"),
    (lambda r: setattr(r, "dt", 7.0), "t is not spaced dt = 7 s"),
    (lambda r: setattr(r, "u_low", -1.0), "u_low and u_high must satisfy"),
    (lambda r: setattr(r, "u_high", 1e300), "u_low and u_high must satisfy"),
    (lambda r: setattr(r, "r", -r.r), "r must be levels in"),
    (lambda r: setattr(r, "seed", 2.7), "seed must be an integer"),
    (lambda r: setattr(r, "seed", -3), "seed must be a non-negative integer"),
    (lambda r: setattr(r, "h", r.h + 1j), "h must hold real numbers"),
    (lambda r: setattr(r, "controller", np.array([["dpid", "x"]])), "controller must be one value"),
    (lambda r: setattr(r, "u", r.u + 3.5), "u must stay within the run's bounds"),
    (lambda r: setattr(r, "h_est", r.h_est - 5.0), "h_est must be levels in"),
])
def test_load_checks_what_each_field_means(tmp_path, change, problem):
    """Each of these used to load and score: a run whose fields make no physical sense."""
    res = simulator.run(controllers.make_controller("dpid"), references.sinusoid, simulator.LoopConfig(duration=4.0),
                        seed=0, scenario="sine")
    change(res)
    results.save(res, tmp_path / "bad.npz")
    with pytest.raises(ValueError, match=f"^path: {tmp_path / 'bad.npz'} is (not a|a damaged) quadtank closed-loop "
                                         f"result: {problem}"):
        results.load(tmp_path / "bad.npz")


def test_load_reads_only_a_regular_file_and_refuses_a_changed_one(tmp_path, saved_run):
    path, fields = saved_run
    os.mkfifo(tmp_path / "fifo.npz")
    (tmp_path / "folder.npz").mkdir()
    (tmp_path / "link.npz").symlink_to("/dev/zero")
    for name, kind in (("fifo.npz", "a FIFO"), ("folder.npz", "a directory"), ("link.npz", "a character device")):
        with pytest.raises(ValueError, match=f"path: .*{name} is not a regular file \\({kind}\\)"):
            results.load(tmp_path / name)  # returns at once: nothing is read, a FIFO never blocks
    changed = dict(fields, h=fields["h"] * 0.5)  # physically possible, but not what was written
    np.savez(tmp_path / "changed.npz", **changed)
    with pytest.raises(ValueError, match="do not match its digest"):
        results.load(tmp_path / "changed.npz")
    np.save(tmp_path / "plain.npy", fields["h"])
    with pytest.raises(ValueError, match="not a quadtank closed-loop result: it is one array"):
        results.load(tmp_path / "plain.npy")
    (tmp_path / "text.npz").write_text("t,h\n0,1\n")
    with pytest.raises(ValueError, match="not a quadtank closed-loop result: it is not a NumPy archive") as info:
        results.load(tmp_path / "text.npz")
    assert "pickle" not in str(info.value)
    np.savez(tmp_path / "objects.npz", **dict(fields, h=np.array([{"h": 1}], dtype=object)))
    with pytest.raises(ValueError, match="never unpickled"):
        results.load(tmp_path / "objects.npz")
    np.savez(tmp_path / "extra.npz", **fields, more=np.zeros(2))
    with pytest.raises(ValueError, match="fields no run has: more"):
        results.load(tmp_path / "extra.npz")
    legacy = {k: v for k, v in fields.items() if k != "digest"} | {"format": np.array("quadtank-closed-loop-1")}
    np.savez(tmp_path / "v1.npz", **legacy)  # a run written before the digest: its fields are still checked
    np.testing.assert_array_equal(results.load(tmp_path / "v1.npz").h, fields["h"])
    np.savez(tmp_path / "v1bad.npz", **dict(legacy, h=-fields["h"] - 1.0))
    with pytest.raises(ValueError, match="h must be levels"):
        results.load(tmp_path / "v1bad.npz")
    np.testing.assert_array_equal(results.load(path).h, fields["h"])


_MUTATIONS = ("same", "scale", "negate", "nan", "complex", "int", "bool", "text", "flatten", "stack", "drop", "huge")


def _mutated(value: np.ndarray, how: str, where: int):
    """``value`` changed as ``how`` says (at element ``where`` for a single-element change); None drops the field."""
    if how == "same":
        return value
    if how == "drop":
        return None
    if how == "text":
        return np.array(str(value.tolist())[:40])
    if value.dtype.kind not in "fiub":
        return np.array(value.tolist() + ["x"]) if value.ndim else np.array(str(value) + "x")
    flat = value.astype(float).ravel()
    changes = {"scale": lambda: flat * 1.5 + 0.25, "negate": lambda: -flat - 1.0, "huge": lambda: flat + 1e300,
               "nan": lambda: np.where(np.arange(flat.size) == where % max(flat.size, 1), np.nan, flat),
               "complex": lambda: flat + 0.5j, "int": lambda: np.round(flat).astype(np.int64) + 1,
               "bool": lambda: flat > np.median(flat) if flat.size else flat.astype(bool),
               "flatten": lambda: flat, "stack": lambda: np.stack([flat, flat])}
    out = changes[how]()
    return out.reshape(value.shape) if how not in ("flatten", "stack") and value.ndim else out


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(field=st.sampled_from(["t", "r", "h", "y", "h_est", "u", "v", "solve_time", "success", "status", "wall_time",
                              "controller", "seed", "dt", "u_low", "u_high", "du_max", "format", "digest"]),
       how=st.sampled_from(_MUTATIONS), where=st.integers(0, 10_000), flip=st.one_of(st.none(), st.integers(0, 10**6)))
def test_a_mutated_archive_is_refused_or_read_as_written(tmp_path, saved_run, field, how, where, flip):
    """Property: whatever is changed in a saved run, load refuses it or returns exactly the run that was written."""
    path, fields = saved_run
    original = results.load(path)
    changed = dict(fields)
    value = _mutated(fields[field], how, where)
    if value is None:
        del changed[field]
    else:
        changed[field] = value
    target = tmp_path / f"m-{field}-{how}-{where}-{flip}.npz"
    np.savez(target, **changed)
    if flip is not None:  # and a damaged byte of the file itself
        data = bytearray(target.read_bytes())
        data[flip % len(data)] ^= 0x5A
        target.write_bytes(bytes(data))
    try:
        back = results.load(target)
    except ValueError as exc:
        assert str(exc).startswith(f"path: {target} ") and "\n" not in str(exc)
        return
    for f in dataclasses.fields(results.ClosedLoopResult):  # read back: then it is the run as written
        np.testing.assert_array_equal(getattr(back, f.name), getattr(original, f.name), err_msg=f.name)
