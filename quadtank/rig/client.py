r"""The closed loop on a rig: read, estimate, control and write on the rig's clock (``quadtank control --rig``).

Before the run, :func:`resolve` checks the node map on the rig: every node
exists, is a variable of the right type, the pumps may be written by this
user, their raw range holds 0 to 6 V, and a rig that states its speed-up
runs at the one requested. Then the pumps are set to the loop's ``u0`` and,
at every sample :math:`k` of the rig's clock (:math:`t_k = t_0 + k\,\Delta t`
rig seconds, :math:`\Delta t / \text{speed}` wall seconds apart):

1. the four levels are read in one request;
2. a reading that is Bad or NaN is counted (``bad_readings``) and the
   sample holds the last input: it never reaches the estimator;
3. the estimator updates, the controller decides (a failed or out-of-range
   decision falls back as in :mod:`quadtank.loop.simulator`);
4. the pumps are written, unless the sample's deadline (the start of the
   next sample) has passed: then the last input holds, and the sample
   counts as a deadline miss. A sample whose slot has gone by before it
   could start is a miss too, and is skipped.

The run ends with the pumps at 0 V on every path: its end, an error,
SIGINT or SIGTERM (:class:`RigStopped`), and a rig that stops answering
within :attr:`RigConfig.timeout` (:class:`RigLost`, with the run so far).
A rig's own watchdog should stop them when this process dies.

The run is a :class:`quadtank.loop.results.ClosedLoopResult`, so
:func:`~quadtank.loop.results.performance`, the plots and ``save`` work
unchanged. On a rig the true levels are not known: ``h`` and ``y`` both
hold the readings.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from quadtank import estimation, plant
from quadtank.core import scales
from quadtank.core.roles import Controller
from quadtank.core.validate import positive
from quadtank.data import references
from quadtank.loop.results import ClosedLoopResult
from quadtank.loop.simulator import MAX_PREVIEW, LoopConfig, checked_decision
from quadtank.rig import aio
from quadtank.rig.nodes import LEVELS, PUMPS, SIMULATED, NodeMap

__all__ = ["RigConfig", "RigRun", "RigLost", "RigStopped", "run", "resolve", "compare", "NUMERIC_TYPES"]

#: OPC UA's numeric built-in data types (ns=0 identifiers) and their ranges; None: a floating type.
NUMERIC_TYPES = {2: (-128, 127), 3: (0, 255), 4: (-32768, 32767), 5: (0, 65535), 6: (-2**31, 2**31 - 1),
                 7: (0, 2**32 - 1), 8: (-2**63, 2**63 - 1), 9: (0, 2**64 - 1), 10: None, 11: None}
_BOOLEAN = 1
_VARIANTS = {2: "SByte", 3: "Byte", 4: "Int16", 5: "UInt16", 6: "Int32", 7: "UInt32", 8: "Int64", 9: "UInt64",
             10: "Float", 11: "Double"}


@dataclass(frozen=True)
class RigConfig:
    """Where the rig is, how to log in, how its nodes are mapped and how fast its clock runs."""

    url: str  # the rig's endpoint, opc.tcp://HOST:PORT
    node_map: NodeMap = SIMULATED  # its nodes and scalings
    speed: float = 1.0  # rig seconds per wall second [-]: 1 on real hardware
    user: str | None = None  # log in as this user; None: anonymous
    password: str | None = field(default=None, repr=False)  # that user's password
    timeout: float = 2.0  # longest wait for one answer before the rig counts as lost [s]
    estimator_params: plant.QuadTankParams = plant.MINIMUM_PHASE  # the estimator's model of the plant

    def __post_init__(self):
        if not isinstance(self.url, str) or not self.url.startswith("opc.tcp://") or len(self.url) <= 10:
            raise ValueError(f"--rig must be an OPC UA endpoint opc.tcp://HOST:PORT, got {self.url!r}")
        if not isinstance(self.node_map, NodeMap):
            raise ValueError(f"node_map must be a quadtank.rig.nodes.NodeMap, got {type(self.node_map).__name__}")
        positive(self.speed, "--speed")
        if self.speed > 1000:
            raise ValueError(f"--speed must be at most 1000, got {self.speed!r}")
        positive(self.timeout, "timeout")
        if (self.user is None) != (self.password is None):
            raise ValueError("--user and --password-file go together")
        if not isinstance(self.estimator_params, plant.QuadTankParams):
            raise ValueError("estimator_params must be a quadtank.plant.QuadTankParams")


@dataclass(frozen=True)
class RigRun:
    """A run on a rig: the closed-loop result and its real-time record."""

    result: ClosedLoopResult  # the run, as a simulated one is logged
    deadline_misses: int  # samples whose input was not written in time (held), skipped ones included [-]
    skipped: int  # samples whose slot passed before they could start [-]
    bad_readings: int  # samples with a Bad or NaN level: held, never estimated [-]
    latency: np.ndarray  # read-to-written time of every sample that ran [s]

    def summary(self) -> dict:
        """The real-time figures: samples, misses, their share, bad readings, latency percentiles [ms].

        Returns
        -------
        dict
            ``steps``, ``deadline_misses``, ``deadline_miss_fraction``,
            ``skipped``, ``bad_readings``, ``latency_p50_ms``,
            ``latency_p99_ms``, ``latency_max_ms``.
        """
        lat = self.latency * 1e3
        some = lat.size > 0
        return {"steps": self.result.steps, "deadline_misses": self.deadline_misses,
                "deadline_miss_fraction": self.deadline_misses / max(self.result.steps, 1),
                "skipped": self.skipped, "bad_readings": self.bad_readings,
                "latency_p50_ms": float(np.percentile(lat, 50)) if some else float("nan"),
                "latency_p99_ms": float(np.percentile(lat, 99)) if some else float("nan"),
                "latency_max_ms": float(lat.max()) if some else float("nan")}


def compare(on_rig: RigRun, simulated: ClosedLoopResult) -> dict:
    """A rig run beside the simulated run of the same scenario and seed: both RMSEs, their ratio, the deadlines.

    Parameters
    ----------
    on_rig : RigRun
        The run on the rig (:func:`run`).
    simulated : ClosedLoopResult
        The simulated run (:func:`quadtank.loop.simulator.run`).

    Returns
    -------
    dict
        ``rmse_rig`` and ``rmse_sim`` [cm] (pooled over h1 and h2;
        the rig's against its readings), ``ratio`` [-], ``steps``, and
        :meth:`RigRun.summary`.
    """
    from quadtank.loop.results import performance

    if not isinstance(on_rig, RigRun) or not isinstance(simulated, ClosedLoopResult):
        raise ValueError("compare takes a RigRun and a ClosedLoopResult")
    if on_rig.result.steps != simulated.steps or on_rig.result.dt != simulated.dt:
        raise ValueError(f"the runs differ in length: {on_rig.result.steps} and {simulated.steps} samples")
    rig, sim = performance(on_rig.result)["rmse"], performance(simulated)["rmse"]
    return {"rmse_rig": rig, "rmse_sim": sim, "ratio": rig / sim if sim > 0 else float("nan"), **on_rig.summary()}


class RigLost(OSError):
    """The rig stopped answering: ``run`` holds the run so far (None before its first sample).

    Parameters
    ----------
    message : str
        What happened, in one line.
    run : RigRun or None
        The run so far.
    """

    def __init__(self, message: str, run: RigRun | None):
        super().__init__(message)
        self.run = run


class RigStopped(Exception):
    """SIGINT or SIGTERM ended the run after the pumps were set to 0 V; ``run`` holds the run so far.

    Parameters
    ----------
    signum : int
        The signal.
    run : RigRun or None
        The run so far (None before its first sample).
    """

    def __init__(self, signum: int, run: RigRun | None):
        super().__init__(f"stopped by signal {signum}: pumps at 0 V")
        self.signum = signum
        self.run = run


@dataclass(frozen=True)
class _Nodes:
    """The map resolved on the rig: its nodes, and the variant each pump is written as."""

    levels: tuple  # four asyncua Nodes
    pumps: tuple  # two asyncua Nodes
    pump_types: tuple  # two OPC UA data type ids (NUMERIC_TYPES)
    pump_variants: tuple  # the asyncua VariantType each pump is written as
    time: object  # the clock's Node, or None


async def _node_id(client, text: str, name: str):
    from asyncua import ua

    where = f"rig map: {name} = {text!r}"
    if text.startswith("nsu="):
        uri, _, rest = text[4:].partition(";")
        names = await client.get_namespace_array()
        if uri not in names:
            raise ValueError(f"{where}: the rig has no namespace {uri!r}")
        text = f"ns={names.index(uri)};{rest}"
    try:
        return ua.NodeId.from_string(text)
    except Exception:  # asyncua raises several kinds for a malformed id
        raise ValueError(f"{where}: not an OPC UA node id") from None


def _check_node(name: str, text: str, cls, typ, access) -> int:
    """Refuse a node that is missing, no variable, of the wrong type, or a pump this user cannot write."""
    from asyncua import ua

    where = f"rig map: {name} = {text!r}"
    if cls.StatusCode is not None and not cls.StatusCode.is_good():
        raise ValueError(f"{where}: no such node on the rig ({cls.StatusCode.name})")
    if cls.Value is None or cls.Value.Value != ua.NodeClass.Variable:
        raise ValueError(f"{where}: not a variable")
    dtype = typ.Value.Value if typ.Value is not None else None
    ident = dtype.Identifier if isinstance(dtype, ua.NodeId) and dtype.NamespaceIndex == 0 else None
    flag = name in ("watchdog_tripped", "overflow")
    if flag and ident != _BOOLEAN:
        raise ValueError(f"{where}: has data type {dtype}, a flag must be Boolean")
    if not flag and ident not in NUMERIC_TYPES:
        raise ValueError(f"{where}: has data type {dtype}, {name} must be a number")
    if name in PUMPS:
        level = access.Value.Value if access.Value is not None else 0
        if not ua.ua_binary.test_bit(level, ua.AccessLevel.CurrentWrite):
            raise ValueError(f"{where}: this user may not write it (log in with --user and --password-file)")
    return ident


async def resolve(client, rig: RigConfig) -> _Nodes:
    """Check ``rig``'s node map on the connected rig (see the module's docstring); the nodes to read and write.

    Parameters
    ----------
    client : asyncua.Client
        A connected client.
    rig : RigConfig
        The rig's settings.

    Returns
    -------
    _Nodes
        The nodes, every one checked; a ``ValueError`` that names the entry otherwise.
    """
    from asyncua import ua

    texts = rig.node_map.nodes()
    nodes = {n: client.get_node(await _node_id(client, t, n)) for n, t in texts.items()}
    listed = list(nodes.values())
    attrs = [await client.read_attributes(listed, a) for a in
             (ua.AttributeIds.NodeClass, ua.AttributeIds.DataType, ua.AttributeIds.UserAccessLevel)]
    types = {n: _check_node(n, texts[n], *row) for n, *row in zip(nodes, *attrs)}
    for i, name in enumerate(PUMPS):
        limits = NUMERIC_TYPES[types[name]]
        raw = [rig.node_map.raw_pump(i, v) for v in (0.0, 6.0)]
        if limits is not None and not (limits[0] <= min(raw) and max(raw) <= limits[1]):
            raise ValueError(f"rig map: pumps.{name}: 0 to 6 V scale to {raw[0]:g} .. {raw[1]:g}, outside its "
                             f"data type's range {limits[0]} .. {limits[1]}")
    if "speed" in nodes:
        stated = float(await nodes["speed"].read_value())
        if not math.isclose(stated, rig.speed, rel_tol=1e-9):
            raise ValueError(f"--speed: the rig runs at {stated:g} rig seconds per wall second, not {rig.speed:g}")
    pumps = tuple(types[n] for n in PUMPS)
    return _Nodes(tuple(nodes[n] for n in LEVELS), tuple(nodes[n] for n in PUMPS), pumps,
                  tuple(getattr(ua.VariantType, _VARIANTS[t]) for t in pumps), nodes.get("time"))


class _Log:
    """The run's series, filled sample by sample."""

    def __init__(self, n: int):
        self.y = np.empty((n, 4)); self.x = np.empty((n, 4))  # noqa: E702
        self.u = np.empty((n, 2)); self.v = np.empty((n, 2))  # noqa: E702
        self.solve = np.zeros(n); self.ok = np.ones(n, dtype=bool)  # noqa: E702
        self.status = [""] * n
        self.latency = []
        self.done = 0
        self.misses = self.skipped = self.bad = 0

    def record(self, k: int, y, x, u, ok: bool, status: str) -> None:
        """Sample ``k``: its reading, estimate and the input the pumps kept (``u``), and how it went."""
        self.y[k], self.x[k], self.u[k], self.v[k] = y, x, u, u
        self.ok[k], self.status[k] = ok, status
        self.done = k + 1

    def held(self, k: int, y, x, u, status: str) -> None:
        """Sample ``k`` held the last input ``u``: the reason is its status."""
        self.record(k, y, x, u, False, status)

    def run(self, grid, dt: float, wall: float, meta: dict) -> RigRun | None:
        """The samples so far as a :class:`RigRun` (None before the first)."""
        n = self.done
        if n == 0:
            return None
        result = ClosedLoopResult(dt * np.arange(n), grid[:n, :2].copy(), self.y[:n].copy(), self.y[:n].copy(),
                                  self.x[:n].copy(), self.u[:n].copy(), self.v[:n].copy(), self.solve[:n].copy(),
                                  self.ok[:n].copy(), np.array(self.status[:n]), wall, dt=dt, **meta)
        return RigRun(result, self.misses, self.skipped, self.bad, np.array(self.latency))


class _Lost(Exception):
    """The rig did not answer, refused a pump write, or closed the connection."""


@dataclass(frozen=True)
class _Request:
    """What one run on a rig needs besides the connection."""

    controller: Controller  # the controller
    grid: np.ndarray  # the reference, one row per sample, with the controller's preview [cm]
    config: LoopConfig  # period, duration, estimator, input range, u0
    rig: RigConfig  # the rig
    preview: int  # reference samples ahead the controller reads [-]
    du_max: float  # the controller's slew limit [V]


async def _io(awaitable, rig: RigConfig, what: str):
    """One request to the rig, bounded by its timeout; a failure is the rig lost."""
    from asyncua import ua

    try:
        return await asyncio.wait_for(awaitable, rig.timeout)
    except TimeoutError:
        raise _Lost(f"no answer to a {what} within {rig.timeout:g} s") from None
    except (OSError, ua.UaError) as exc:
        raise _Lost(f"{what} failed ({type(exc).__name__}: {str(exc) or 'connection closed'})") from None


async def _read(client, nodes: _Nodes, req: _Request):
    """The four levels [cm] (None when one is Bad or NaN) and the rig's clock [s] (None without one)."""
    listed = list(nodes.levels) + ([nodes.time] if nodes.time is not None else [])
    values = await _io(client.read_attributes(listed), req.rig, "read of the levels")
    y = np.empty(4)
    good = True
    for i, dv in enumerate(values[:4]):
        raw = dv.Value.Value if dv.Value is not None else None
        ok = (dv.StatusCode is None or dv.StatusCode.is_good()) and isinstance(raw, int | float) \
            and not isinstance(raw, bool) and math.isfinite(raw)
        good = good and ok
        y[i] = req.rig.node_map.level(i, raw) if ok else np.nan
    good = good and bool(np.all(np.isfinite(y)))
    clock = None
    if nodes.time is not None:
        dv = values[4]
        value = dv.Value.Value if dv.Value is not None else None
        if (dv.StatusCode is None or dv.StatusCode.is_good()) and isinstance(value, int | float) and math.isfinite(value):
            clock = float(value)
    return (y if good else None), clock


async def _write(client, nodes: _Nodes, req: _Request, u, first: bool = False) -> None:
    """Set the pumps to ``u`` [V]; a refused write ends the run (the ``first``, before it starts: a ValueError)."""
    from asyncua import ua

    values = []
    for i, (volts, dtype, variant) in enumerate(zip(u, nodes.pump_types, nodes.pump_variants)):
        raw = req.rig.node_map.raw_pump(i, float(volts))
        values.append(ua.Variant(float(raw) if NUMERIC_TYPES[dtype] is None else int(round(raw)), variant))
    results = await _io(client.write_values(list(nodes.pumps), values, raise_on_partial_error=False), req.rig,
                        "write of the pumps")
    for name, status in zip(PUMPS, results):
        if status.is_good():
            continue
        if first:
            hint = ("this user may not write it (log in with --user and --password-file)"
                    if status.name == "BadUserAccessDenied" else "check the map's scaling and the node's range")
            raise ValueError(f"rig map: pumps.{name}: the rig refused the first write ({status.name}): {hint}")
        raise _Lost(f"the rig refused the write of {name} ({status.name})")


class _Clock:
    """The rig's sample clock in wall time: sample k starts when the rig's clock reaches t0 + k dt."""

    def __init__(self, dt: float, speed: float, clock: float | None):
        self.dt, self.speed = dt, speed
        self.t0 = clock
        self.w0 = time.monotonic()  # wall time of sample 0

    def start(self, k: int) -> float:
        """Wall time sample ``k`` starts [s]."""
        return self.w0 + k * self.dt / self.speed

    def saw(self, k: int, clock: float | None, when: float) -> None:
        """The rig's clock read ``clock`` at wall time ``when``: follow its drift, slowly (its reading is quantised)."""
        if clock is None or self.t0 is None:
            return
        implied = when - (clock - self.t0) / self.speed
        self.w0 += 0.02 * (implied - self.w0)


async def _pause(stop: asyncio.Event, until: float) -> None:
    delay = until - time.monotonic()
    if delay > 0:
        try:
            await asyncio.wait_for(stop.wait(), delay)
        except TimeoutError:
            pass


async def _start(client, nodes: _Nodes, req: _Request, stop: asyncio.Event):
    """Set the pumps to ``u0`` and take the first good reading: the estimator's start."""
    await _write(client, nodes, req, req.config.u0, first=True)
    give_up = time.monotonic() + req.rig.timeout
    while not stop.is_set():
        y, clock = await _read(client, nodes, req)
        if y is not None:
            return y, clock
        if time.monotonic() > give_up:
            raise _Lost(f"no good reading of the levels within {req.rig.timeout:g} s")
        await _pause(stop, time.monotonic() + req.config.dt / req.rig.speed)
    return None, None


async def _loop(client, nodes: _Nodes, req: _Request, log: _Log, stop: asyncio.Event, bar) -> None:
    """Every sample of the run on the rig's clock (see the module's docstring)."""
    config = req.config
    u_prev = np.array(config.u0, dtype=float)
    y, clock = await _start(client, nodes, req, stop)
    if y is None:
        return
    estimator = estimation.make_estimator(config.estimator, y, config.dt, req.rig.estimator_params)
    x = estimator.x.copy()
    req.controller.reset(y, u_prev)
    timer = _Clock(config.dt, req.rig.speed, clock)
    for k in range(config.n_steps):
        if stop.is_set():
            break
        if k % 250 == 0:
            bar.update(k - bar.n)
        end = timer.start(k + 1)
        if time.monotonic() >= end:  # its slot has gone by: it never starts
            log.misses += 1
            log.skipped += 1
            log.held(k, y, x, u_prev, "deadline missed: sample skipped, input held")
            continue
        await _pause(stop, timer.start(k))
        began = time.monotonic()
        reading, clock = await _read(client, nodes, req)
        timer.saw(k, clock, (began + time.monotonic()) / 2)
        if reading is None:
            log.bad += 1
            log.held(k, y, x, u_prev, "bad reading: input held, not estimated")
            continue
        y = reading
        x = estimator.step(y, u_prev) if k else x
        d = checked_decision(req.controller, x, u_prev, req.grid[k: k + 1 + req.preview], config, req.du_max)
        u = np.asarray(d.u, dtype=float)
        log.solve[k] = d.solve_time
        if time.monotonic() >= end:  # decided too late: the last input holds
            log.misses += 1
            log.latency.append(time.monotonic() - began)
            log.held(k, y, x, u_prev, "deadline missed: input held")
            continue
        await _write(client, nodes, req, u)
        log.latency.append(time.monotonic() - began)
        log.misses += time.monotonic() >= end  # written, but after the next sample's start
        log.record(k, y, x, u, d.success, d.status)
        u_prev = u
    bar.update(log.done - bar.n)


async def _stop_pumps(client, nodes: _Nodes, req: _Request) -> None:
    """0 V to both pumps, as the last thing the run does; a rig that cannot be reached is left to its watchdog."""
    try:
        await _write(client, nodes, req, (0.0, 0.0))
    except _Lost:
        pass


async def _drive(req: _Request, log: _Log, stop: asyncio.Event, bar) -> None:
    """Connect, check the map, run every sample, and set the pumps to 0 V on the way out."""
    import logging

    from asyncua import Client

    for name in ("asyncua", "asyncua.client", "asyncua.client.ua_client", "asyncua.uaprotocol"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    client = Client(req.rig.url, timeout=req.rig.timeout)
    client.session_timeout = max(10_000, int(req.rig.timeout * 5_000))  # [ms]
    if req.rig.user is not None:
        client.set_user(req.rig.user)
        client.set_password(req.rig.password)
    await _io(client.connect(), req.rig, f"connection to {req.rig.url}")
    nodes = None
    try:
        nodes = await resolve(client, req.rig)
        await _loop(client, nodes, req, log, stop, bar)
    finally:
        if nodes is not None:
            await _stop_pumps(client, nodes, req)
        try:
            await asyncio.wait_for(client.disconnect(), 1.0)
        except Exception:  # the rig is gone or the connection broken: nothing left to close cleanly
            pass


def _checked(controller, reference, config: LoopConfig, rig: RigConfig) -> tuple:
    """Every argument of :func:`run` checked before connecting; the reference grid and the preview."""
    if not isinstance(controller, Controller):
        raise ValueError(f"controller must have the members of quadtank.core.roles.Controller, "
                         f"got {type(controller).__name__}")
    if not isinstance(config, LoopConfig):
        raise ValueError(f"config must be a quadtank.loop.simulator.LoopConfig, got {type(config).__name__}")
    if not isinstance(rig, RigConfig):
        raise ValueError(f"rig must be a quadtank.rig.client.RigConfig, got {type(rig).__name__}")
    if not np.isclose(controller.dt, config.dt):
        raise ValueError(f"controller.dt ({controller.dt}) must equal config.dt ({config.dt})")
    preview = controller.preview
    if isinstance(preview, bool) or not isinstance(preview, int | np.integer) or not 0 <= preview <= MAX_PREVIEW:
        raise ValueError(f"controller.preview must be a whole number of samples from 0 to {MAX_PREVIEW}, "
                         f"got {preview!r}")
    grid = references.evaluate(reference, config.dt * np.arange(config.n_steps + int(preview) + 1))
    return grid, int(preview)


def run(controller, reference, config: LoopConfig, rig: RigConfig, seed: int = 0, scenario: str = "",
        progress: bool | None = None) -> RigRun:
    """Run ``controller`` on the rig at ``rig.url`` for ``config.duration`` rig seconds.

    Parameters
    ----------
    controller : Controller
        Anything with the members of :class:`quadtank.core.roles.Controller`.
    reference : callable
        ``r(t) -> (len(t), 2)`` set-points [cm].
    config : LoopConfig
        Duration, period, estimator, input range and the pumps' start ``u0``
        (its noise fields are the rig's business and unused).
    rig : RigConfig
        The rig, its node map, speed-up and login.
    seed : int
        Recorded with the run: the seed the rig was started with, if it is
        the simulated one.
    scenario : str
        Name recorded with the result.
    progress : bool, optional
        Progress bar; on by default unless ``TQDM_DISABLE`` or fast mode is set.

    Returns
    -------
    RigRun
        The run and its deadline record. :class:`RigLost` or
        :class:`RigStopped`, both holding the run so far, when it ends early.
    """
    grid, preview = _checked(controller, reference, config, rig)
    du_max = float(getattr(controller, "du_max", float("inf")))
    req = _Request(controller, grid, config, rig, preview, du_max)
    log = _Log(config.n_steps)
    meta = {"controller": controller.name, "scenario": scenario, "seed": int(seed), "u_low": config.u_low,
            "u_high": config.u_high, "du_max": du_max, "estimator": config.estimator,
            "plant": json.dumps({"rig": rig.url, "speed": rig.speed}, sort_keys=True),
            "formulation": str(getattr(controller, "formulation", ""))}
    show = not scales.progress_disabled() if progress is None else progress
    bar = tqdm(total=config.n_steps, desc=f"{controller.name} on the rig", unit="step", disable=not show,
               mininterval=1.0)
    stop = aio.Stop()

    async def main():
        await _drive(req, log, stop.bind(), bar)

    start = time.perf_counter()
    try:
        aio.run(main, stop)
    except _Lost as exc:
        raise RigLost(f"lost the rig at {rig.url}: {exc}", log.run(grid, config.dt, time.perf_counter() - start,
                                                                    meta)) from None
    finally:
        bar.close()
    done = log.run(grid, config.dt, time.perf_counter() - start, meta)
    if stop.received:
        raise RigStopped(stop.received[0], done)
    return done
