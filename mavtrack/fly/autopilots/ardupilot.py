"""ArduPilot Copter: GUIDED velocity control, NAV_TAKEOFF in GUIDED, BRAKE at the end.

- Takeoff (``ArduCopter/mode_guided.cpp`` ``ModeGuided::do_user_takeoff_start``): GUIDED,
  arm, MAV_CMD_NAV_TAKEOFF with the altitude above home in param7. A second NAV_TAKEOFF
  in the air is refused, so a lost ACK is retried only while the vehicle is not already
  climbing.
- Setpoints: mask 2503 with vz = 0 (``ModeGuided::velocity_control_run`` holds the height
  on a zero climb rate).
- The end: BRAKE (``ArduCopter/mode_brake.cpp`` ``ModeBrake::run``): zero horizontal
  velocity to the stopping point and ``set_alt_target_from_climb_rate_ff(0)``; the throttle
  stick is not read, and ``init`` sets ``_timeout_ms = 0``, so it never falls back to
  LOITER on its own. LOITER (``mode_loiter.cpp`` ``ModeLoiter::run``) takes its climb rate
  from ``get_pilot_desired_climb_rate(channel_throttle->get_control_in())``: with the stick
  at minimum (SITL's RC3 default, 1000 us, and a pilot who let ``--takeoff`` fly) it sinks
  at PILOT_SPEED_DN until it lands. So LOITER only on request (``--exit-mode loiter``).
  ``--exit-mode guided`` stays in GUIDED on zero velocity: after GUID_TIMEOUT
  ``velocity_control_run`` zeroes the target and holds position and height, but any other
  companion or GCS may command it there, hence BRAKE by default.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mavtrack.fly.autopilots.base import Autopilot, ExitPlan
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.modes import CopterMode

if TYPE_CHECKING:
    from mavtrack.fly.loop import FlightController


class ArduPilot(Autopilot):
    family = "ardupilot"
    default_exit = "brake"

    def takeoff(self, ctl: FlightController, alt_m: float) -> None:
        ctl.expected_mode = self.modes.offboard
        self.set_mode(ctl, self.modes.offboard)
        self.checked(ctl, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, what="arm")
        self.takeoff_command(ctl, (0, 0, 0, 0, 0, 0, alt_m), alt_m)

    def exit_mode(self, choice: str) -> ExitPlan:
        if choice in ("auto", "brake"):
            return ExitPlan(CopterMode.BRAKE, "BRAKE", "holds position and height")
        if choice == "guided":
            return ExitPlan(None, "GUIDED", "held after GUID_TIMEOUT; any GCS may command it")
        if choice in ("loiter", "hold"):
            return ExitPlan(
                self.modes.hold,
                "LOITER",
                "climbs or sinks with the throttle stick (PILOT_SPEED_DN at minimum)",
            )
        if choice == "land":
            return ExitPlan(self.modes.land, "LAND")
        raise ValueError(f"ArduPilot cannot end in {choice!r}")

    def fallback_exit(self) -> ExitPlan:
        """When BRAKE is refused (no position estimate): stay in GUIDED on zero velocity."""
        return ExitPlan(None, "GUIDED", "BRAKE refused; held after GUID_TIMEOUT")
