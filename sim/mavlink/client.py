"""Small pymavlink client helpers: what a test, a tool or a flight controller needs to
talk to the vehicle (find it by heartbeat, command with ACK, stream setpoints, step a
lockstep simulator).

A :class:`VehicleClient` wraps a ``mavutil`` connection, e.g. ``udpin:127.0.0.1:14550``
to receive what ``mavtrack sim`` pushes. Every wait is bounded by a timeout.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink.mavutil is first imported

from pymavlink import mavutil

from sim.mavlink.dialect import mavlink
from sim.mavlink.modes import CopterMode
from sim.mavlink.services.heartbeat import (
    TARGET_SYSID,
    VEHICLE_COMPID,
    VEHICLE_SYSID,
    is_vehicle_heartbeat,
)
from sim.mavlink.services.setpoint import velocity_setpoint

MAV_CMD_STEP = mavlink.MAV_CMD_USER_1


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


class VehicleClient:
    """A GCS-side connection that talks to the vehicle by sysid, never to the target."""

    def __init__(
        self,
        device: str,
        source_system: int = 255,
        source_component: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
        signing_key: bytes | None = None,
    ) -> None:
        if "MAVLINK20" in os.environ and mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
            mavutil.set_dialect("ardupilotmega")
        self.conn = mavutil.mavlink_connection(
            device, source_system=source_system, source_component=source_component
        )
        self.signing_key = signing_key
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.vehicle_sysid = VEHICLE_SYSID
        self.vehicle_compid = VEHICLE_COMPID
        self.source_system = source_system
        self.source_component = source_component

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
        src_system: int | None = VEHICLE_SYSID,
        condition: Callable[[mavlink.MAVLink_message], bool] | None = None,
    ) -> mavlink.MAVLink_message:
        """The next message of ``types`` from ``src_system`` (None: any); ClientTimeout."""
        wanted = {types} if isinstance(types, str) else (set(types) if types else None)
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
            if condition is not None and not condition(msg):
                continue
            return msg

    def latest(
        self, msg_type: str, src_system: int = VEHICLE_SYSID
    ) -> mavlink.MAVLink_message | None:
        """The last ``msg_type`` received from ``src_system`` (by any recv, incl. waits).

        In lockstep, after :meth:`step` returns, this is the value at the step's end: the
        simulator sends the step's telemetry before its ACK.
        """
        state = self.conn.sysid_state.get(src_system)
        return None if state is None else state.messages.get(msg_type)

    def drain(self) -> int:
        """Drop every queued message; returns how many."""
        n = 0
        while self.conn.recv_match(blocking=False) is not None:
            n += 1
        return n

    def wait_vehicle(self, timeout_s: float = 5.0) -> mavlink.MAVLink_message:
        """The vehicle's heartbeat (compid 1, vehicle type); the target's never matches."""
        hb = self.recv("HEARTBEAT", timeout_s, src_system=None, condition=is_vehicle_heartbeat)
        self.vehicle_sysid = hb.get_srcSystem()
        self.conn.target_system = self.vehicle_sysid
        self.conn.target_component = self.vehicle_compid
        return hb

    # --- commanding ---------------------------------------------------------------------

    def command(
        self,
        command: int,
        *params: float,
        timeout_s: float = 2.0,
        use_int: bool = False,
    ) -> Ack:
        """Send COMMAND_LONG (or COMMAND_INT) and wait for its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        if use_int:
            self.mav.command_int_send(
                self.vehicle_sysid, self.vehicle_compid, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                command, 0, 0, p[0], p[1], p[2], p[3], int(p[4]), int(p[5]), p[6],
            )  # fmt: skip
        else:
            self.mav.command_long_send(self.vehicle_sysid, self.vehicle_compid, command, 0, *p)
        ack = self.recv("COMMAND_ACK", timeout_s, condition=lambda m: self._is_my_ack(m, command))
        return Ack(ack.command, ack.result, ack.result_param2)

    def _is_my_ack(self, m: mavlink.MAVLink_message, command: int) -> bool:
        """An ACK of ``command`` addressed to this client (or to everyone: ids 0).

        The vehicle pushes every ACK to every GCS on the link; another GCS's ACK of the
        same command must not be taken for ours.
        """
        return m.command == command and m.target_system in (0, self.source_system)

    def arm(self, arm: bool = True) -> Ack:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def set_mode(self, mode: CopterMode | int) -> Ack:
        return self.command(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode)
        )

    def takeoff(self, alt_m: float) -> Ack:
        return self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)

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
            if m.get_type() == "COMMAND_ACK" and self._is_my_ack(m, MAV_CMD_STEP):
                return Ack(m.command, m.result, m.result_param2)
            if msgs is not None:
                msgs.append(m)
        raise ClientTimeout(f"no STEP ACK in {timeout_s} s")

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

    def target_position(self, timeout_s: float = 2.0) -> mavlink.MAVLink_message:
        """The target's next GLOBAL_POSITION_INT (from sysid 2)."""
        return self.recv("GLOBAL_POSITION_INT", timeout_s, src_system=TARGET_SYSID)
