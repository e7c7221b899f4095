"""A pymavlink connection that talks to one vehicle: find it, filter by it, command it.

:class:`MavClient` wraps ``mavutil.mavlink_connection`` (any connection string: ``udpin:``,
``udpout:``, ``tcp:``, a serial device) with our MAVLink 2 dialect, and:

- picks the vehicle from its autopilot HEARTBEAT (or a given sysid) and from then on
  filters every wait on that system and component;
- keeps the latest message of each type per (system, component), so that the target's
  GLOBAL_POSITION_INT never shadows the vehicle's;
- sends COMMAND_LONG and waits for the COMMAND_ACK addressed to this client;
- on UDP, parses each datagram on its own (:mod:`.udp_input`): pymavlink's stream parser
  lets one bad datagram swallow the start of the next good one.

It sets no environment variable and leaves pymavlink's global dialect alone: the
connection's encoder/parser is replaced by one of :mod:`sim.mavlink.protocol.dialect`.
Every wait is bounded by a timeout.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from pymavlink import mavutil

from sim.mavlink.protocol.dialect import mavlink, new_mav
from sim.mavlink.protocol.ids import AUTOPILOT_COMPID, DEFAULT_VEHICLE_SYSID, is_vehicle_heartbeat
from sim.mavlink.protocol.setpoint import velocity_setpoint
from sim.mavlink.protocol.udp_input import DatagramInput, install

Message = mavlink.MAVLink_message


class ClientTimeout(TimeoutError):
    """An expected message did not arrive in time."""


@dataclass(frozen=True)
class Ack:
    command: int
    result: int
    result_param2: int

    @property
    def accepted(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED


class MavClient:
    """A connection that talks to the vehicle by sysid/compid, never to the target."""

    def __init__(
        self,
        device: str,
        source_system: int,
        source_component: int,
        signing_key: bytes | None = None,
        baud: int = 115200,
        vehicle_sysid: int | None = None,
    ) -> None:
        self.conn = mavutil.mavlink_connection(
            device, baud=baud, source_system=source_system, source_component=source_component
        )
        # Our MAVLink 2 encoder/parser instead of mavutil's global (env-dependent) one.
        mav = new_mav(source_system, source_component)
        mav.file = self.conn
        self.conn.mav = mav
        self.conn.first_byte = False  # no auto-switch of the global dialect
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.input: DatagramInput | None = install(self.conn)
        """UDP: the per-datagram parser, its pre-filter, peer lock and drop counts."""
        self.signing_key = signing_key
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.source_system = source_system
        self.source_component = source_component
        self.vehicle_sysid = DEFAULT_VEHICLE_SYSID if vehicle_sysid is None else vehicle_sysid
        self.vehicle_compid = AUTOPILOT_COMPID
        self._fixed_sysid = vehicle_sysid is not None
        self._latest: dict[tuple[int, int, str], Message] = {}
        self.conn.message_hooks.append(self._remember)

    def _remember(self, _conn: object, msg: Message) -> None:
        self._latest[(msg.get_srcSystem(), msg.get_srcComponent(), msg.get_type())] = msg

    @property
    def mav(self) -> mavlink.MAVLink:
        return self.conn.mav

    @property
    def local_port(self) -> int:
        return self.conn.port.getsockname()[1]

    def close(self) -> None:
        self.conn.close()

    # --- receiving ----------------------------------------------------------------------

    def recv(
        self,
        types: str | Iterable[str] | None = None,
        timeout_s: float = 2.0,
        src_system: int | str | None = "vehicle",
        condition: Callable[[Message], bool] | None = None,
        src_component: int | None = None,
    ) -> Message:
        """The next message of ``types`` from ``src_system``; ClientTimeout.

        ``src_system="vehicle"`` (the default) means the vehicle's system and component;
        None accepts any system.
        """
        wanted = {types} if isinstance(types, str) else (set(types) if types else None)
        if src_system == "vehicle":
            src_system, src_component = self.vehicle_sysid, self.vehicle_compid
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ClientTimeout(
                    f"no {sorted(wanted) if wanted else 'message'} in {timeout_s} s"
                )
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.1))
            if msg is None:
                continue
            if wanted is not None and msg.get_type() not in wanted:
                continue
            if src_system is not None and msg.get_srcSystem() != src_system:
                continue
            if src_component is not None and msg.get_srcComponent() != src_component:
                continue
            if condition is not None and not condition(msg):
                continue
            return msg

    def poll(self) -> list[Message]:
        """Every message queued now, without blocking (all systems)."""
        out = []
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            out.append(msg)
        return out

    def latest(
        self, msg_type: str, src_system: int | None = None, src_component: int | None = None
    ) -> Message | None:
        """The last ``msg_type`` received from a system (default: the vehicle's autopilot).

        With ``src_component`` None and another system, the last one from any of its
        components.
        """
        if src_system is None:
            src_system, src_component = self.vehicle_sysid, self.vehicle_compid
        if src_component is not None:
            return self._latest.get((src_system, src_component, msg_type))
        found = [m for (s, _, t), m in self._latest.items() if s == src_system and t == msg_type]
        return max(found, key=lambda m: m._timestamp) if found else None

    def drain(self) -> int:
        """Drop every queued message; returns how many."""
        return len(self.poll())

    def wait_vehicle(self, timeout_s: float = 5.0) -> Message:
        """The vehicle's heartbeat (compid 1, vehicle type); the target's never matches.

        Without a fixed ``vehicle_sysid`` the first autopilot heartbeat picks the vehicle.
        """
        hb = self.recv(
            "HEARTBEAT",
            timeout_s,
            src_system=self.vehicle_sysid if self._fixed_sysid else None,
            condition=is_vehicle_heartbeat,
        )
        self.vehicle_sysid = hb.get_srcSystem()
        self.conn.target_system = self.vehicle_sysid
        self.conn.target_component = self.vehicle_compid
        return hb

    # --- commanding ---------------------------------------------------------------------

    def send_command(self, command: int, *params: float, use_int: bool = False) -> None:
        """Send COMMAND_LONG (or COMMAND_INT) to the vehicle, without waiting."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if use_int:
            self.mav.command_int_send(
                self.vehicle_sysid, self.vehicle_compid, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                command, 0, 0, p[0], p[1], p[2], p[3], int(p[4]), int(p[5]), p[6],
            )  # fmt: skip
        else:
            self.mav.command_long_send(self.vehicle_sysid, self.vehicle_compid, command, 0, *p)

    def command(
        self,
        command: int,
        *params: float,
        timeout_s: float = 2.0,
        use_int: bool = False,
    ) -> Ack:
        """Send COMMAND_LONG (or COMMAND_INT) and wait for its COMMAND_ACK."""
        self.send_command(command, *params, use_int=use_int)
        ack = self.recv("COMMAND_ACK", timeout_s, condition=lambda m: self.is_my_ack(m, command))
        return Ack(ack.command, ack.result, ack.result_param2)

    def is_my_ack(self, m: Message, command: int) -> bool:
        """An ACK of ``command`` addressed to this client (or to everyone: ids 0).

        A vehicle may push every ACK to every GCS on the link; another client's ACK of the
        same command must not be taken for ours.
        """
        return (
            m.get_type() == "COMMAND_ACK"
            and m.command == command
            and m.target_system in (0, self.source_system)
            and getattr(m, "target_component", 0) in (0, self.source_component)
        )

    def arm(self, arm: bool = True) -> Ack:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def takeoff(self, alt_m: float) -> Ack:
        return self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)

    def send_velocity(
        self,
        north_m_s: float,
        east_m_s: float,
        yaw_rad: float | None = None,
        yaw_rate_rad_s: float | None = None,
        frame: int = mavlink.MAV_FRAME_LOCAL_NED,
        time_boot_ms: int = 0,
    ) -> None:
        """SET_POSITION_TARGET_LOCAL_NED with the type mask matching what is given."""
        self.mav.send(
            velocity_setpoint(
                self.mav, time_boot_ms, north_m_s, east_m_s, yaw_rad, yaw_rate_rad_s, frame,
                self.vehicle_sysid, self.vehicle_compid,
            )
        )  # fmt: skip

    # --- parameters ---------------------------------------------------------------------

    def param_get(self, name: str, timeout_s: float = 2.0) -> float:
        self.mav.param_request_read_send(self.vehicle_sysid, self.vehicle_compid, name.encode(), -1)
        return self.recv(
            "PARAM_VALUE", timeout_s, condition=lambda m: m.param_id == name
        ).param_value

    def param_set(self, name: str, value: float, timeout_s: float = 2.0) -> float:
        """PARAM_SET; returns the value the vehicle reports back (unchanged if refused)."""
        self.mav.param_set_send(
            self.vehicle_sysid, self.vehicle_compid, name.encode(), value,
            mavlink.MAV_PARAM_TYPE_REAL32,
        )  # fmt: skip
        return self.recv(
            "PARAM_VALUE", timeout_s, condition=lambda m: m.param_id == name
        ).param_value

    def param_list(self, timeout_s: float = 3.0) -> dict[str, float]:
        self.mav.param_request_list_send(self.vehicle_sysid, self.vehicle_compid)
        first = self.recv("PARAM_VALUE", timeout_s)
        values = {first.param_id: first.param_value}
        while len(values) < first.param_count:
            m = self.recv("PARAM_VALUE", timeout_s)
            values[m.param_id] = m.param_value
        return values
