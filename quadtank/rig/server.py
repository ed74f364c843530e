r"""A simulated quadruple-tank rig: an OPC UA server whose plant runs in real time (``quadtank rig serve``).

The server holds one object, ``QuadTank``, in the namespace
:data:`quadtank.rig.nodes.NAMESPACE`:

- ``h1`` .. ``h4`` [cm], read-only: the levels as the sensors read them,
  :math:`\max(h + w, 0)` with :math:`w \sim N(0, 0.1^2)` drawn afresh on
  every tick (Section V-F);
- ``v1``, ``v2`` [V], writable: the pump voltages. A write outside
  [0, 6] V, or of a value that is not a finite Double, is refused
  (``BadOutOfRange``, ``BadTypeMismatch``) and changes nothing. The pumps
  receive :math:`\mathrm{clip}(v + n, 0, 6)`, :math:`n \sim N(0, 0.15^2)`
  held over each 0.2 s, as in the simulator;
- ``time`` [s], the rig's clock; ``speed`` [-], simulated seconds per wall
  second; ``watchdog_tripped`` and ``overflow`` (booleans) and
  ``watchdog_trips`` (a count).

Every variable carries its ``EngineeringUnits`` (OPC UA's ``EUInformation``,
UNECE codes) and its ``EURange``.

**The watchdog.** From the first pump write on, when no write has arrived
for :attr:`RigSettings.watchdog` wall seconds the pumps go to 0 V and
``watchdog_tripped`` is set; the next write clears it. Before the first
write the rig holds its operating point, as an operator hands it over.

**Access.** Without a user every client may read and write, and the server
binds to a loopback address only. With a user and password, a client that
logs in with them may write; an anonymous one may only read, and a wrong
password is refused.

The plant is the book's ODE (:func:`quadtank.plant.step_function`),
integrated in ticks of :func:`tick` simulated seconds. All noise comes from
one seed.
"""

from __future__ import annotations

import asyncio
import dataclasses
import ipaddress
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from quadtank import plant
from quadtank.core.validate import non_negative, positive
from quadtank.data import setting, signals
from quadtank.rig import aio
from quadtank.rig.nodes import LEVELS, NAMESPACE, PUMPS

__all__ = ["RigSettings", "Fault", "parse_fault", "serve", "run", "tick", "PUMP_RANGE", "LOOPBACK_NAMES"]

#: Range a pump write must lie in [V].
PUMP_RANGE = (0.0, 6.0)
#: Host names that are loopback without resolving them.
LOOPBACK_NAMES = ("localhost",)
#: Period of the actuator noise, the loop's sample [s].
NOISE_PERIOD = 0.2
#: Most simulated time one wake-up of the plant loop may catch up [s]: beyond it the rig's clock slips.
MAX_CATCH_UP = 5.0


@dataclass(frozen=True)
class Fault:
    """A sensor fault to practise on: tank ``tank``'s reading is NaN (``kind`` "nan") or Bad ("bad") over a window."""

    tank: int  # which level, 1 .. 4 [-]
    kind: str  # "nan": a NaN value with a Good status; "bad": status BadSensorFailure
    start: float  # rig time the fault begins [s]
    end: float  # rig time it ends [s]

    def __post_init__(self):
        if self.tank not in (1, 2, 3, 4):
            raise ValueError(f"--fault: the tank must be h1 .. h4, got h{self.tank}")
        if self.kind not in ("nan", "bad"):
            raise ValueError(f"--fault: the kind must be nan or bad, got {self.kind!r}")
        non_negative(self.start, "--fault start")
        if not self.end > self.start:
            raise ValueError(f"--fault: the end ({self.end:g} s) must come after the start ({self.start:g} s)")


def parse_fault(text: str) -> Fault:
    """A :class:`Fault` from ``TANK:KIND:START:END``, e.g. ``h3:nan:20:22``.

    Parameters
    ----------
    text : str
        The option's value.

    Returns
    -------
    Fault
        The fault.
    """
    parts = str(text).split(":")
    if len(parts) != 4 or not parts[0].startswith("h") or not parts[0][1:].isdigit():
        raise ValueError(f"--fault must be TANK:KIND:START:END such as h3:nan:20:22, got {text!r}")
    try:
        start, end = float(parts[2]), float(parts[3])
    except ValueError:
        raise ValueError(f"--fault: START and END must be seconds, got {text!r}") from None
    return Fault(int(parts[0][1:]), parts[1], start, end)


def _loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class RigSettings:
    """What ``quadtank rig serve`` runs: the plant, its noise, its clock, where it listens and who may write."""

    params: plant.QuadTankParams = plant.MINIMUM_PHASE  # the simulated plant
    seed: int = 0  # seed of every noise draw [-]
    speed: float = 1.0  # simulated seconds per wall second [-]
    host: str = "127.0.0.1"  # address to bind
    port: int = 4840  # TCP port
    watchdog: float = 2.0  # wall time without a pump write before the pumps stop [s]
    user: str | None = None  # the user who may write; None: anyone may (loopback only)
    password: str | None = dataclasses.field(default=None, repr=False)  # that user's password
    latency: float = 0.0  # delay added to every answer [ms]
    sigma_y: float = 0.1  # sensor noise standard deviation [cm]
    sigma_u: float = 0.15  # actuator noise standard deviation [V]
    faults: tuple = ()  # sensor faults to practise on (Fault)

    def __post_init__(self):
        if not isinstance(self.params, plant.QuadTankParams):
            raise ValueError(f"params must be a quadtank.plant.QuadTankParams, got {type(self.params).__name__}")
        signals.make_rng(self.seed)
        positive(self.speed, "--speed")
        if self.speed > 1000:
            raise ValueError(f"--speed must be at most 1000 (simulated seconds per wall second), got {self.speed!r}")
        if isinstance(self.port, bool) or not isinstance(self.port, int) or not 1 <= self.port <= 65535:
            raise ValueError(f"--port must be a TCP port from 1 to 65535, got {self.port!r}")
        positive(self.watchdog, "--watchdog")
        non_negative(self.latency, "--latency")
        if self.latency > 10_000:
            raise ValueError(f"--latency must be at most 10000 ms, got {self.latency!r}")
        non_negative(self.sigma_y, "sigma_y")
        non_negative(self.sigma_u, "sigma_u")
        if (self.user is None) != (self.password is None):
            raise ValueError("--user and --password-file go together")
        if self.user is not None and (not self.user or not self.password):
            raise ValueError("--user and its password must not be empty")
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"--host must be an address, got {self.host!r}")
        if not _loopback(self.host) and self.user is None:
            raise ValueError(f"--host: {self.host} is not a loopback address; a rig on a network needs --user and "
                             "--password-file, so that no anonymous client can drive its pumps")
        if not all(isinstance(f, Fault) for f in self.faults):
            raise ValueError("faults must be quadtank.rig.server.Fault entries")

    @property
    def url(self) -> str:
        """The endpoint clients connect to."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"opc.tcp://{host}:{self.port}"


def tick(speed: float) -> float:
    """Simulated seconds per plant tick at ``speed``: 0.02 s, or longer so a tick lasts at least 2.5 ms of wall time.

    Parameters
    ----------
    speed : float
        Simulated seconds per wall second [-].

    Returns
    -------
    float
        The tick [s], a divisor of the 0.2 s noise period.
    """
    for candidate in (0.02, 0.04, 0.05, 0.1, 0.2):
        if candidate / speed >= 0.0025:
            return candidate
    return 0.2


class _Plant:
    """The rig's state and physics: levels, pumps, watchdog, noise, clock."""

    def __init__(self, settings: RigSettings):
        s = setting.of(settings.params)
        self.settings = settings
        self.h = np.array(s.loop_h0, dtype=float)
        self.pumps = np.array(s.point.v, dtype=float)  # the last voltages written [V]
        self.dt = tick(settings.speed)
        self.step = plant.step_function(settings.params, self.dt)
        self.rng = signals.make_rng(settings.seed)
        self.t = 0.0
        self.noise_u = np.zeros(2)
        self.noise_k = -1
        self.last_write = None  # monotonic time of the last accepted pump write; None before the first
        self.tripped = False
        self.trips = 0
        self.rim = settings.params.height if settings.params.height is not None else plant.RIG_HEIGHT

    def wrote(self, i: int, volts: float) -> None:
        """An accepted pump write: the pump takes it, and the watchdog starts over."""
        self.pumps[i] = volts
        self.last_write = time.monotonic()
        self.tripped = False

    def watch(self, now: float) -> None:
        """Stop the pumps when the controller has gone quiet for longer than the watchdog allows."""
        if self.last_write is not None and not self.tripped and now - self.last_write > self.settings.watchdog:
            self.tripped = True
            self.trips += 1
            self.pumps[:] = 0.0

    def advance(self) -> None:
        """One tick of the plant with the pumps held."""
        k = int(math.floor(self.t / NOISE_PERIOD + 1e-9))
        if k != self.noise_k:
            self.noise_k = k
            self.noise_u = self.rng.normal(0.0, self.settings.sigma_u, 2) if self.settings.sigma_u > 0 else np.zeros(2)
        v = np.zeros(2) if self.tripped else np.clip(self.pumps + self.noise_u, *PUMP_RANGE)
        self.h = np.asarray(self.step(self.h, v)).ravel()
        self.t = round(self.t + self.dt, 9)

    def readings(self) -> list:
        """The four sensor readings now: (value, good) per level, faults applied."""
        w = self.rng.normal(0.0, self.settings.sigma_y, 4) if self.settings.sigma_y > 0 else np.zeros(4)
        y = np.maximum(self.h + w, 0.0)
        out = [(float(v), True) for v in y]
        for f in self.settings.faults:
            if f.start <= self.t < f.end:
                out[f.tank - 1] = (float("nan"), True) if f.kind == "nan" else (out[f.tank - 1][0], False)
        return out

    @property
    def overflow(self) -> bool:
        """A tank is at its rim."""
        return bool(np.any(self.h >= self.rim - 1e-9))


def _unit(code: str, name: str):
    """OPC UA's EUInformation of a UNECE unit code."""
    from asyncua import ua

    unit_id = sum(ord(c) << (8 * (len(code) - 1 - i)) for i, c in enumerate(code))
    return ua.EUInformation(NamespaceUri="http://www.opcfoundation.org/UA/units/un/cefact", UnitId=unit_id,
                            DisplayName=ua.LocalizedText(name), Description=ua.LocalizedText(name))


#: The rig's variables: name -> (initial value, variant, UNECE unit code and symbol or None, range or None, writable).
def _variables(p: _Plant, settings: RigSettings) -> dict:
    top = float(p.rim)
    out = {n: (float(p.h[i]), "Double", ("CMT", "cm"), (0.0, top), False) for i, n in enumerate(LEVELS)}
    out.update({n: (float(p.pumps[i]), "Double", ("VLT", "V"), PUMP_RANGE, True) for i, n in enumerate(PUMPS)})
    out.update({"time": (0.0, "Double", ("SEC", "s"), None, False),
                "speed": (float(settings.speed), "Double", None, None, False),
                "watchdog_tripped": (False, "Boolean", None, None, False),
                "overflow": (False, "Boolean", None, None, False),
                "watchdog_trips": (0, "UInt32", None, None, False)})
    return out


async def _build(server, p: _Plant, settings: RigSettings) -> dict:
    """Add the ``QuadTank`` object and its variables; returns each variable's node id by name."""
    from asyncua import ua

    idx = await server.register_namespace(NAMESPACE)
    obj = await server.nodes.objects.add_object(ua.NodeId("QuadTank", idx), "QuadTank")
    ids = {}
    for name, (value, variant, unit, span, writable) in _variables(p, settings).items():
        vt = getattr(ua.VariantType, variant)
        var = await obj.add_variable(ua.NodeId(f"QuadTank.{name}", idx), name, ua.Variant(value, vt))
        if writable:
            await var.set_writable()
        if unit is not None:
            await var.add_property(ua.NodeId(f"QuadTank.{name}.EngineeringUnits", idx),
                                   ua.QualifiedName("EngineeringUnits", 0), _unit(*unit))
        if span is not None:
            await var.add_property(ua.NodeId(f"QuadTank.{name}.EURange", idx), ua.QualifiedName("EURange", 0),
                                   ua.Range(Low=span[0], High=span[1]))
        ids[name] = var.nodeid
    return ids


def _attributes(aspace, p: _Plant, pumps: dict, writer: str | None):
    """The server's attribute service, with the rig's rules on writes (range, type, who may write)."""
    from asyncua import ua
    from asyncua.crypto.permission_rules import UserRole
    from asyncua.server.address_space import AttributeService

    class RigAttributes(AttributeService):
        async def write(self, params, user=None):
            if user is None:
                return await super().write(params)
            if user.role == UserRole.Admin:  # the server itself
                return await super().write(params, user=user)
            results = []
            for item in params.NodesToWrite:
                results.append(await self._one(item, user))
            return results

        async def _one(self, item, user):
            if writer is not None and user.name != writer:  # anonymous: read only
                return ua.StatusCode(ua.StatusCodes.BadUserAccessDenied)
            i = pumps.get(item.NodeId) if item.AttributeId == ua.AttributeIds.Value else None  # a pump's value
            volts = None
            if i is not None:
                variant = item.Value.Value
                if variant is None or variant.VariantType != ua.VariantType.Double:
                    return ua.StatusCode(ua.StatusCodes.BadTypeMismatch)
                volts = variant.Value
                if not (isinstance(volts, float) and math.isfinite(volts)
                        and PUMP_RANGE[0] <= volts <= PUMP_RANGE[1]):
                    return ua.StatusCode(ua.StatusCodes.BadOutOfRange)
            sub = ua.WriteParameters(NodesToWrite=[item])
            status = (await super().write(sub, user=user))[0]
            if i is not None and status.is_good():
                p.wrote(i, volts)
            return status

    return RigAttributes(aspace)


def _users(settings: RigSettings):
    """Who may log in: anyone without a user; with one, that user and anonymous clients, never a wrong password.

    Every session gets asyncua's ``User`` role, which may read and write (its
    rules let an ``Anonymous`` role do nothing at all); the attribute service
    then lets only the configured user write (:func:`_attributes`).
    """
    import hmac

    from asyncua.crypto.permission_rules import User, UserRole

    class RigUsers:
        def get_user(self, iserver, username=None, password=None, certificate=None):
            if settings.user is None or username is None:
                return User(role=UserRole.User, name=None)
            given = (password or "").encode()
            if username == settings.user and hmac.compare_digest(given, settings.password.encode()):
                return User(role=UserRole.User, name=username)
            return None

    return RigUsers()


async def _publish(server, ids: dict, p: _Plant, shown: dict) -> None:
    """Write the rig's state into its variables: readings and clock every tick, the rest when it changes."""
    from asyncua import ua

    for name, (value, good) in zip(LEVELS, p.readings()):
        status = ua.StatusCode(ua.StatusCodes.Good if good else ua.StatusCodes.BadSensorFailure)
        await server.write_attribute_value(ids[name], ua.DataValue(ua.Variant(value, ua.VariantType.Double),
                                                                   StatusCode=status))
    await server.write_attribute_value(ids["time"], ua.DataValue(ua.Variant(p.t, ua.VariantType.Double)))
    state = {"watchdog_tripped": (p.tripped, ua.VariantType.Boolean), "overflow": (p.overflow, ua.VariantType.Boolean),
             "watchdog_trips": (p.trips, ua.VariantType.UInt32)}
    if p.tripped:  # the pumps' variables say what the pumps do
        state.update({name: (0.0, ua.VariantType.Double) for name in PUMPS})
    for name, (value, vt) in state.items():
        if shown.get(name) != value:
            await server.write_attribute_value(ids[name], ua.DataValue(ua.Variant(value, vt)))
            shown[name] = value
    if not p.tripped:
        for name in PUMPS:
            shown.pop(name, None)  # a write by a client set it


async def _run_plant(server, ids: dict, p: _Plant, stop: asyncio.Event) -> None:
    """The plant in real time: ``speed`` simulated seconds per wall second, until ``stop`` is set."""
    speed = p.settings.speed
    start = time.monotonic()
    shown = {}
    while not stop.is_set():
        now = time.monotonic()
        p.watch(now)
        target = (now - start) * speed
        if target - p.t > MAX_CATCH_UP:  # the machine stalled: the clock slips rather than racing to catch up
            start += (target - p.t - p.dt) / speed
        while p.t + p.dt <= (time.monotonic() - start) * speed + 1e-9:
            p.advance()
        await _publish(server, ids, p, shown)
        # a plain sleep (no task per tick); a stop is seen within one tick
        await asyncio.sleep(max(0.0, start + (p.t + p.dt) / speed - time.monotonic()))


async def serve(settings: RigSettings, stop: asyncio.Event, ready=None) -> None:
    """Run the simulated rig until ``stop`` is set; then its pumps are off and the server has closed.

    Parameters
    ----------
    settings : RigSettings
        The rig.
    stop : asyncio.Event
        Set it to stop the rig.
    ready : callable, optional
        Called with the endpoint's URL once clients can connect.
    """
    import logging

    from asyncua import Server, ua
    from asyncua.common.callback import CallbackType

    for name in ("asyncua", "asyncua.server", "asyncua.server.uaprocessor"):
        logging.getLogger(name).setLevel(logging.ERROR)
    p = _Plant(settings)
    server = Server(user_manager=_users(settings))
    await server.init()
    server.set_endpoint(settings.url)
    server.set_server_name("quadtank simulated rig")
    server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
    ids = await _build(server, p, settings)
    server.iserver.attribute_service = _attributes(server.iserver.aspace, p,
                                                   {ids[n]: i for i, n in enumerate(PUMPS)}, settings.user)
    if settings.latency > 0:
        async def delay(event, dispatcher):
            if event.is_external:  # a client's request, not the server's own bookkeeping
                await asyncio.sleep(settings.latency / 1000.0)

        for kind in (CallbackType.PostRead, CallbackType.PostWrite):
            server.subscribe_server_callback(kind, delay)
    async with server:
        if ready is not None:
            ready(settings.url)
        try:
            await _run_plant(server, ids, p, stop)
        finally:
            p.pumps[:] = 0.0


def run(settings: RigSettings) -> int:
    """Serve the rig until SIGINT or SIGTERM, saying on stdout when it is ready.

    Parameters
    ----------
    settings : RigSettings
        The rig.

    Returns
    -------
    int
        130 after SIGINT, 143 after SIGTERM: the server has closed and its pumps are off.
    """
    stop = aio.Stop()

    def ready(url):
        print(f"rig ready at {url} (speed {settings.speed:g}, watchdog {settings.watchdog:g} s)", flush=True)
        if not _loopback(settings.host):
            print("warning: the rig offers OPC UA's security policy None: its login and its traffic cross the "
                  "network unencrypted; keep it on a network of its own", file=sys.stderr, flush=True)

    async def main():
        await serve(settings, stop.bind(), ready)

    try:
        aio.run(main, stop)
    except OSError as exc:
        raise OSError(exc.errno, f"cannot listen on {settings.url} ({exc.strerror})") from None
    print("rig stopped: pumps at 0 V", file=sys.stderr, flush=True)
    return 128 + stop.received[0] if stop.received else 0
