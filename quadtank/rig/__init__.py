"""The book's controllers on a rig over OPC UA, and a simulated rig to practise on.

Modules of quadtank.rig
-----------------------
- :mod:`quadtank.rig.nodes`: Where a rig keeps its levels and pumps: the node map of an OPC UA rig, read from
  TOML and checked on the rig.
- :mod:`quadtank.rig.server`: A simulated quadruple-tank rig: an OPC UA server whose plant runs in real time
  (``quadtank rig serve``).
- :mod:`quadtank.rig.aio`: Running the rig's asyncio code from anywhere: a script, a test, or a Jupyter
  kernel whose loop already runs.
- :mod:`quadtank.rig.local`: A simulated rig in a subprocess on this machine: to practise on from a notebook,
  a script or a test.
- :mod:`quadtank.rig.client`: The closed loop on a rig: read, estimate, control and write on the rig's
  clock (``quadtank control --rig``).

asyncua is imported only when a rig is served or driven.
"""

from quadtank.rig.nodes import NAMESPACE, SIMULATED, NodeMap, Scaled, load_map, parse_map

__all__ = ["NAMESPACE", "SIMULATED", "NodeMap", "Scaled", "load_map", "parse_map"]
