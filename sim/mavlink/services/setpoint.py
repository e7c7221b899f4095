"""The vehicle's side of SET_POSITION_TARGET_LOCAL_NED: validation and flying.

Each persona reads the message as its firmware does:

- ArduPilot (``ArduCopter/GCS_MAVLink_Copter.cpp``
  ``handle_message_set_position_target_local_ned``): LOCAL_NED, LOCAL_OFFSET_NED,
  BODY_NED and BODY_OFFSET_NED; any other frame stops the vehicle
  (``mode_guided.init``). Position, velocity and acceleration are each all three axes
  or nothing: velocity (with vz) is ``set_velaccel``, position alone
  ``set_destination``, both ``set_destination_posvelaccel``; a mask that is none of
  these stops the vehicle. A NaN (or > 1000 m/s) velocity stops it too
  (``sane_vel_or_acc_vector``), it is not dropped.
- PX4 (``src/modules/mavlink/mavlink_receiver.cpp``
  ``handle_message_set_position_target_local_ned``): LOCAL_NED (each field on its own)
  and BODY_NED (velocity all or nothing) only; any other frame is dropped ("coordinate
  frame unsupported"), and so is a setpoint with nothing finite. Anything else feeds the
  offboard signal; ``PositionControl::_inputValid`` then needs every axis to have a
  position, velocity or acceleration, and x and y in pairs, else the position
  controller flies its failsafe setpoint (``generateFailsafeSetpoint``: stop, hold
  height on velocity). A NaN in a used field is "not set" and ends there.

The ``ideal`` vehicle model clips speed and yaw rate to the Eq. 1 limits (LIM_*); the
``firmware`` model leaves the caps to the persona (PX4 MPC_XY_VEL_MAX).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from sim.dynamics import Limits, wrap_angle
from sim.mavlink.events import EventLog
from sim.mavlink.persona import Behaviour
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.modes import Autopilot
from sim.mavlink.protocol.setpoint import (
    BODY_FRAMES,
    FORCE_SET,
    IGNORE_ACCEL,
    IGNORE_POSITION,
    IGNORE_VX,
    IGNORE_VY,
    IGNORE_VZ,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    LOCAL_FRAMES,
)
from sim.mavlink.vehicle import Vehicle, VelocityTarget

IGNORE_VELOCITY = IGNORE_VX | IGNORE_VY | IGNORE_VZ
SANE_LIMIT = 1000.0
"""``sane_vel_or_acc_vector``: components above 1000 m/s are refused."""


class SetpointError(Exception):
    """Why a setpoint was not flown: an event kind and a detail. ``stop``: the autopilot
    stops the vehicle in answer (ArduPilot's ``mode_guided.init``)."""

    def __init__(self, kind: str, detail: str, stop: bool = False) -> None:
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail
        self.stop = stop


@dataclass(frozen=True)
class _Fields:
    """The fields of a setpoint in the local NED frame; NaN where not set."""

    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    yaw: float | None
    yaw_rate: float | None


def _finite(*v: float) -> bool:
    return all(math.isfinite(x) for x in v)


def _rotate(x: float, y: float, heading: float) -> tuple[float, float]:
    c, s = math.cos(heading), math.sin(heading)
    return x * c - y * s, x * s + y * c


def _ardupilot_target(msg: mavlink.MAVLink_message, vehicle: Vehicle) -> VelocityTarget:
    mask, frame = int(msg.type_mask), int(msg.coordinate_frame)
    if frame not in LOCAL_FRAMES and frame not in BODY_FRAMES:
        raise SetpointError("setpoint_unknown_frame", f"frame {frame}", stop=True)
    pos_ignore = bool(mask & IGNORE_POSITION)
    vel_ignore = bool(mask & IGNORE_VELOCITY)
    acc_ignore = bool(mask & IGNORE_ACCEL)
    heading = vehicle.heading_rad
    body = frame in BODY_FRAMES
    yaw = None if mask & IGNORE_YAW else float(msg.yaw)
    rate = None if mask & IGNORE_YAW_RATE else float(msg.yaw_rate)
    for name, value in (("yaw", yaw), ("yaw_rate", rate)):
        if value is not None and not math.isfinite(value):
            raise SetpointError("setpoint_nonfinite", f"{name} {value}")
    if yaw is not None and body:
        yaw = heading + yaw
    if yaw is not None:
        yaw = float(wrap_angle(yaw))
    if not vel_ignore:
        vel = (float(msg.vx), float(msg.vy), float(msg.vz))
        if not all(math.isfinite(v) and abs(v) <= SANE_LIMIT for v in vel):
            raise SetpointError("setpoint_nonfinite", f"velocity {vel}", stop=True)
    position = None
    if not pos_ignore:
        x, y, z = float(msg.x), float(msg.y), float(msg.z)
        if not _finite(x, y, z):
            raise SetpointError("setpoint_nonfinite", f"position {(x, y, z)}")
        if body:
            x, y = _rotate(x, y, heading)
        if frame != mavlink.MAV_FRAME_LOCAL_NED:  # offsets from the present position
            n, e, d = vehicle.position_ned()
            x, y, z = x + n, y + e, z + d
        position = (x, y, z)
    if position is not None:
        if not vel_ignore or acc_ignore:  # set_destination(_posvelaccel)
            return VelocityTarget(0.0, 0.0, yaw, rate, (position[0], position[1]), -position[2])
    elif not vel_ignore:  # set_velaccel
        vn, ve = (msg.vx, msg.vy) if not body else _rotate(msg.vx, msg.vy, heading)
        return VelocityTarget(float(vn), float(ve), yaw, rate, climb_m_s=-float(msg.vz))
    elif not acc_ignore:  # set_accel: not simulated
        raise SetpointError("setpoint_unsupported_mask", f"acceleration type_mask {mask}")
    raise SetpointError(
        "setpoint_unsupported_mask", f"type_mask {mask} (0x{mask:04X}): stops", stop=True
    )


def _px4_fields(msg: mavlink.MAVLink_message, vehicle: Vehicle) -> _Fields:
    mask, frame = int(msg.type_mask), int(msg.coordinate_frame)
    nan = math.nan

    def field(bit: int, value: float) -> float:
        return nan if mask & bit else float(value)

    if frame == mavlink.MAV_FRAME_LOCAL_NED:
        x, y, z = field(1, msg.x), field(2, msg.y), field(4, msg.z)
        vx, vy, vz = field(IGNORE_VX, msg.vx), field(IGNORE_VY, msg.vy), field(IGNORE_VZ, msg.vz)
    elif frame == mavlink.MAV_FRAME_BODY_NED:
        x = y = z = nan
        if mask & IGNORE_VELOCITY:
            vx = vy = vz = nan
        else:
            vx, vy = _rotate(float(msg.vx), float(msg.vy), vehicle.heading_rad)
            vz = float(msg.vz)
    else:
        raise SetpointError("setpoint_unknown_frame", f"frame {frame} unsupported")
    acc = () if mask & IGNORE_ACCEL == IGNORE_ACCEL else (msg.afx, msg.afy, msg.afz)
    if acc and mask & FORCE_SET:
        raise SetpointError("setpoint_unsupported_mask", "force not supported")
    if not any(math.isfinite(v) for v in (x, y, z, vx, vy, vz, *acc)):
        raise SetpointError("setpoint_invalid", f"type_mask {mask}: nothing set")
    yaw = None if mask & IGNORE_YAW else float(msg.yaw)
    rate = None if mask & IGNORE_YAW_RATE else float(msg.yaw_rate)
    yaw = yaw if yaw is not None and math.isfinite(yaw) else None
    rate = rate if rate is not None and math.isfinite(rate) else None
    return _Fields(x, y, z, vx, vy, vz, yaw, rate)


def _px4_target(msg: mavlink.MAVLink_message, vehicle: Vehicle) -> VelocityTarget:
    f = _px4_fields(msg, vehicle)
    fin = math.isfinite
    axes_ok = all(fin(p) or fin(v) for p, v in ((f.x, f.vx), (f.y, f.vy), (f.z, f.vz)))
    pairs_ok = fin(f.x) == fin(f.y) and fin(f.vx) == fin(f.vy)
    if not (axes_ok and pairs_ok):  # PositionControl::_inputValid fails: failsafe setpoint
        return VelocityTarget(0.0, 0.0, stop=True)
    position = (f.x, f.y) if fin(f.x) else None
    vn, ve = (f.vx, f.vy) if fin(f.vx) else (0.0, 0.0)
    alt = -f.z if fin(f.z) else None
    climb = -f.vz if alt is None else None
    yaw = float(wrap_angle(f.yaw)) if f.yaw is not None else None
    return VelocityTarget(vn, ve, yaw, f.yaw_rate, position, alt, climb)


def _clip_to_limits(t: VelocityTarget, limits: Limits) -> tuple[VelocityTarget, list[str]]:
    """The ideal model's Eq. 1 limits on speed and yaw rate."""
    clipped = []
    vn, ve, rate = t.north_m_s, t.east_m_s, t.yaw_rate_rad_s
    speed = math.hypot(vn, ve)
    if speed > limits.speed_max * (1.0 + 1e-5):  # not for float32 rounding of vx, vy
        clipped.append(f"speed {speed:g} m/s > {limits.speed_max:g}")
        vn, ve = vn * limits.speed_max / speed, ve * limits.speed_max / speed
    if rate is not None and abs(rate) > limits.turn_rate_max:
        clipped.append(f"yaw rate {rate:g} rad/s > {limits.turn_rate_max:g}")
        rate = math.copysign(limits.turn_rate_max, rate)
    if not clipped:
        return t, clipped
    return (
        VelocityTarget(vn, ve, t.yaw_rad, rate, t.position_ne, t.alt_m, t.climb_m_s, t.stop),
        clipped,
    )


def to_velocity_target(
    msg: mavlink.MAVLink_message, vehicle: Vehicle
) -> tuple[VelocityTarget, list[str]]:
    """The local-frame target of a SET_POSITION_TARGET_LOCAL_NED as the vehicle's persona
    reads it; raises SetpointError. Returns the target and what was clipped."""
    if vehicle.persona.autopilot is Autopilot.PX4:
        target = _px4_target(msg, vehicle)
    else:
        target = _ardupilot_target(msg, vehicle)
    if vehicle.firmware:
        return target, []
    return _clip_to_limits(target, vehicle.params.limits)


class SetpointService:
    """Feeds valid setpoints to the vehicle, counts and logs the rest."""

    def __init__(self, vehicle: Vehicle, events: EventLog) -> None:
        self.vehicle = vehicle
        self.events = events

    def handle(self, msg: mavlink.MAVLink_message) -> bool:
        """True when the setpoint is being flown."""
        v = self.vehicle
        try:
            target, clipped = to_velocity_target(msg, v)
        except SetpointError as err:
            self.events.note(err.kind, err.detail)
            if err.stop and v.behaviour is Behaviour.OFFBOARD:
                v.brake()  # ArduPilot's mode_guided.init(true): stop where it is
            return False
        if target.stop:
            self.events.note("setpoint_invalid", "PositionControl input invalid: stop and wait")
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
