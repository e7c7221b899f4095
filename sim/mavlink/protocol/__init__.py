"""MAVLink protocol facts that both sides need, written once.

The simulated vehicle (:mod:`sim.mavlink.server` and its services) and the flight
controller (:mod:`mavtrack.link`, :mod:`mavtrack.fly`) both import these modules; nothing
here imports the simulated vehicle, its target or its server.

- :mod:`~sim.mavlink.protocol.dialect`: the pymavlink MAVLink 2 dialect, command and
  result names, signing helpers.
- :mod:`~sim.mavlink.protocol.ids`: system/component ids and what a vehicle heartbeat is.
- :mod:`~sim.mavlink.protocol.modes`: ArduPilot and PX4 mode tables, heartbeat flags.
- :mod:`~sim.mavlink.protocol.setpoint`: SET_POSITION_TARGET_LOCAL_NED masks and frames,
  the encoder, and the Eq. 1 action -> velocity + yaw setpoint mapping.
- :mod:`~sim.mavlink.protocol.geo`: local NED <-> latitude/longitude around a home.
- :mod:`~sim.mavlink.protocol.client`: a connection that finds one vehicle, filters on it
  and commands it with ACKs.
"""
