"""The simulator's test client: a GCS-side :class:`~sim.mavlink.protocol.client.MavClient`
that can also step a lockstep ``mavtrack sim``.

For tests, tools and benchmarks only; the flight controller uses its own link
(:mod:`mavtrack.link`) and never imports this module.
"""

from __future__ import annotations

import time

from sim.mavlink.protocol.client import Ack, ClientTimeout, MavClient
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.ids import DEFAULT_TARGET_SYSID, GCS_SYSID
from sim.mavlink.protocol.modes import Autopilot, CopterMode, ModeTable, mode_table
from sim.mavlink.server import MAV_CMD_STEP

__all__ = ["Ack", "ClientTimeout", "VehicleClient"]


class VehicleClient(MavClient):
    """A ground station (255/190 by default) for the simulated vehicle."""

    def __init__(
        self,
        device: str,
        source_system: int = GCS_SYSID,
        source_component: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
        signing_key: bytes | None = None,
    ) -> None:
        super().__init__(device, source_system, source_component, signing_key)

    def modes(self) -> ModeTable:
        """The mode table of the vehicle's autopilot, from its last heartbeat."""
        hb = self.latest("HEARTBEAT")
        return mode_table(Autopilot.from_heartbeat(hb.autopilot) if hb else Autopilot.ARDUPILOT)

    def set_mode(self, mode: CopterMode | int) -> Ack:
        """DO_SET_MODE by ``custom_mode``, as MAVSDK sends it: param2 = the mode
        (ArduPilot), or param2 = main and param3 = sub mode (PX4)."""
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, *self.modes().set_mode_params(int(mode)))

    STEP_CHUNK_TICKS = 25
    """Most ticks asked for in one lockstep STEP. Each tick's telemetry is one datagram;
    the kernel's UDP receive buffer (about 200 kB, charged per datagram) overflows, and
    drops the final ACK, if a busy client lets a burst of many seconds pile up."""

    def step(self, ticks: int = 1, timeout_s: float = 10.0) -> Ack:
        """Lockstep: run ``ticks`` physics ticks; the ACK's result_param2 is sim time, ms."""
        return self.step_messages(ticks, timeout_s, keep=False)[0]

    def step_messages(
        self, ticks: int, timeout_s: float = 10.0, keep: bool = True
    ) -> tuple[Ack, list[mavlink.MAVLink_message]]:
        """Lockstep STEP, returning the last ACK and every message that arrived before it.

        Large steps are sent as several STEPs of at most :attr:`STEP_CHUNK_TICKS` ticks,
        each waited for; ``timeout_s`` applies to each.
        """
        msgs: list[mavlink.MAVLink_message] = []
        left = int(ticks)
        ack: Ack | None = None
        while left > 0 or ack is None:
            chunk = min(max(left, 0), self.STEP_CHUNK_TICKS)
            left -= chunk
            ack = self._step_once(chunk, timeout_s, msgs if keep else None)
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                break
        return ack, msgs

    def _step_once(
        self, ticks: int, timeout_s: float, msgs: list[mavlink.MAVLink_message] | None
    ) -> Ack:
        self.mav.command_long_send(
            self.vehicle_sysid, self.vehicle_compid, MAV_CMD_STEP, 0, float(ticks), 0, 0, 0, 0, 0, 0
        )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            if m.get_type() == "COMMAND_ACK" and self.is_my_ack(m, MAV_CMD_STEP):
                return Ack(m.command, m.result, m.result_param2)
            if msgs is not None:
                msgs.append(m)
        raise ClientTimeout(f"no STEP ACK in {timeout_s} s")

    def target_position(self, timeout_s: float = 2.0) -> mavlink.MAVLink_message:
        """The target's next GLOBAL_POSITION_INT (from sysid 2)."""
        return self.recv("GLOBAL_POSITION_INT", timeout_s, src_system=DEFAULT_TARGET_SYSID)
