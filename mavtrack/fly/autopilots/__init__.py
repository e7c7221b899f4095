"""The controller's per-autopilot behaviour, one module per firmware family.

:class:`~mavtrack.fly.autopilots.base.Autopilot` is what the flight loop asks of one;
:func:`driver_for` picks it from the vehicle's heartbeat family.
"""

from __future__ import annotations

from mavtrack.fly.autopilots.ardupilot import ArduPilot
from mavtrack.fly.autopilots.base import EXIT_MODES, Autopilot, ExitPlan
from mavtrack.fly.autopilots.px4 import Px4
from sim.mavlink.protocol.modes import Autopilot as Family
from sim.mavlink.protocol.modes import ModeTable

DRIVERS: dict[Family, type[Autopilot]] = {Family.ARDUPILOT: ArduPilot, Family.PX4: Px4}


def driver_for(modes: ModeTable) -> Autopilot:
    """The :class:`Autopilot` for a vehicle's mode table (its heartbeat's family)."""
    return DRIVERS[modes.autopilot](modes)


__all__ = ["DRIVERS", "EXIT_MODES", "ArduPilot", "Autopilot", "ExitPlan", "Px4", "driver_for"]
