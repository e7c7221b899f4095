"""The arena frame and the vehicle's state in it, as the env's Eq. 1 state.

**The frame is part of the policy's input.** Eq. 4's observation holds the UAV's
*absolute* x (east) and y (north), divided by the scales' ``position_m`` (2500 m, half
the arena). A policy trained in the env saw positions relative to the arena's origin, so
the controller must put that origin somewhere: ``--origin LAT,LON`` or, by default, the
vehicle's HOME_POSITION (requested with MAV_CMD_REQUEST_MESSAGE 242). Moving the origin
1 km north shifts obs[1] by -0.4 for the same flight. ``mavtrack sim`` puts its home at
the arena origin, so there the default reproduces the env exactly.

Positions come from the vehicle's GLOBAL_POSITION_INT (lat/lon, so the frame never
depends on the EKF origin of LOCAL_POSITION_NED), the speed from its ground velocity.

**The heading is the direction of travel.** The env's psi (Eq. 1, Eq. 4) is the
direction of the velocity. A copter's nose (ATTITUDE.yaw) lags it: ArduCopter slews yaw
separately from the velocity it flies (ATC_SLEW_YAW, ATC_RATE_Y_MAX;
``AC_AttitudeControl``), PX4 at MPC_YAWRAUTO_MAX. So above ``course_speed_m_s`` (1 m/s)
the heading is the course over ground, atan2(vy, vx) of GLOBAL_POSITION_INT; below it,
where a course is noise, the nose (ATTITUDE.yaw, or the GLOBAL_POSITION_INT heading when
no ATTITUDE came). Holds keep the nose (:attr:`VehicleEstimate.nose_rad`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.dynamics import make_state, wrap_angle
from sim.mavlink.protocol.geo import GeoPoint, geo_to_ned


@dataclass(frozen=True)
class ArenaFrame:
    """The env's x east / y north metres around a geodetic origin."""

    origin: GeoPoint
    source: str = "origin"
    """Where the origin came from: ``"--origin"`` or ``"HOME_POSITION"``."""

    def xy(self, lat_e7: int, lon_e7: int) -> tuple[float, float]:
        """(x east, y north) metres of a degE7 position."""
        north, east, _ = geo_to_ned(GeoPoint(lat_e7 * 1e-7, lon_e7 * 1e-7, 0.0), self.origin)
        return east, north

    @classmethod
    def from_home_position(cls, msg) -> ArenaFrame:
        return cls(
            GeoPoint(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3),
            "HOME_POSITION",
        )


@dataclass
class Fix:
    """One vehicle position fix in the arena frame, at vehicle time ``t_s``."""

    t_s: float
    x: float
    y: float
    vn: float
    ve: float
    rel_alt_m: float
    hdg_rad: float | None
    climb_m_s: float = 0.0


class VehicleEstimate:
    """Latest vehicle fix and attitude; the Eq. 1 state projected to a given time."""

    def __init__(self, frame: ArenaFrame, course_speed_m_s: float = 1.0) -> None:
        self.frame = frame
        self.course_speed_m_s = course_speed_m_s
        self.fix: Fix | None = None
        self.yaw_rad: float | None = None
        self.yaw_t_s = -math.inf

    def on_global_position(self, msg, t_s: float) -> None:
        if msg.lat == 0 and msg.lon == 0:
            return  # no fix (ArduPilot sends zeros before GPS lock)
        x, y = self.frame.xy(msg.lat, msg.lon)
        hdg = None if msg.hdg == 65535 else math.radians(msg.hdg / 100.0)
        alt = msg.relative_alt / 1000.0
        self.fix = Fix(t_s, x, y, msg.vx / 100.0, msg.vy / 100.0, alt, hdg, -msg.vz / 100.0)

    def on_attitude(self, msg, t_s: float) -> None:
        if math.isfinite(msg.yaw):
            self.yaw_rad, self.yaw_t_s = float(msg.yaw), t_s

    @property
    def heading_rad(self) -> float:
        """Eq. 4's heading: the course over ground when moving, else the nose."""
        fix = self.fix
        if fix is not None and math.hypot(fix.vn, fix.ve) >= max(self.course_speed_m_s, 1e-6):
            return math.atan2(fix.ve, fix.vn)
        return self.nose_rad

    @property
    def nose_rad(self) -> float:
        """Where the vehicle points: ATTITUDE.yaw (fresh), else the GPI heading."""
        fix = self.fix
        if self.yaw_rad is not None and (fix is None or self.yaw_t_s >= fix.t_s - 1.0):
            return self.yaw_rad
        if fix is not None and fix.hdg_rad is not None:
            return fix.hdg_rad
        return self.yaw_rad or 0.0

    def state_at(self, t_s: float) -> np.ndarray:
        """``[x, y, heading, speed]`` at vehicle time ``t_s``: the last fix moved on by its
        ground velocity (at most a telemetry period, 0.1 s at 10 Hz)."""
        fix = self.fix
        assert fix is not None, "no position fix yet"
        dt = min(max(t_s - fix.t_s, 0.0), 1.0)
        speed = math.hypot(fix.vn, fix.ve)
        heading = float(wrap_angle(self.heading_rad))
        return make_state(fix.x + fix.ve * dt, fix.y + fix.vn * dt, heading, speed)
