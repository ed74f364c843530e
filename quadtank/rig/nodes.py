"""Where a rig keeps its levels and pumps: the node map of an OPC UA rig, read from TOML and checked on the rig.

A rig exposes its four levels and two pump voltages as OPC UA variables. A
PLC seldom stores them in the book's units: a level may be raw ADC counts,
a pump an output word of 0 to 27648. The :class:`NodeMap` names each node
and the linear scaling between the rig's value and the book's unit::

    level [cm] = gain * raw + offset        pump raw = gain * voltage [V] + offset

A map file is TOML (:func:`load_map`)::

    [levels]                       # four entries: h1 .. h4
    h1 = { node = "ns=3;s=PLC.AI0", gain = 0.0025, offset = -2.0 }
    # h2, h3, h4 alike
    [pumps]                        # two entries: v1, v2
    v1 = { node = "ns=3;s=PLC.AO0", gain = 4608.0 }
    v2 = { node = "ns=3;s=PLC.AO1", gain = 4608.0 }
    [status]                       # optional: the rig's clock and flags
    time = "ns=3;s=PLC.Clock"      # seconds
    watchdog_tripped = "ns=3;s=PLC.WD"

A node is written as OPC UA's ``ns=INDEX;s=NAME`` (or ``i=NUMBER``, ``g=``,
``b=``), or ``nsu=URI;s=NAME`` with the namespace named by its URI. The
simulated rig's own map is :data:`SIMULATED`; :func:`quadtank.rig.client.resolve`
checks a map against a running rig before any run starts.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field

from quadtank.core.files import open_regular

__all__ = ["Scaled", "NodeMap", "NAMESPACE", "SIMULATED", "LEVELS", "PUMPS", "STATUS", "load_map", "parse_map"]

#: Namespace URI of the simulated rig's nodes.
NAMESPACE = "urn:quadtank:rig"
#: Names of the level entries, in the order of the state.
LEVELS = ("h1", "h2", "h3", "h4")
#: Names of the pump entries, in the order of the input.
PUMPS = ("v1", "v2")
#: Optional status entries: the rig's clock [s] and its flags (booleans), and the simulated rig's speed-up [-].
STATUS = ("time", "speed", "watchdog_tripped", "overflow")


@dataclass(frozen=True)
class Scaled:
    """One node and its linear scaling: book unit = gain * raw + offset (levels), raw = gain * book unit + offset (pumps)."""

    node: str  # the node id, "ns=2;s=QuadTank.h1" or "nsu=URI;s=NAME"
    gain: float = 1.0  # scale [cm per raw unit] for a level, [raw units per V] for a pump
    offset: float = 0.0  # offset [cm] for a level, [raw units] for a pump

    def __post_init__(self):
        _check_node(self.node, "node")
        for name in ("gain", "offset"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if self.gain == 0:
            raise ValueError("gain must not be zero (the scaling could not be inverted)")


@dataclass(frozen=True)
class NodeMap:
    """The nodes of a rig's levels, pumps and status, with their scalings (see the module's docstring)."""

    levels: tuple  # four Scaled: h1 .. h4
    pumps: tuple  # two Scaled: v1, v2
    status: dict = field(default_factory=dict)  # optional entries of STATUS: name -> node id

    def __post_init__(self):
        for name, want in (("levels", len(LEVELS)), ("pumps", len(PUMPS))):
            value = getattr(self, name)
            if not isinstance(value, tuple) or len(value) != want or not all(isinstance(s, Scaled) for s in value):
                raise ValueError(f"{name} must be a tuple of {want} Scaled entries")
        if not isinstance(self.status, dict) or set(self.status) - set(STATUS):
            raise ValueError(f"status may name only {', '.join(STATUS)}")
        for name, node in self.status.items():
            _check_node(node, f"status.{name}")

    def level(self, i: int, raw: float) -> float:
        """Level ``i`` in cm from the rig's raw value.

        Parameters
        ----------
        i : int
            The tank, 0 for h1 .. 3 for h4.
        raw : float
            The rig's value.

        Returns
        -------
        float
            The level [cm].
        """
        s = self.levels[i]
        return s.gain * float(raw) + s.offset

    def raw_pump(self, i: int, volts: float) -> float:
        """The rig's raw value that sets pump ``i`` to ``volts``.

        Parameters
        ----------
        i : int
            The pump, 0 for v1, 1 for v2.
        volts : float
            The voltage [V].

        Returns
        -------
        float
            The raw value to write.
        """
        s = self.pumps[i]
        return s.gain * float(volts) + s.offset

    def nodes(self) -> dict:
        """Every node the map names, by entry (``h1``, ``v2``, ``time``, ...)."""
        out = {n: s.node for n, s in zip(LEVELS, self.levels)}
        out.update({n: s.node for n, s in zip(PUMPS, self.pumps)})
        out.update(self.status)
        return out


def _check_node(node, where: str) -> None:
    """Refuse a node id that is not a text of OPC UA's string form."""
    if not isinstance(node, str) or not node.strip():
        raise ValueError(f"{where}: a node id must be a text such as 'ns=2;s=QuadTank.h1', got {node!r}")
    body = node.split(";", 1)[1] if node.startswith(("ns=", "nsu=")) and ";" in node else node
    if not body.startswith(("i=", "s=", "g=", "b=")):
        raise ValueError(f"{where}: {node!r} is not an OPC UA node id (ns=INDEX;s=NAME, nsu=URI;s=NAME or i=NUMBER)")


def _simulated() -> NodeMap:
    nodes = {name: f"nsu={NAMESPACE};s=QuadTank.{name}" for name in LEVELS + PUMPS + STATUS}
    return NodeMap(tuple(Scaled(nodes[n]) for n in LEVELS), tuple(Scaled(nodes[n]) for n in PUMPS),
                   {n: nodes[n] for n in STATUS})


#: The simulated rig's map (``quadtank rig serve``): its own nodes, in the book's units.
SIMULATED = _simulated()


def parse_map(data: dict, where: str = "rig map") -> NodeMap:
    """A :class:`NodeMap` from the parsed TOML of a map file, every entry checked and named when refused.

    Parameters
    ----------
    data : dict
        The TOML document: ``levels``, ``pumps`` and an optional ``status`` table.
    where : str
        What a refusal names first (the file).

    Returns
    -------
    NodeMap
        The map.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{where}: must be a TOML document")
    extra = sorted(set(data) - {"levels", "pumps", "status"})
    if extra:
        raise ValueError(f"{where}: unknown table {extra[0]!r} (a map has levels, pumps and status)")
    tables = {}
    for table, names in (("levels", LEVELS), ("pumps", PUMPS)):
        entries = data.get(table)
        if not isinstance(entries, dict):
            raise ValueError(f"{where}: a [{table}] table with {', '.join(names)} is required")
        unknown = sorted(set(entries) - set(names))
        if unknown:
            raise ValueError(f"{where}: [{table}] has an unknown entry {unknown[0]!r} (expected {', '.join(names)})")
        tables[table] = tuple(_scaled(entries.get(n), f"{where}: {table}.{n}") for n in names)
    status = data.get("status", {})
    if not isinstance(status, dict):
        raise ValueError(f"{where}: [status] must be a table of node ids")
    unknown = sorted(set(status) - set(STATUS))
    if unknown:
        raise ValueError(f"{where}: [status] has an unknown entry {unknown[0]!r} (expected some of {', '.join(STATUS)})")
    for name, node in status.items():
        _check_node(node, f"{where}: status.{name}")
    return NodeMap(tables["levels"], tables["pumps"], dict(status))


def _scaled(entry, where: str) -> Scaled:
    if entry is None:
        raise ValueError(f"{where} is missing")
    if isinstance(entry, str):
        entry = {"node": entry}
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: must be a node id or a table {{ node = ..., gain = ..., offset = ... }}")
    unknown = sorted(set(entry) - {"node", "gain", "offset"})
    if unknown:
        raise ValueError(f"{where}: unknown key {unknown[0]!r} (expected node, gain, offset)")
    if "node" not in entry:
        raise ValueError(f"{where}: node is missing")
    try:
        return Scaled(entry["node"], entry.get("gain", 1.0), entry.get("offset", 0.0))
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def load_map(path) -> NodeMap:
    """Read and check a map file (TOML; see the module's docstring).

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    NodeMap
        The map, every entry checked; refused with a ``ValueError`` naming
        the file and the entry otherwise.
    """
    try:
        with open_regular(path, "--rig-map", limit=1 << 20) as fh:
            data = tomllib.loads(fh.read().decode("utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"--rig-map: cannot read {path} ({getattr(exc, 'strerror', None) or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--rig-map: {path} is not TOML ({exc})") from None
    return parse_map(data, f"--rig-map {path}")
