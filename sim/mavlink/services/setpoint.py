"""The vehicle's side of SET_POSITION_TARGET_LOCAL_NED: validation and flying.

Every velocity-control mask of :mod:`sim.mavlink.protocol.setpoint` is accepted (FORCE_SET
or not) in the local and body frames. Any other frame brakes the vehicle, as ArduPilot
does. A setpoint with a NaN or infinite field in use is rejected, not flown. Valid
setpoints are flown only in the offboard mode (GUIDED / OFFBOARD); PX4 also keeps them
outside it, as its offboard signal.
"""

from __future__ import annotations

import logging
import math

from sim.dynamics import Limits, wrap_angle
from sim.mavlink.events import EventLog
from sim.mavlink.persona import Behaviour
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.setpoint import (
    BODY_FRAMES,
    IGNORE_VZ,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    LOCAL_FRAMES,
    is_velocity_mask,
)
from sim.mavlink.vehicle import Vehicle, VelocityTarget


class SetpointError(Exception):
    """Why a setpoint was not flown: an event kind and a detail."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


def to_velocity_target(
    msg: mavlink.MAVLink_message, heading_rad: float, limits: Limits
) -> tuple[VelocityTarget, list[str]]:
    """The local-frame target of a SET_POSITION_TARGET_LOCAL_NED; raises SetpointError.

    Returns the target and a list of what was clipped to the limits.
    """
    mask, frame = int(msg.type_mask), int(msg.coordinate_frame)
    if frame not in LOCAL_FRAMES and frame not in BODY_FRAMES:
        raise SetpointError("setpoint_unknown_frame", f"frame {frame}")
    if not is_velocity_mask(mask):
        raise SetpointError("setpoint_unsupported_mask", f"type_mask {mask} (0x{mask:04X})")
    use_yaw = not mask & IGNORE_YAW
    use_rate = not mask & IGNORE_YAW_RATE and not use_yaw
    used = [msg.vx, msg.vy] + ([msg.yaw] if use_yaw else []) + ([msg.yaw_rate] if use_rate else [])
    if not mask & IGNORE_VZ:
        used.append(msg.vz)
    if not all(math.isfinite(v) for v in used):
        raise SetpointError("setpoint_nonfinite", f"fields {used}")
    vx, vy = float(msg.vx), float(msg.vy)
    clipped = []
    speed = math.hypot(vx, vy)
    if speed > limits.speed_max * (1.0 + 1e-5):  # not for float32 rounding of vx, vy
        clipped.append(f"speed {speed:g} m/s > {limits.speed_max:g}")
        vx, vy = vx * limits.speed_max / speed, vy * limits.speed_max / speed
    yaw = float(msg.yaw) if use_yaw else None
    rate = float(msg.yaw_rate) if use_rate else None
    if rate is not None and abs(rate) > limits.turn_rate_max:
        clipped.append(f"yaw rate {rate:g} rad/s > {limits.turn_rate_max:g}")
        rate = math.copysign(limits.turn_rate_max, rate)
    if frame in BODY_FRAMES:
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        vx, vy = vx * c - vy * s, vx * s + vy * c
        if yaw is not None:
            yaw = heading_rad + yaw
    if yaw is not None:
        yaw = float(wrap_angle(yaw))
    return VelocityTarget(vx, vy, yaw, rate), clipped


class SetpointService:
    """Feeds valid setpoints to the vehicle, counts and logs the rest."""

    def __init__(self, vehicle: Vehicle, events: EventLog) -> None:
        self.vehicle = vehicle
        self.events = events

    def handle(self, msg: mavlink.MAVLink_message) -> bool:
        """True when the setpoint is being flown."""
        v = self.vehicle
        try:
            target, clipped = to_velocity_target(msg, v.heading_rad, v.params.limits)
        except SetpointError as err:
            self.events.note(err.kind, err.detail)
            if err.kind == "setpoint_unknown_frame" and v.behaviour is Behaviour.OFFBOARD:
                v.brake()  # ArduPilot stops the vehicle on a frame it does not know
            return False
        for what in clipped:
            self.events.note("setpoint_clipped", what, logging.INFO)
        if not v.set_velocity_target(target):
            if v.persona.keeps_setpoints:  # PX4: the offboard signal, e.g. before OFFBOARD
                self.events.count("setpoints_held")
                return False
            self.events.note(
                "setpoint_ignored",
                f"mode {v.mode_name}, {'flying' if v.flying else 'on the ground'}",
                logging.INFO,
            )
            return False
        self.events.count("setpoints")
        return True
