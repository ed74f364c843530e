"""The rig over OPC UA (quadtank.rig): node maps, the simulated rig, and the closed loop on it.

Every test with a rig starts ``quadtank rig serve`` in a subprocess on
127.0.0.1, bounds each wait, and kills what it started on every path.
"""

import asyncio
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest

from quadtank.cli import main
from quadtank.loop import results
from quadtank.rig import nodes, server
from quadtank.rig.client import RigConfig

PYTHON = [sys.executable, "-m", "quadtank"]
#: Longest wait for a rig to say it is ready [s] (imports and the OPC UA address space, on a busy machine).
READY = 90.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def rig(*options, speed=10.0):
    """``quadtank rig serve`` on a free port: yields (process, url); killed on the way out."""
    port = _free_port()
    log = tempfile.TemporaryFile(mode="w+")  # the rig's stderr: never a pipe nobody reads while it runs
    proc = subprocess.Popen(PYTHON + ["rig", "serve", "--port", str(port), "--speed", str(speed), *options],
                            stdout=subprocess.PIPE, stderr=log, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + READY
        line = ""
        while time.monotonic() < deadline and "ready" not in line:
            if proc.poll() is not None:
                log.seek(0)
                pytest.fail(f"the rig ended before it was ready: {log.read()[-400:]}")
            line = proc.stdout.readline()
        assert "ready" in line, "the rig did not become ready"
        yield proc, f"opc.tcp://127.0.0.1:{port}"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
        log.close()


def _control(url, *options, speed=10.0, controller="dpid", duration=60.0):
    return PYTHON + ["control", "--controller", controller, "--scenario", "steps", "--duration", str(duration),
                     "--rig", url, "--speed", str(speed), "--json", *options]


def _run(cmd, timeout=180.0):
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    return done.returncode, (json.loads(done.stdout) if done.returncode == 0 else None), done.stderr


def _session(url, work, user=None, password=None):
    """``work(client, node)`` in a session of the test's own on the simulated rig (``node(name)`` its variable)."""
    from asyncua import Client

    async def main():
        client = Client(url, timeout=5)
        if user:
            client.set_user(user)
            client.set_password(password)
        async with client:
            idx = await client.get_namespace_index(nodes.NAMESPACE)
            return await work(client, lambda name: client.get_node(f"ns={idx};s=QuadTank.{name}"))

    return asyncio.run(main())


def _peek(url, names, user=None, password=None):
    """The simulated rig's variables ``names``, read by a client of its own."""
    async def read(client, node):
        return await client.read_values([node(n) for n in names])

    return _session(url, read, user, password)


def _driven(url, client, timeout=90.0):
    """Wait until ``client`` (a process) has taken the pumps over from the rig's start (3 V), then a second more."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and client.poll() is None:
        if _peek(url, ["v1"])[0] != 3.0:
            time.sleep(1.0)
            return
        time.sleep(0.25)
    pytest.fail("the client never drove the pumps")


def _write(url, name, value, user=None, password=None):
    """Write ``value`` (a Double) to the rig's ``name``; the status of the write."""
    from asyncua import ua

    async def write(client, node):
        (status,) = await client.write_values([node(name)], [ua.Variant(value, ua.VariantType.Double)],
                                              raise_on_partial_error=False)
        return status.name

    return _session(url, write, user, password)


# ---------------------------------------------------------------- node maps, settings, options (no rig)

def test_a_map_file_is_read_and_checked_entry_by_entry(tmp_path):
    good = tmp_path / "map.toml"
    good.write_text('[levels]\n' + "".join(f'h{i} = {{ node = "ns=3;s=AI{i}", gain = 0.0025, offset = -2 }}\n'
                                           for i in range(1, 5))
                    + '[pumps]\nv1 = { node = "ns=3;i=7", gain = 4608 }\nv2 = "ns=3;s=AO1"\n'
                    + '[status]\ntime = "ns=3;s=Clock"\n')
    m = nodes.load_map(good)
    assert m.level(0, 4000) == pytest.approx(8.0) and m.raw_pump(0, 6.0) == pytest.approx(27648.0)
    assert m.raw_pump(1, 2.5) == 2.5 and m.nodes()["time"] == "ns=3;s=Clock"
    for text, named in (('[levels]\nh1 = "ns=2;s=a"\n[pumps]\nv1 = "ns=2;s=b"\nv2 = "ns=2;s=c"\n', "levels.h2"),
                        ('[pumps]\nv1 = "ns=2;s=b"\nv2 = "ns=2;s=c"\n', "[levels]"),
                        (good.read_text().replace("gain = 4608", "gain = 0"), "gain"),
                        (good.read_text().replace('"ns=3;i=7"', '"QuadTank.v1"'), "pumps.v1"),
                        (good.read_text().replace("time =", "clock ="), "'clock'"),
                        (good.read_text() + "[extra]\n", "'extra'"),
                        ("levels = [", "not TOML")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ValueError, match="--rig-map") as err:
            nodes.load_map(bad)
        assert named in str(err.value)
    with pytest.raises(ValueError, match="not a regular file"):
        nodes.load_map(tmp_path)


def test_the_simulated_rigs_map_names_its_own_nodes():
    assert all(n.startswith(f"nsu={nodes.NAMESPACE};s=QuadTank.") for n in nodes.SIMULATED.nodes().values())
    assert set(nodes.SIMULATED.nodes()) == set(nodes.LEVELS + nodes.PUMPS + nodes.STATUS)


def test_rig_settings_are_checked_before_a_server_starts():
    with pytest.raises(ValueError, match="--host: 0.0.0.0 is not a loopback"):
        server.RigSettings(host="0.0.0.0")
    assert server.RigSettings(host="0.0.0.0", user="lab", password="pw").url == "opc.tcp://0.0.0.0:4840"
    assert server.RigSettings(host="::1").url == "opc.tcp://[::1]:4840"
    for field, value, named in (("speed", 0.0, "--speed"), ("speed", 5000.0, "--speed"), ("port", 0, "--port"),
                                ("watchdog", -1.0, "--watchdog"), ("latency", float("nan"), "--latency"),
                                ("user", "lab", "--user and --password-file")):
        with pytest.raises(ValueError, match=named):
            server.RigSettings(**{field: value})
    assert server.parse_fault("h3:nan:20:22") == server.Fault(3, "nan", 20.0, 22.0)
    for text in ("h5:nan:1:2", "h1:zero:1:2", "h1:nan:3:2", "h1:nan:x:2", "nan:1:2"):
        with pytest.raises(ValueError, match="--fault"):
            server.parse_fault(text)
    assert all(abs(0.2 / server.tick(s) - round(0.2 / server.tick(s))) < 1e-9 for s in (1, 8, 20, 80, 1000))
    assert server.tick(1) == 0.02 and server.tick(20) == 0.05 and server.tick(1000) == 0.2


def test_rig_options_are_refused_in_one_line_before_any_work(capsys, tmp_path):
    for argv, named in ((["--speed", "20"], "--speed: an option of a run on a rig"),
                        (["--rig", "http://x"], "--rig must be an OPC UA endpoint"),
                        (["--rig", "opc.tcp://127.0.0.1:1", "--plant-params", '{"a1": 0.07}'], "--plant-params"),
                        (["--rig", "opc.tcp://127.0.0.1:1", "--user", "lab"], "--user and --password-file"),
                        (["--rig", "opc.tcp://127.0.0.1:1", "--rig-map", str(tmp_path / "none.toml")], "--rig-map"),
                        (["--rig", "opc.tcp://127.0.0.1:1", "--speed", "0"], "--speed")):
        assert main(["control", "--controller", "dpid", "--scenario", "steps", *argv]) == 2
        err = capsys.readouterr().err
        assert named in err and err.count("\n") == 1, err
    assert main(["rig", "serve", "--host", "192.0.2.1"]) == 2
    assert "not a loopback address" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--speed"):
        RigConfig("opc.tcp://127.0.0.1:4840", speed=-1.0)


def test_an_unreachable_rig_ends_the_run_in_one_line(capsys):
    start = time.monotonic()
    code = main(["control", "--controller", "dpid", "--scenario", "steps", "--duration", "10",
                 "--rig", f"opc.tcp://127.0.0.1:{_free_port()}"])
    err = capsys.readouterr().err
    assert code == 1 and err.startswith("error: lost the rig at opc.tcp://127.0.0.1:") and err.count("\n") == 1
    assert time.monotonic() - start < 30


# ---------------------------------------------------------------- the simulated rig and the loop on it

def test_a_rig_run_matches_the_simulated_run_of_the_same_seed(tmp_path):
    saved = tmp_path / "rig.npz"
    with rig("--seed", "3", speed=10.0) as (_, url):
        code, out, err = _run(_control(url, "--seed", "3", "--save", str(saved), duration=120.0))
    assert code == 0, err
    code, sim, err = _run(PYTHON + ["control", "--controller", "dpid", "--scenario", "steps", "--duration", "120",
                                    "--seed", "3", "--json"])
    assert code == 0, err
    assert out["steps"] == sim["steps"] == 600
    assert out["deadline_misses"] <= 0.01 * out["steps"] and out["bad_readings"] == 0
    assert abs(out["rmse"] - sim["rmse"]) <= 0.15 * sim["rmse"], (out["rmse"], sim["rmse"])
    assert out["latency_p50_ms"] <= out["latency_p99_ms"] <= out["latency_max_ms"] < 1e3
    run = results.load(saved)  # the same result type: saved, loaded and scored as a simulated run
    assert run.steps == 600 and results.performance(run)["rmse"] == pytest.approx(out["rmse"])
    assert json.loads(run.plant) == {"rig": url, "speed": 10.0}
    assert np.all((run.u >= 0) & (run.u <= 6)) and run.controller == "dpid"


def test_losing_the_rig_ends_the_run_within_seconds_and_saves_it(tmp_path):
    saved = tmp_path / "partial.npz"
    with rig(speed=10.0) as (proc, url):
        client = subprocess.Popen(_control(url, "--save", str(saved), duration=300.0), stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        try:
            _driven(url, client)
            assert client.poll() is None
            os.killpg(proc.pid, signal.SIGKILL)
            killed = time.monotonic()
            _, err = client.communicate(timeout=60)
            assert time.monotonic() - killed < 10
        finally:
            if client.poll() is None:
                client.kill()
                client.communicate()
    assert client.returncode == 1
    lines = err.strip().splitlines()
    assert lines[-1].startswith(f"error: lost the rig at {url}:") and "Traceback" not in err
    run = results.load(saved)
    assert 0 < run.steps < 1500 and np.all(np.isfinite(run.h))


def test_a_killed_client_leaves_the_pumps_to_the_watchdog():
    with rig("--watchdog", "0.5", speed=10.0) as (_, url):
        client = subprocess.Popen(_control(url, duration=300.0), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        try:
            _driven(url, client)
            assert _peek(url, ["watchdog_tripped"]) == [False]  # running: the watchdog is fed
            client.kill()  # no goodbye: only the watchdog can stop the pumps
            client.communicate(timeout=30)
            time.sleep(1.5)
            tripped, trips, v1, v2 = _peek(url, ["watchdog_tripped", "watchdog_trips", "v1", "v2"])
        finally:
            if client.poll() is None:
                client.kill()
                client.communicate()
    assert tripped is True and trips == 1 and v1 == v2 == 0.0


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_sets_the_pumps_to_zero_before_the_client_exits(tmp_path, sig):
    saved = tmp_path / "stopped.npz"
    with rig("--watchdog", "60", speed=10.0) as (_, url):
        client = subprocess.Popen(_control(url, "--save", str(saved), duration=300.0), stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        try:
            _driven(url, client)
            client.send_signal(sig)
            _, err = client.communicate(timeout=30)
        finally:
            if client.poll() is None:
                client.kill()
                client.communicate()
        v1, v2, tripped = _peek(url, ["v1", "v2", "watchdog_tripped"])
    assert client.returncode == (130 if sig == signal.SIGINT else 143), err
    assert v1 == v2 == 0.0 and tripped is False  # the client itself stopped them, long before the watchdog
    assert results.load(saved).steps > 0


def test_a_rig_slower_than_the_deadline_holds_the_input_and_counts_every_miss(tmp_path):
    saved = tmp_path / "late.npz"
    with rig("--latency", "60", speed=10.0) as (_, url):  # 20 ms samples, 60 ms answers
        code, out, err = _run(_control(url, "--save", str(saved), duration=20.0))
    assert code == 0, err
    run = results.load(saved)
    assert out["deadline_misses"] == out["steps"] == 100 and out["skipped"] > 0
    assert out["latency_p50_ms"] > 60
    assert np.all(run.v == np.array([3.0, 3.0])) and not np.any(run.success)  # u0 held all through
    assert all(s.startswith("deadline missed") for s in run.status)


def test_a_bad_or_nan_reading_is_counted_held_and_never_estimated(tmp_path):
    saved = tmp_path / "faults.npz"
    # rig time counts from the rig's start: the client's run begins a few wall seconds (x5) later
    with rig("--fault", "h1:nan:45:47", "--fault", "h3:bad:50:51", speed=5.0) as (_, url):
        code, out, err = _run(_control(url, "--save", str(saved), speed=5.0, duration=60.0))
    assert code == 0, err
    run = results.load(saved)
    bad = np.array([s.startswith("bad reading") for s in run.status])
    assert out["bad_readings"] == int(bad.sum())
    assert 10 <= out["bad_readings"] <= 20  # about 3 s of rig time at 0.2 s, give or take a sample at each edge
    assert np.all(np.isfinite(run.y)) and np.all(np.isfinite(run.h_est))  # no NaN reached the log or the estimator
    k = np.flatnonzero(bad)
    assert np.all(run.u[k] == run.u[k - 1]) and not np.any(run.success[k])  # the input held
    assert out["deadline_misses"] <= 0.01 * out["steps"]


def test_with_a_user_an_anonymous_client_may_read_but_not_write(tmp_path):
    secret = tmp_path / "password"
    secret.write_text("s3cret\n")
    with rig("--user", "lab", "--password-file", str(secret), speed=10.0) as (_, url):
        assert len(_peek(url, ["h1", "h2"])) == 2  # reading needs no login
        assert _write(url, "v1", 2.0) == "BadUserAccessDenied"
        assert _write(url, "v1", 2.0, user="lab", password="s3cret") == "Good"
        assert _write(url, "v1", 7.0, user="lab", password="s3cret") == "BadOutOfRange"
        assert _write(url, "h1", 7.0, user="lab", password="s3cret") == "BadUserAccessDenied"  # a level is read-only
        with pytest.raises(Exception, match="BadUserAccessDenied|Bad"):
            _peek(url, ["h1"], user="lab", password="wrong")
        code, _, err = _run(_control(url, duration=4.0))
        assert code == 2 and "this user may not write it" in err and err.count("\n") == 1, err
        code, out, err = _run(_control(url, "--user", "lab", "--password-file", str(secret), duration=4.0))
        assert code == 0 and out["steps"] == 20, err


def test_a_wrong_node_map_is_refused_before_the_run(tmp_path):
    base = {n: f"nsu={nodes.NAMESPACE};s=QuadTank.{n}" for n in nodes.LEVELS + nodes.PUMPS}

    def write(**changes):
        entries = {**base, **changes}
        text = "[levels]\n" + "".join(f'{n} = "{entries[n]}"\n' for n in nodes.LEVELS)
        text += "[pumps]\n" + "".join(f'{n} = "{entries[n]}"\n' for n in nodes.PUMPS)
        path = tmp_path / f"map{len(list(tmp_path.iterdir()))}.toml"
        path.write_text(text)
        return str(path)

    cases = ((write(h2=base["h2"].replace("h2", "h9")), "h2 = 'nsu=urn:quadtank:rig;s=QuadTank.h9': no such node"),
             (write(h4=base["h4"].replace("h4", "overflow")), "h4 = 'nsu=urn:quadtank:rig;s=QuadTank.overflow': has "
                                                              "data type"),
             (write(v1=base["h1"]), "v1 = 'nsu=urn:quadtank:rig;s=QuadTank.h1': this user may not write it"),
             (write(v2="nsu=urn:other;s=QuadTank.v2"), "the rig has no namespace 'urn:other'"),
             (write(h1=f"nsu={nodes.NAMESPACE};i=85"), "no such node"))
    with rig(speed=10.0) as (_, url):
        for path, named in cases:
            code, _, err = _run(_control(url, "--rig-map", path, duration=4.0))
            assert code == 2 and named in err and err.count("\n") == 1, (named, err)
        code, _, err = _run(_control(url, speed=20.0, duration=4.0))  # the rig states its speed-up: it must agree
        assert code == 2 and "--speed: the rig runs at 10" in err, err
        assert _peek(url, ["watchdog_trips"]) == [0]  # no run started: the pumps were never written


def test_the_rigs_own_loop_runs_inside_a_running_event_loop():
    """A Jupyter kernel runs an event loop: the rig's coroutines then run in a thread of their own."""
    from quadtank.rig import aio

    async def inside():
        return aio.run(lambda: asyncio.sleep(0, result=5))

    assert aio.run(lambda: asyncio.sleep(0, result=4)) == 4 and asyncio.run(inside()) == 5

    async def fails():
        raise ValueError("from the coroutine")

    async def inside_failing():
        return aio.run(fails)

    with pytest.raises(ValueError, match="from the coroutine"):
        asyncio.run(inside_failing())


def test_a_local_rig_describes_itself_and_a_notebook_can_drive_it():
    from quadtank import controllers
    from quadtank.controllers import pid
    from quadtank.data import references
    from quadtank.loop import simulator
    from quadtank.rig import client, local
    from quadtank.rig.server import RigSettings

    with local.LocalRig(RigSettings(speed=10.0, watchdog=0.5)) as r:
        assert r.running
        table = r.describe()
        assert list(table["variable"][:6]) == ["h1", "h2", "h3", "h4", "v1", "v2"]
        assert set(table["unit"][:4]) == {"cm"} and set(table["range"][4:6]) == {"0 .. 6"}
        assert list(table["access"][3:6]) == ["read only", "read and write", "read and write"]
        with pytest.raises(ValueError, match="BadOutOfRange"):
            r.write_pumps(7.0, 1.0)

        async def notebook():  # as in a Jupyter cell: an event loop is running
            dpid = controllers.make_controller("dpid", gains=pid.book_gains())
            return client.run(dpid, references.scenario("steps"), simulator.LoopConfig(duration=6.0),
                              client.RigConfig(r.url, speed=10.0))

        done = asyncio.run(notebook())
        assert done.result.steps == 30 and done.deadline_misses <= 1
        assert r.read(["v1", "v2"]) == {"v1": 0.0, "v2": 0.0}  # the run ended with the pumps stopped
        r.write_pumps(3.0, 3.0)
        trace = r.watch(1.5, 0.25)
    assert trace["v1"].iloc[0] == 3.0 and bool(trace["watchdog_tripped"].iloc[-1])
    assert trace["v1"].iloc[-1] == trace["v2"].iloc[-1] == 0.0
    assert not r.running


def test_compare_refuses_runs_of_another_length():
    from quadtank import controllers
    from quadtank.data import references
    from quadtank.loop import simulator
    from quadtank.rig import client

    short = simulator.run(controllers.make_controller("dpid"), references.scenario("steps"),
                          simulator.LoopConfig(duration=2.0), progress=False)
    longer = simulator.run(controllers.make_controller("dpid"), references.scenario("steps"),
                           simulator.LoopConfig(duration=4.0), progress=False)
    run = client.RigRun(short, 0, 0, 0, np.array([0.001] * short.steps))
    assert client.compare(run, short)["ratio"] == 1.0 and client.compare(run, short)["steps"] == 10
    with pytest.raises(ValueError, match="differ in length"):
        client.compare(run, longer)


#: A stand-in for a PLC: raw ADC counts as Int16 levels, Int16 pump outputs, no clock; it logs every pump write.
PLC = r"""
import asyncio, sys
from asyncua import Server, ua
from asyncua.common.callback import CallbackType

async def main(port, log):
    server = Server()
    await server.init()
    server.set_endpoint(f"opc.tcp://127.0.0.1:{port}")
    idx = await server.register_namespace("urn:test:plc")
    plc = await server.nodes.objects.add_object(ua.NodeId("PLC", idx), "PLC")
    for i, raw in enumerate((5760, 5880, 1520, 1360)):
        await plc.add_variable(ua.NodeId(f"PLC.AI{i}", idx), f"AI{i}", ua.Variant(raw, ua.VariantType.Int16))
    for i in range(2):
        out = await plc.add_variable(ua.NodeId(f"PLC.AO{i}", idx), f"AO{i}", ua.Variant(0, ua.VariantType.Int16))
        await out.set_writable()

    async def wrote(event, dispatcher):
        if not event.is_external:  # the server's own status
            return
        with open(log, "a") as fh:
            for item in event.request_params.NodesToWrite:
                fh.write(f"{item.NodeId.Identifier} {item.Value.Value.VariantType.name} {item.Value.Value.Value}\n")

    server.subscribe_server_callback(CallbackType.PostWrite, wrote)
    async with server:
        print("ready", flush=True)
        await asyncio.Event().wait()

asyncio.run(main(int(sys.argv[1]), sys.argv[2]))
"""


def test_a_plcs_raw_counts_and_output_words_go_through_the_maps_scalings(tmp_path):
    port, log = _free_port(), tmp_path / "writes.txt"
    proc = subprocess.Popen([sys.executable, "-c", PLC, str(port), str(log)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        assert "ready" in proc.stdout.readline()
        url = f"opc.tcp://127.0.0.1:{port}"
        levels = "".join(f'h{i + 1} = {{ node = "nsu=urn:test:plc;s=PLC.AI{i}", gain = 0.0025, offset = -2.0 }}\n'
                         for i in range(4))
        pumps = "".join(f'v{i + 1} = {{ node = "nsu=urn:test:plc;s=PLC.AO{i}", gain = GAIN }}\n' for i in range(2))
        plc_map, too_wide = tmp_path / "plc.toml", tmp_path / "wide.toml"
        plc_map.write_text(f"[levels]\n{levels}[pumps]\n{pumps.replace('GAIN', '4608.0')}")
        too_wide.write_text(f"[levels]\n{levels}[pumps]\n{pumps.replace('GAIN', '6000.0')}")
        code, _, err = _run(PYTHON + ["control", "--controller", "dpid", "--scenario", "steps", "--duration", "4",
                                      "--rig", url, "--rig-map", str(too_wide)])
        assert code == 2 and "0 to 6 V scale to 0 .. 36000, outside its data type's range -32768 .. 32767" in err
        assert not log.exists(), log.read_text()  # refused before any write
        saved = tmp_path / "plc.npz"
        code, out, err = _run(PYTHON + ["control", "--controller", "dpid", "--scenario", "steps", "--duration", "2",
                                        "--rig", url, "--rig-map", str(plc_map), "--save", str(saved), "--json"])
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
    assert code == 0 and out["steps"] == 10 and out["speed"] == 1.0, err
    run = results.load(saved)
    assert np.allclose(run.y, 0.0025 * np.array([5760, 5880, 1520, 1360]) - 2.0)  # counts to centimetres
    writes = [line.split() for line in log.read_text().splitlines()]
    assert {w[1] for w in writes} == {"Int16"} and all(0 <= int(w[2]) <= 27648 for w in writes)
    assert [int(w[2]) for w in writes[:2]] == [13824, 13824]  # u0 = 3 V, as the PLC's output word
    assert [int(w[2]) for w in writes[-2:]] == [0, 0]  # and 0 V at the end
    first = next(k for k in range(run.steps) if run.success[k])
    assert int(writes[2][2]) == round(4608.0 * run.u[first, 0])  # each written word is the input, scaled
