"""MAVLink side of mavtrack: the SITL-style vehicle simulator and pieces a controller reuses.

Layout (one module per concern, the microservices split like MAVSDK plugins):

- :mod:`sim.mavlink.dialect`: the pymavlink MAVLink 2 dialect every byte goes through.
- :mod:`sim.mavlink.link`: UDP transport and per-datagram parsing.
- :mod:`sim.mavlink.geo`: local NED <-> latitude/longitude around a home.
- :mod:`sim.mavlink.modes`: ArduPilot Copter mode numbers and heartbeat flags.
- :mod:`sim.mavlink.clock`: real-time, sped-up and lockstep clocks.
- :mod:`sim.mavlink.vehicle`: the simulated copter (Eq. 1 at the physics rate).
- :mod:`sim.mavlink.target`: the moving target, stepped exactly as the world steps it.
- :mod:`sim.mavlink.services`: heartbeat, telemetry, command, param, mission, setpoint.
- :mod:`sim.mavlink.server`: the ``mavtrack sim`` process loop.
- :mod:`sim.mavlink.client`: small pymavlink client helpers for tests, tools and ``fly``.

The pure world modules (:mod:`sim.dynamics`, :mod:`sim.targets`, ...) import nothing
from here.
"""
