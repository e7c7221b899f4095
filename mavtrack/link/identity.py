"""The controller's identity on the link: a companion computer, not a ground station.

Convention (ArduPilot and PX4 companion-computer docs; ``mavlink-facts.md``): the
vehicle's own system id, component 191 (MAV_COMP_ID_ONBOARD_COMPUTER) and a 1 Hz
HEARTBEAT of type MAV_TYPE_ONBOARD_CONTROLLER. System id 255 is the GCS's (ArduPilot's
SYSID_MYGCS): a companion heartbeating as 255 would hide a real GCS loss from the
autopilot's GCS failsafe, so it is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.ids import GCS_SYSID, ONBOARD_COMPID


@dataclass(frozen=True)
class Identity:
    """System/component ids and heartbeat of the controller."""

    sysid: int | None = None
    """None: the vehicle's system id, learned from its heartbeat."""
    compid: int = ONBOARD_COMPID
    mav_type: int = mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    heartbeat_hz: float = 1.0
    """HEARTBEAT rate in vehicle time; 0 sends none."""

    def __post_init__(self) -> None:
        if self.sysid is not None and not 1 <= self.sysid <= 254:
            if self.sysid == GCS_SYSID:
                raise ValueError(
                    "system id 255 is the ground station's (SYSID_MYGCS): a companion "
                    "using it would hide a real GCS loss from the autopilot; use the "
                    "vehicle's sysid (the default)"
                )
            raise ValueError(f"system id must be in 1..254, got {self.sysid}")
        if not 1 <= self.compid <= 255 or self.compid == mavlink.MAV_COMP_ID_AUTOPILOT1:
            raise ValueError(
                f"component id must be in 2..255 (1 is the autopilot), got {self.compid}"
            )
        if not 0.0 <= self.heartbeat_hz <= 50.0:
            raise ValueError(f"heartbeat rate must be in [0, 50] Hz, got {self.heartbeat_hz}")

    def describe(self, vehicle_sysid: int | None = None) -> str:
        sysid = self.sysid if self.sysid is not None else vehicle_sysid
        return f"{sysid if sysid is not None else '?'}/{self.compid}"
