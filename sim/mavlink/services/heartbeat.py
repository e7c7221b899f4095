"""HEARTBEAT: what the simulated vehicle and target say."""

from __future__ import annotations

from sim.mavlink.protocol.dialect import MAVLink, mavlink
from sim.mavlink.protocol.ids import AUTOPILOT_COMPID, DEFAULT_TARGET_SYSID, DEFAULT_VEHICLE_SYSID
from sim.mavlink.vehicle import Vehicle

VEHICLE_SYSID = DEFAULT_VEHICLE_SYSID
"""The default vehicle system id (``--sysid`` changes it)."""
VEHICLE_COMPID = AUTOPILOT_COMPID
TARGET_SYSID = DEFAULT_TARGET_SYSID
TARGET_COMPID = mavlink.MAV_COMP_ID_USER1
"""The target is not an autopilot: compid 25 and MAV_AUTOPILOT_INVALID, so neither
pymavlink (``probably_vehicle_heartbeat``) nor MAVSDK (first compid-1 heartbeat) nor
QGroundControl (compid 1 only) takes it for the vehicle."""
TARGET_TYPE = mavlink.MAV_TYPE_GROUND_ROVER

HEARTBEAT_PERIOD_S = 1.0


def vehicle_heartbeat(mav: MAVLink, vehicle: Vehicle) -> mavlink.MAVLink_heartbeat_message:
    """The autopilot's heartbeat as its persona reports it (ArduPilot Copter or PX4)."""
    return mav.heartbeat_encode(*vehicle.persona.heartbeat_fields(vehicle))


def target_heartbeat(mav: MAVLink) -> mavlink.MAVLink_heartbeat_message:
    """The target's heartbeat: a ground object with no autopilot."""
    return mav.heartbeat_encode(
        TARGET_TYPE, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
    )
