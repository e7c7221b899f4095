"""PX4 multicopter: OFFBOARD velocity control after AUTO.TAKEOFF, HOLD at the end.

- Parameters: MPC_XY_VEL_MAX (``src/modules/mc_pos_control/MulticopterPositionControl.cpp``
  limits every horizontal velocity setpoint to it, 12 m/s by default) is read at start;
  where the policy's speed limit is above it the controller caps its commands there and
  says so, so the speed the policy observes is the speed it asked for.
- Takeoff (``src/modules/navigator/takeoff.cpp``): arm, MIS_TAKEOFF_ALT set to the
  tracking altitude (its old value restored when the flight ends), MAV_CMD_NAV_TAKEOFF
  with param7 NaN ("use MIS_TAKEOFF_ALT"); a finite param7 is an AMSL altitude
  (``Commander::handle_command`` / ``takeoff.cpp`` use it as given), so where the parameter
  cannot be set it gets home's AMSL altitude plus the tracking altitude.
- OFFBOARD is refused unless setpoints already stream (``src/modules/commander``'s
  offboard check, COM_OF_LOSS_T): hold setpoints stream from the takeoff on, each built
  at the current heading.
- Setpoints: ``mavlink_receiver.cpp`` ``handle_message_set_position_target_local_ned``
  takes LOCAL_NED and BODY_NED only and needs the z axis; we send vx, vy, yaw and vz.
  With no z position PX4 holds z on velocity alone, so the height can drift: vz is a
  proportional correction toward the tracking height (at most 1 m/s).
- The end: HOLD, AUTO.LOITER (``src/modules/navigator/loiter.cpp``
  ``Loiter::set_loiter_position``): a hold at the braking stop point and the current
  altitude, sticks not read. PX4 has no BRAKE; OFFBOARD without a stream fails over, so
  there is no "stay" exit.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from mavtrack.fly.autopilots.base import Autopilot, ExitPlan
from sim.mavlink.protocol.dialect import mavlink

if TYPE_CHECKING:
    from mavtrack.fly.loop import FlightController

HEIGHT_GAIN = 0.5
"""1/s: vz = -gain x (height error), clipped to :data:`MAX_HEIGHT_CORRECTION_M_S`."""
MAX_HEIGHT_CORRECTION_M_S = 1.0


class Px4(Autopilot):
    family = "px4"
    default_exit = "hold"
    needs_stream_before_offboard = True

    def __init__(self, modes) -> None:
        super().__init__(modes)
        self._restore: dict[str, float] = {}

    def check_parameters(self, ctl: FlightController) -> None:
        value = self.param(ctl, "MPC_XY_VEL_MAX")
        if value is None or not math.isfinite(value) or value <= 0:
            ctl.event("params", "MPC_XY_VEL_MAX not read: no vehicle speed cap known", "WARN")
            return
        self.speed_cap_m_s = value
        top = ctl.limits.speed_max
        if top > value:
            ctl.event(
                "params",
                f"MPC_XY_VEL_MAX is {value:g} m/s, below the policy's {top:g} m/s: "
                f"commands capped at {value:g} m/s",
                "WARN",
            )

    def takeoff(self, ctl: FlightController, alt_m: float) -> None:
        self.checked(ctl, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, what="arm")
        old = self.param(ctl, "MIS_TAKEOFF_ALT", tries=1)
        echoed = None
        if old is not None:
            try:
                echoed = ctl.link.param_set("MIS_TAKEOFF_ALT", alt_m, timeout_s=1.0)
            except (TimeoutError, OSError):
                echoed = None
        if echoed is not None and abs(echoed - alt_m) < 0.01:
            if abs(old - alt_m) >= 0.01:
                self._restore["MIS_TAKEOFF_ALT"] = old
            p7 = math.nan
        else:
            home_alt = ctl.home_msg.altitude * 1e-3 if ctl.home_msg is not None else 0.0
            p7 = home_alt + alt_m  # AMSL, as PX4 takes a finite param7
        nan = math.nan
        self.takeoff_command(ctl, (nan, 0, 0, nan, nan, nan, p7), alt_m)
        ctl.stream_hold()  # PX4 ignores them in AUTO.TAKEOFF; OFFBOARD needs them

    def enter_velocity_mode(self, ctl: FlightController) -> None:
        """OFFBOARD once at altitude. An ACCEPTED ACK counts as the mode until the next
        heartbeat says otherwise, so tracking starts at once."""
        ctl.expected_mode = self.modes.offboard
        self.set_mode(ctl, self.modes.offboard)
        ctl.note_mode(self.modes.offboard, "(ACKed)")

    def climb_rate(self, ctl: FlightController) -> float:
        fix = ctl.estimate.fix if ctl.estimate is not None else None
        target = ctl.hold_alt_m
        if fix is None or target is None:
            return 0.0
        up = HEIGHT_GAIN * (target - fix.rel_alt_m)
        return -max(-MAX_HEIGHT_CORRECTION_M_S, min(MAX_HEIGHT_CORRECTION_M_S, up))

    def exit_mode(self, choice: str) -> ExitPlan:
        if choice in ("auto", "hold", "loiter"):
            return ExitPlan(self.modes.hold, "HOLD", "holds position and altitude")
        if choice == "land":
            return ExitPlan(self.modes.land, "LAND")
        raise ValueError(
            f"PX4 cannot end in {choice!r}: it has no BRAKE, and OFFBOARD without a "
            "setpoint stream fails over (use hold or land)"
        )

    def restore(self, ctl: FlightController) -> None:
        for name, value in list(self._restore.items()):
            try:
                echoed = ctl.link.param_set(name, value, timeout_s=1.0)
            except (TimeoutError, OSError):
                echoed = None
            if echoed is not None and abs(echoed - value) < 0.01:
                ctl.event("params", f"{name} restored to {value:g}")
                del self._restore[name]
            else:
                ctl.event("params", f"could not restore {name} to {value:g}", "WARN")
