"""A simulated rig in a subprocess on this machine: to practise on from a notebook, a script or a test.

:class:`LocalRig` starts ``quadtank rig serve`` on 127.0.0.1 and a free
port, waits until it answers, and stops it on :meth:`~LocalRig.stop`, at
the end of a ``with`` block, and (on Linux) when the process that started
it dies. It also reads the rig as any OPC UA client would: its variables
with their units and ranges (:meth:`~LocalRig.describe`), a few values
(:meth:`~LocalRig.read`), and a trace over time (:meth:`~LocalRig.watch`).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pandas as pd

from quadtank.rig import aio
from quadtank.rig.nodes import LEVELS, NAMESPACE, PUMPS, STATUS
from quadtank.rig.server import RigSettings

__all__ = ["LocalRig", "READY_TIMEOUT"]

#: Longest wait for the rig to answer after it starts [s].
READY_TIMEOUT = 120.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class LocalRig:
    """``quadtank rig serve`` with ``settings`` (its host and port aside: 127.0.0.1 and a free port).

    Parameters
    ----------
    settings : RigSettings
        The rig: plant, seed, speed-up, watchdog, user, latency, faults.
    """

    def __init__(self, settings: RigSettings = RigSettings()):
        if not isinstance(settings, RigSettings):
            raise ValueError(f"settings must be a quadtank.rig.server.RigSettings, got {type(settings).__name__}")
        self.settings = dataclasses.replace(settings, host="127.0.0.1", port=_free_port())
        self._proc = None
        self._secret = None
        self._log = None

    @property
    def url(self) -> str:
        """The rig's endpoint."""
        return self.settings.url

    @property
    def running(self) -> bool:
        """The rig's process is running."""
        return self._proc is not None and self._proc.poll() is None

    def _argv(self) -> list:
        s = self.settings
        argv = [sys.executable, "-m", "quadtank", "rig", "serve", "--port", str(s.port), "--speed", repr(s.speed),
                "--seed", str(s.seed), "--watchdog", repr(s.watchdog), "--latency", repr(s.latency)]
        changed = _changed_fields(s.params)
        if changed:
            argv += ["--plant-params", changed]
        for f in s.faults:
            argv += ["--fault", f"h{f.tank}:{f.kind}:{f.start!r}:{f.end!r}"]
        if s.user is not None:
            fd, self._secret = tempfile.mkstemp(prefix="quadtank-rig-")
            with os.fdopen(fd, "w") as fh:
                fh.write(s.password + "\n")
            argv += ["--user", s.user, "--password-file", self._secret]
        return argv

    def start(self) -> LocalRig:
        """Start the rig and wait until it answers (at most :data:`READY_TIMEOUT` seconds).

        Returns
        -------
        LocalRig
            This rig, running.
        """
        if self._proc is not None:
            raise ValueError("the rig is already running")
        self._log = tempfile.TemporaryFile(mode="w+")  # its stderr: never a pipe nobody reads while it runs
        self._proc = subprocess.Popen(self._argv(), stdout=subprocess.PIPE, stderr=self._log, text=True,
                                      preexec_fn=_die_with_parent)
        deadline = time.monotonic() + READY_TIMEOUT
        line = ""
        while "ready" not in line and time.monotonic() < deadline and self._proc.poll() is None:
            line = self._proc.stdout.readline()
        if "ready" not in line:
            if self._proc.poll() is None:
                self._proc.kill()
            self._proc.communicate()
            self._log.seek(0)
            err = self._log.read().strip()
            self.stop()
            raise OSError(f"the simulated rig did not start: {err.splitlines()[-1] if err else 'no answer'}")
        return self

    def stop(self) -> None:
        """Stop the rig (SIGTERM, then SIGKILL after 10 s) and remove its password file."""
        proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
        elif proc is not None:
            proc.communicate()
        if self._secret is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._secret)
            self._secret = None
        if self._log is not None:
            self._log.close()
            self._log = None

    def __enter__(self) -> LocalRig:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _session(self, work):
        from asyncua import Client

        async def main():
            client = Client(self.url, timeout=5)
            client.session_timeout = 600_000  # [ms] what asyncua's server grants at most
            if self.settings.user is not None:
                client.set_user(self.settings.user)
                client.set_password(self.settings.password)
            async with client:
                idx = await client.get_namespace_index(NAMESPACE)
                return await work(client, lambda name: client.get_node(f"ns={idx};s=QuadTank.{name}"))

        return aio.run(main)

    def read(self, names=LEVELS + PUMPS + STATUS) -> dict:
        """The current values of the rig's variables ``names``.

        Parameters
        ----------
        names : sequence of str
            Variables of the ``QuadTank`` object.

        Returns
        -------
        dict
            Value by name.
        """
        async def work(client, node):
            return dict(zip(names, await client.read_values([node(n) for n in names])))

        return self._session(work)

    def write_pumps(self, v1: float, v2: float) -> None:
        """Set the pumps, as a controller would [V]; a refused write raises ``ValueError`` with its status.

        Parameters
        ----------
        v1, v2 : float
            The voltages [V].
        """
        from asyncua import ua

        async def work(client, node):
            return await client.write_values([node("v1"), node("v2")],
                                             [ua.Variant(float(v), ua.VariantType.Double) for v in (v1, v2)],
                                             raise_on_partial_error=False)

        bad = [s.name for s in self._session(work) if not s.is_good()]
        if bad:
            raise ValueError(f"the rig refused the write: {', '.join(bad)}")

    def describe(self) -> pd.DataFrame:
        """The rig's variables as an OPC UA client sees them: value, unit, range and access.

        Returns
        -------
        pandas.DataFrame
            One row per variable.
        """
        from asyncua import ua

        async def work(client, node):
            rows = []
            for name in LEVELS + PUMPS + STATUS + ("watchdog_trips",):
                var = node(name)
                props = {(await p.read_browse_name()).Name: await p.read_value() for p in await var.get_properties()}
                unit, span = props.get("EngineeringUnits"), props.get("EURange")
                access = await var.read_attribute(ua.AttributeIds.AccessLevel)
                writable = ua.ua_binary.test_bit(access.Value.Value, ua.AccessLevel.CurrentWrite)
                rows.append({"variable": name, "value": _shown(await var.read_value()),
                             "unit": unit.DisplayName.Text if unit else "",
                             "range": f"{span.Low:g} .. {span.High:g}" if span else "",
                             "access": "read and write" if writable else "read only"})
            return pd.DataFrame(rows)

        return self._session(work)

    def watch(self, seconds: float, every: float = 0.25) -> pd.DataFrame:
        """A trace of the rig: every ``every`` wall seconds for ``seconds``, its clock, levels, pumps and flags.

        Parameters
        ----------
        seconds : float
            How long to watch [s, wall time].
        every : float
            Period of the samples [s, wall time].

        Returns
        -------
        pandas.DataFrame
            One row per sample: ``wall`` [s] since the first, and the variables.
        """
        names = ("time",) + LEVELS + PUMPS + ("watchdog_tripped",)

        async def work(client, node):
            nodes, rows, start = [node(n) for n in names], [], time.monotonic()
            while time.monotonic() - start <= seconds + 1e-9:
                rows.append({"wall": time.monotonic() - start, **dict(zip(names, await client.read_values(nodes)))})
                await asyncio.sleep(every)
            return pd.DataFrame(rows)

        return self._session(work)


def _shown(value) -> str:
    """A variable's value as a table shows it: numbers to two decimals, flags as yes or no."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def _changed_fields(params) -> str:
    """The fields of ``params`` that differ from the minimum-phase plant, as ``--plant-params`` JSON ("" if none)."""
    import json

    from quadtank.plant import MINIMUM_PHASE

    base = dataclasses.asdict(MINIMUM_PHASE)
    changed = {k: v for k, v in dataclasses.asdict(params).items() if v != base[k]}
    return json.dumps(changed) if changed else ""
