"""Who is who on a MAVLink link: system and component ids, and what a vehicle looks like.

The autopilot is component 1 of its system (QGroundControl, MAVSDK and pymavlink all
insist on it). A companion computer uses the vehicle's system id with component 191 and
heartbeat type ONBOARD_CONTROLLER; 255 is the GCS's id (ArduPilot's SYSID_MYGCS) and a
companion that used it would hide a real GCS loss from the autopilot.
"""

from __future__ import annotations

from sim.mavlink.protocol.dialect import mavlink

AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1
"""Component id of an autopilot (1)."""
ONBOARD_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
"""Component id of a companion computer (191)."""
GCS_SYSID = 255
"""The usual ground station system id (pymavlink's default source_system)."""
DEFAULT_VEHICLE_SYSID = 1
DEFAULT_TARGET_SYSID = 2
"""The target's system id in ``mavtrack sim``, and ``mavtrack fly``'s default."""

NON_VEHICLE_TYPES = frozenset(
    {
        mavlink.MAV_TYPE_GCS,
        mavlink.MAV_TYPE_GIMBAL,
        mavlink.MAV_TYPE_ADSB,
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    }
)


def is_vehicle_heartbeat(msg: mavlink.MAVLink_message) -> bool:
    """Whether ``msg`` is an autopilot's HEARTBEAT: compid 1 and a vehicle-looking type.

    The same rule as pymavlink's ``probably_vehicle_heartbeat`` plus QGroundControl's and
    MAVSDK's insistence on component 1.
    """
    if msg.get_type() != "HEARTBEAT" or msg.get_srcComponent() != AUTOPILOT_COMPID:
        return False
    if msg.type in NON_VEHICLE_TYPES:
        return False
    return msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
