"""MAVLink side of mavtrack: the SITL-style vehicle simulator, and the protocol facts it
shares with the flight controller.

Layout (one module per concern, the microservices split like MAVSDK plugins):

- :mod:`sim.mavlink.protocol`: what both sides need, written once (dialect, ids, ArduPilot
  and PX4 mode tables, setpoint masks, geo, a vehicle-filtering client). The controller
  (:mod:`mavtrack.fly`) imports only this part.
- :mod:`sim.mavlink.link`: UDP transport and per-datagram parsing.
- :mod:`sim.mavlink.clock`: real-time, sped-up and lockstep clocks.
- :mod:`sim.mavlink.vehicle`: the simulated copter (Eq. 1 at the physics rate).
- :mod:`sim.mavlink.target`: the moving target, stepped exactly as the world steps it.
- :mod:`sim.mavlink.services`: heartbeat, telemetry, command, param, mission, setpoint
  (the vehicle's side of each microservice).
- :mod:`sim.mavlink.server`: the ``mavtrack sim`` process loop.
- :mod:`sim.mavlink.client`, :mod:`sim.mavlink.testing`: a GCS-side test client that can
  step a lockstep simulator, and a simulator-in-a-thread for tests and tools.

The pure world modules (:mod:`sim.dynamics`, :mod:`sim.targets`, ...) import nothing
from here.
"""
