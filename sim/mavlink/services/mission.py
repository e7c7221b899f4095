"""Mission protocol, minimally: the vehicle holds no mission.

MISSION_REQUEST_LIST is answered with MISSION_COUNT 0 (QGroundControl's connect sequence
needs it); MISSION_CLEAR_ALL and an empty upload are accepted; a non-empty upload is
refused with MAV_MISSION_NO_SPACE.
"""

from __future__ import annotations

from sim.mavlink.protocol.dialect import MAVLink, mavlink


class MissionService:
    def __init__(self, mav: MAVLink) -> None:
        self.mav = mav

    def handle(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        sys_id, comp_id = msg.get_srcSystem(), msg.get_srcComponent()
        mission_type = getattr(msg, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION)
        if kind == "MISSION_REQUEST_LIST":
            self.mav.send(self.mav.mission_count_encode(sys_id, comp_id, 0, mission_type))
        elif kind == "MISSION_CLEAR_ALL":
            self.mav.send(
                self.mav.mission_ack_encode(
                    sys_id, comp_id, mavlink.MAV_MISSION_ACCEPTED, mission_type
                )
            )
        elif kind == "MISSION_COUNT":
            result = (
                mavlink.MAV_MISSION_ACCEPTED if msg.count == 0 else mavlink.MAV_MISSION_NO_SPACE
            )
            self.mav.send(self.mav.mission_ack_encode(sys_id, comp_id, result, mission_type))


MISSION_MESSAGES = frozenset({"MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL", "MISSION_COUNT"})
