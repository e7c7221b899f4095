"""SET_POSITION_TARGET_LOCAL_NED velocity setpoints, as both sides see them.

Type masks (velocity control with positions and accelerations ignored; the z velocity
is ignored too, the vehicle holds its altitude):

=========  ======  ======================
mask       hex     meaning
=========  ======  ======================
2503       0x09C7  velocity + yaw
1479       0x05C7  velocity + yaw rate
3527       0x0DC7  velocity only
=========  ======  ======================

Frames: MAV_FRAME_LOCAL_NED and LOCAL_OFFSET_NED (yaw absolute, 0 = north);
MAV_FRAME_BODY_NED and BODY_OFFSET_NED (velocity rotated by the current heading, yaw
relative to it). The controller always sends LOCAL_NED, which both ArduPilot and PX4 fly.
"""

from __future__ import annotations

import math

from sim.dynamics import HEADING, SPEED, Limits, kinematics_step, make_state
from sim.mavlink.protocol.dialect import MAVLink, mavlink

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

    It is the heading and speed that Eq. 1 (:func:`sim.dynamics.kinematics_step`) reaches
    after one decision step, phi' = phi + omega dt and v' = v + n dt, with the velocity v'
    along phi'. Flown with mask 2503, the vehicle reaches phi' and v' within the step
    (|omega| dt <= 3 rad at 3 rad/s, |n| dt <= 2 m/s at 2 m/s^2), so heading and speed
    match the env at every decision step.
    """
    state = kinematics_step(make_state(0.0, 0.0, heading_rad, speed_m_s), turn_rate, accel, limits)
    yaw, speed = float(state[HEADING]), float(state[SPEED])
    return speed * math.cos(yaw), speed * math.sin(yaw), yaw
