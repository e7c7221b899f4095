"""``mavtrack fly``: the companion-computer flight controller.

A policy's Eq. 5 action becomes an Eq. 1 velocity + yaw setpoint for a real ArduPilot or
PX4 multicopter (or ``mavtrack sim``), over :mod:`mavtrack.link`. Modules:

- :mod:`.clock`: vehicle time from telemetry stamps, interpolated by wall time x speedup;
- :mod:`.state`: the arena frame (``--origin`` or HOME_POSITION) and the vehicle's state;
- :mod:`.target`: the target's fixes, projected forward AP_Follow style, lost after 3 s;
- :mod:`.setpoints`: action checks, Eq. 5, Eq. 1 setpoint, max speed and fence;
- :mod:`.failsafe`: the failsafes, their thresholds and reactions;
- :mod:`.flight`: :class:`FlightConfig`, :class:`FlightResult`, the status;
- :mod:`.autopilots`: one :class:`~.autopilots.base.Autopilot` per firmware family;
- :mod:`.rates`: the telemetry-rate watchdog;
- :mod:`.loop`: :class:`FlightController`, the phases of a flight;
- :mod:`.report`: status line, metrics table, JSON;
- :mod:`.simchild`: ``--sim``, the simulator as a child process.

Nothing here imports the simulated vehicle, target or server (``tests/test_fly_boundary.py``).
"""

from mavtrack.fly.failsafe import Failsafe, FailsafeConfig
from mavtrack.fly.flight import FlightConfig, FlightError, FlightResult
from mavtrack.fly.loop import FlightController
from mavtrack.fly.setpoints import SafetyLimits

__all__ = [
    "Failsafe",
    "FailsafeConfig",
    "FlightConfig",
    "FlightController",
    "FlightError",
    "FlightResult",
    "SafetyLimits",
]
