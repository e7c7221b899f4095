"""The companion computer's MAVLink link to one vehicle (the controller side).

- :mod:`~mavtrack.link.identity`: who the controller is on the link (sysid, compid 191,
  an ONBOARD_CONTROLLER heartbeat), never the GCS's 255.
- :mod:`~mavtrack.link.connection`: connection strings (``--udp``, ``--connect``) and
  the errors a user can act on (a port a GCS already holds).
- :mod:`~mavtrack.link.companion`: :class:`CompanionLink`, a
  :class:`sim.mavlink.protocol.client.MavClient` that finds the vehicle, reads its
  autopilot family and mode table, and commands it with every ACK checked.

Only :mod:`sim.mavlink.protocol` is imported from the simulator's package: nothing here
loads the simulated vehicle, its target or its server.
"""

from mavtrack.link.companion import CommandRefused, CompanionLink, LinkError
from mavtrack.link.connection import connection_string
from mavtrack.link.identity import Identity

__all__ = ["CommandRefused", "CompanionLink", "Identity", "LinkError", "connection_string"]
