"""Telemetry streams: message builders, rates in simulated time, and the three ways a GCS
sets them (REQUEST_DATA_STREAM, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE).

Rates come in ArduPilot's stream groups, each an ``SR0_*`` parameter in Hz; a
SET_MESSAGE_INTERVAL for one message overrides its group until reset with interval 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from sim.mavlink.protocol.dialect import MAVLink, mavlink
from sim.mavlink.protocol.geo import GeoPoint, ned_to_geo, to_e7
from sim.mavlink.vehicle import Vehicle

SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
"""SYS_STATUS bits set in present, enabled and health: MAVSDK's health needs gyro, accel,
mag, GPS and the pre-arm bit."""

AUTOPILOT_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)

STREAM_GROUPS: dict[str, tuple[str, ...]] = {
    "SR0_EXT_STAT": ("SYS_STATUS",),
    "SR0_POSITION": ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    "SR0_EXTRA1": ("ATTITUDE",),
    "SR0_EXTRA2": ("VFR_HUD",),
    "SR0_EXTRA3": ("EXTENDED_SYS_STATE", "HOME_POSITION"),
}
"""Stream-rate parameter -> the messages it paces."""

DEFAULT_RATES_HZ: dict[str, float] = {
    "SR0_EXT_STAT": 2.0,
    "SR0_POSITION": 4.0,
    "SR0_EXTRA1": 4.0,
    "SR0_EXTRA2": 4.0,
    "SR0_EXTRA3": 1.0,
}

DATA_STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    mavlink.MAV_DATA_STREAM_ALL: tuple(STREAM_GROUPS),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: ("SR0_EXT_STAT",),
    mavlink.MAV_DATA_STREAM_POSITION: ("SR0_POSITION",),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("SR0_EXTRA1",),
    mavlink.MAV_DATA_STREAM_EXTRA2: ("SR0_EXTRA2",),
    mavlink.MAV_DATA_STREAM_EXTRA3: ("SR0_EXTRA3",),
}
"""REQUEST_DATA_STREAM stream id -> stream groups (others have nothing to send)."""

MAX_RATE_HZ = 50.0

KINEMATIC_MESSAGES = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        mavlink.MAVLINK_MSG_ID_ATTITUDE,
        mavlink.MAVLINK_MSG_ID_VFR_HUD,
    }
)
"""Position, attitude and velocity telemetry (what ``--freeze-telemetry-after`` stops)."""


@dataclass
class VehicleSnapshot:
    """What the builders need: the vehicle, the home, and the simulated time."""

    vehicle: Vehicle
    home: GeoPoint
    time_s: float

    @property
    def time_boot_ms(self) -> int:
        return int(self.time_s * 1000.0) & 0xFFFFFFFF


def _cdeg(yaw_rad: float) -> int:
    return round(math.degrees(yaw_rad) * 100.0) % 36000


def build_sys_status(mav: MAVLink, s: VehicleSnapshot) -> mavlink.MAVLink_message:
    return mav.sys_status_encode(SENSORS, SENSORS, SENSORS, 0, 12600, -1, 100, 0, 0, 0, 0, 0, 0)


def build_global_position_int(mav: MAVLink, s: VehicleSnapshot) -> mavlink.MAVLink_message:
    v = s.vehicle
    n, e, d = v.position_ned()
    vn, ve, vd = v.velocity_ned()
    p = ned_to_geo(n, e, d, s.home)
    return mav.global_position_int_encode(
        s.time_boot_ms,
        to_e7(p.lat_deg),
        to_e7(p.lon_deg),
        round(p.alt_m * 1000.0),
        round(v.alt_m * 1000.0),
        round(vn * 100.0),
        round(ve * 100.0),
        round(vd * 100.0),
        _cdeg(v.heading_rad),
    )


def build_local_position_ned(mav: MAVLink, s: VehicleSnapshot) -> mavlink.MAVLink_message:
    n, e, d = s.vehicle.position_ned()
    vn, ve, vd = s.vehicle.velocity_ned()
    return mav.local_position_ned_encode(s.time_boot_ms, n, e, d, vn, ve, vd)


def build_attitude(mav: MAVLink, s: VehicleSnapshot) -> mavlink.MAVLink_message:
    v = s.vehicle
    roll, pitch = v.roll_pitch()
    return mav.attitude_encode(
        s.time_boot_ms, roll, pitch, v.heading_rad, 0.0, 0.0, v.last_turn_rate
    )


def build_vfr_hud(mav: MAVLink, s: VehicleSnapshot) -> mavlink.MAVLink_message:
    v = s.vehicle
    throttle = 50 if v.flying else 0
    return mav.vfr_hud_encode(
        v.speed_m_s,
        v.speed_m_s,
        _cdeg(v.heading_rad) // 100,
        throttle,
        s.home.alt_m + v.alt_m,
        v.climb_m_s,
    )


def build_home_position(mav: MAVLink, s: VehicleSnapshot) -> mavlink.MAVLink_message:
    h = s.home
    return mav.home_position_encode(
        to_e7(h.lat_deg),
        to_e7(h.lon_deg),
        round(h.alt_m * 1000.0),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        int(s.time_s * 1e6),
    )


def build_extended_sys_state(mav: MAVLink, s: VehicleSnapshot) -> mavlink.MAVLink_message:
    return mav.extended_sys_state_encode(
        mavlink.MAV_VTOL_STATE_UNDEFINED, int(s.vehicle.landed_state)
    )


def build_autopilot_version(mav: MAVLink, s: VehicleSnapshot) -> mavlink.MAVLink_message:
    version = s.vehicle.persona.firmware_version
    return mav.autopilot_version_encode(
        AUTOPILOT_CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x6D76747261636B
    )


Builder = Callable[[MAVLink, VehicleSnapshot], mavlink.MAVLink_message]

BUILDERS: dict[int, Builder] = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: build_sys_status,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: build_global_position_int,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: build_local_position_ned,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: build_attitude,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: build_vfr_hud,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: build_home_position,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: build_extended_sys_state,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: build_autopilot_version,
}
"""Messages the vehicle can send on request (REQUEST_MESSAGE)."""

_ID_BY_NAME = {
    name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for g in STREAM_GROUPS.values() for name in g
}
GROUP_OF: dict[int, str] = {
    _ID_BY_NAME[name]: group for group, names in STREAM_GROUPS.items() for name in names
}
"""Streamed message id -> its stream-rate parameter."""


def rate_due(tick: int, rate_hz: float, physics_hz: float) -> bool:
    """Whether a ``rate_hz`` stream sends at physics tick ``tick`` (1 = the first tick).

    It sends on the first tick, then whenever t x rate crosses an integer: exactly
    ``rate_hz`` messages per simulated second, phase-locked to t = 0 (a 4 Hz stream at
    50 Hz physics sends at 0.26, 0.50, 0.76, 1.00 s, ...), whatever the wall clock did.
    """
    if rate_hz <= 0:
        return False
    if tick <= 1 or rate_hz >= physics_hz:
        return True
    return math.floor(tick * rate_hz / physics_hz + 1e-9) > math.floor(
        (tick - 1) * rate_hz / physics_hz + 1e-9
    )


class TelemetryStreams:
    """Per-message intervals; which messages are due at a physics tick."""

    def __init__(self, group_rates_hz: dict[str, float] | None = None) -> None:
        self.group_rates_hz = dict(DEFAULT_RATES_HZ)
        self.group_rates_hz.update(group_rates_hz or {})
        self.override_s: dict[int, float | None] = {}
        """SET_MESSAGE_INTERVAL overrides: seconds, or None for disabled."""

    def interval_s(self, msg_id: int) -> float | None:
        """Current interval of a streamed message; None when it is off."""
        if msg_id in self.override_s:
            return self.override_s[msg_id]
        rate = self.group_rates_hz.get(GROUP_OF[msg_id], 0.0)
        return 1.0 / rate if rate > 0 else None

    def set_group_rate(self, group: str, rate_hz: float) -> None:
        self.group_rates_hz[group] = min(max(float(rate_hz), 0.0), MAX_RATE_HZ)

    def reset_group(self, group: str) -> None:
        """Drop the SET_MESSAGE_INTERVAL overrides of a group's messages (ArduPilot's
        ``initialise_message_intervals_for_stream``)."""
        for msg_id, g in GROUP_OF.items():
            if g == group:
                self.override_s.pop(msg_id, None)

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, else microseconds."""
        if msg_id not in GROUP_OF or not math.isfinite(interval_us):
            return False
        if interval_us == 0:
            self.override_s.pop(msg_id, None)
        elif interval_us < 0:
            self.override_s[msg_id] = None
        else:
            self.override_s[msg_id] = max(interval_us * 1e-6, 1.0 / MAX_RATE_HZ)
        return True

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's value: -1 off, 0 unknown message, else microseconds."""
        if msg_id not in GROUP_OF:
            return 0
        s = self.interval_s(msg_id)
        return -1 if s is None else min(round(s * 1e6), 2**31 - 1)

    def due(self, tick: int, physics_hz: float) -> list[int]:
        """Message ids due at physics tick ``tick`` (see :func:`rate_due`)."""
        out = []
        for msg_id in GROUP_OF:
            interval = self.interval_s(msg_id)
            if interval is not None and rate_due(tick, 1.0 / interval, physics_hz):
                out.append(msg_id)
        return out
