"""HEARTBEAT: who is a vehicle, and what the simulated vehicle and target say."""

from __future__ import annotations

from sim.mavlink.dialect import MAVLink, mavlink
from sim.mavlink.modes import base_mode
from sim.mavlink.vehicle import Vehicle

VEHICLE_SYSID = 1
VEHICLE_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1
TARGET_SYSID = 2
TARGET_COMPID = mavlink.MAV_COMP_ID_USER1
"""The target is not an autopilot: compid 25 and MAV_AUTOPILOT_INVALID, so neither
pymavlink (``probably_vehicle_heartbeat``) nor MAVSDK (first compid-1 heartbeat) nor
QGroundControl (compid 1 only) takes it for the vehicle."""
TARGET_TYPE = mavlink.MAV_TYPE_GROUND_ROVER

HEARTBEAT_PERIOD_S = 1.0


def vehicle_heartbeat(mav: MAVLink, vehicle: Vehicle) -> mavlink.MAVLink_heartbeat_message:
    """ArduPilot Copter's heartbeat: QUADROTOR, ARDUPILOTMEGA, mode number, flags, status."""
    status = mavlink.MAV_STATE_ACTIVE if vehicle.flying else mavlink.MAV_STATE_STANDBY
    return mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode(vehicle.mode, vehicle.armed),
        int(vehicle.mode),
        status,
    )


def target_heartbeat(mav: MAVLink) -> mavlink.MAVLink_heartbeat_message:
    """The target's heartbeat: a ground object with no autopilot."""
    return mav.heartbeat_encode(
        TARGET_TYPE, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
    )


def is_vehicle_heartbeat(msg: mavlink.MAVLink_message) -> bool:
    """A client's test for an autopilot heartbeat: compid 1 and a vehicle-looking type.

    The same rule as pymavlink's ``probably_vehicle_heartbeat`` plus QGroundControl's and
    MAVSDK's insistence on component 1.
    """
    if msg.get_type() != "HEARTBEAT" or msg.get_srcComponent() != VEHICLE_COMPID:
        return False
    if msg.type in (
        mavlink.MAV_TYPE_GCS,
        mavlink.MAV_TYPE_GIMBAL,
        mavlink.MAV_TYPE_ADSB,
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    ):
        return False
    return msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
