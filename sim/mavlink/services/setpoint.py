"""SET_POSITION_TARGET_LOCAL_NED velocity setpoints: type masks, frames, validation.

Supported type masks (every velocity-control mask with positions and accelerations
ignored, FORCE_SET or not; the z velocity is ignored too, the vehicle holds its
altitude):

=========  ======  ======================
mask       hex     meaning
=========  ======  ======================
2503       0x09C7  velocity + yaw
1479       0x05C7  velocity + yaw rate
3527       0x0DC7  velocity only
=========  ======  ======================

Frames: MAV_FRAME_LOCAL_NED and LOCAL_OFFSET_NED (yaw absolute, 0 = north);
MAV_FRAME_BODY_NED and BODY_OFFSET_NED (velocity rotated by the current heading, yaw
relative to it). Any other frame brakes the vehicle, as ArduPilot does. A setpoint with
a NaN or infinite field in use is rejected, not flown.
"""

from __future__ import annotations

import logging
import math

from sim.dynamics import Limits, wrap_angle
from sim.mavlink.dialect import MAVLink, mavlink
from sim.mavlink.events import EventLog
from sim.mavlink.modes import GUIDED_MODES
from sim.mavlink.vehicle import Vehicle, VelocityTarget

MASK_VELOCITY_YAW = 0x09C7
MASK_VELOCITY_YAW_RATE = 0x05C7
MASK_VELOCITY = 0x0DC7

IGNORE_POSITION = 0x0007
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 0x0008, 0x0010, 0x0020
IGNORE_ACCEL = 0x01C0
FORCE_SET = 0x0200
IGNORE_YAW = 0x0400
IGNORE_YAW_RATE = 0x0800

LOCAL_FRAMES = frozenset({mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED})
BODY_FRAMES = frozenset({mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED})


class SetpointError(Exception):
    """Why a setpoint was not flown: an event kind and a detail."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


def is_velocity_mask(mask: int) -> bool:
    """Positions and accelerations ignored, vx and vy used.

    The FORCE_SET bit (512) is ignored, as ArduPilot ignores it for velocity targets:
    MAVProxy's ``velocity`` command sends 4039 (0x0FC7), velocity only with that bit.
    """
    return (
        mask & IGNORE_POSITION == IGNORE_POSITION
        and mask & IGNORE_ACCEL == IGNORE_ACCEL
        and not mask & (IGNORE_VX | IGNORE_VY)
    )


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
    if speed > limits.speed_max:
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
            if err.kind == "setpoint_unknown_frame" and v.mode in GUIDED_MODES:
                v.brake()  # ArduPilot stops the vehicle on a frame it does not know
            return False
        for what in clipped:
            self.events.note("setpoint_clipped", what, logging.INFO)
        if not v.set_velocity_target(target):
            self.events.note(
                "setpoint_ignored",
                f"mode {v.mode.name}, {'flying' if v.flying else 'on the ground'}",
                logging.INFO,
            )
            return False
        self.events.count("setpoints")
        return True


def velocity_setpoint(
    mav: MAVLink,
    time_boot_ms: int,
    north_m_s: float,
    east_m_s: float,
    yaw_rad: float | None = None,
    yaw_rate_rad_s: float | None = None,
    frame: int = mavlink.MAV_FRAME_LOCAL_NED,
    target_system: int = 1,
    target_component: int = 1,
) -> mavlink.MAVLink_message:
    """A client's velocity setpoint with the matching type mask (2503, 1479 or 3527)."""
    if yaw_rad is not None:
        mask = MASK_VELOCITY_YAW
    elif yaw_rate_rad_s is not None:
        mask = MASK_VELOCITY_YAW_RATE
    else:
        mask = MASK_VELOCITY
    return mav.set_position_target_local_ned_encode(
        time_boot_ms & 0xFFFFFFFF,
        target_system,
        target_component,
        frame,
        mask,
        0.0,
        0.0,
        0.0,
        north_m_s,
        east_m_s,
        0.0,
        0.0,
        0.0,
        0.0,
        yaw_rad or 0.0,
        yaw_rate_rad_s or 0.0,
    )


def eq1_setpoint(
    heading_rad: float, speed_m_s: float, turn_rate: float, accel: float, limits: Limits
) -> tuple[float, float, float]:
    """The velocity + yaw setpoint (north, east, yaw) for the env action (omega, n).

    It is the state Eq. 1 reaches after one decision step: phi' = phi + omega dt,
    v' = v + n dt (controls clipped, speed bounded), velocity v' along phi'. Flown with mask
    2503, the vehicle reaches phi' and v' within the step (|omega| dt <= 3 rad at 3 rad/s,
    |n| dt <= 2 m/s at 2 m/s^2), so heading and speed match the env at every decision step.
    """
    dt = limits.dt
    omega = min(max(turn_rate, -limits.turn_rate_max), limits.turn_rate_max)
    n = min(max(accel, -limits.accel_max), limits.accel_max)
    yaw = float(wrap_angle(heading_rad + omega * dt))
    speed = min(max(speed_m_s + n * dt, limits.speed_min), limits.speed_max)
    return speed * math.cos(yaw), speed * math.sin(yaw), yaw
