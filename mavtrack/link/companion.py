""":class:`CompanionLink`: the controller's connection to one vehicle.

On top of :class:`sim.mavlink.protocol.client.MavClient` (find the vehicle from its
autopilot heartbeat, filter on its system and component, latest message per source,
commands with their COMMAND_ACK) it adds what a companion computer needs:

- its identity (:class:`~mavtrack.link.identity.Identity`): by default the vehicle's
  sysid, learned from the first autopilot heartbeat, compid 191, and a heartbeat of type
  ONBOARD_CONTROLLER;
- the autopilot family (ArduPilot or PX4) from that heartbeat, and its
  :class:`~sim.mavlink.protocol.modes.ModeTable`;
- commands whose refusal raises :class:`CommandRefused` naming the command and the
  MAV_RESULT, and errors that name the connection (:class:`LinkError`);
- message hooks: every parsed message reaches them, also while a command waits for its
  ACK, so no telemetry is lost to a blocking wait.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink import mavutil

from mavtrack.link.connection import check_udp_port_free, parse_host_port
from mavtrack.link.identity import Identity
from sim.mavlink.protocol.client import Ack, ClientTimeout, MavClient, Message
from sim.mavlink.protocol.dialect import command_name, mavlink, result_name
from sim.mavlink.protocol.modes import Autopilot, ModeTable, mode_table


def frame_msgid(data: bytes) -> int | None:
    """The message id of a datagram that holds exactly one MAVLink frame, else None."""
    if len(data) >= 12 and data[0] == 0xFD:  # MAVLink 2 (signed when incompat bit 0)
        size = 12 + data[1] + (13 if data[2] & 1 else 0)
        return data[7] | data[8] << 8 | data[9] << 16 if size == len(data) else None
    if len(data) >= 8 and data[0] == 0xFE:  # MAVLink 1
        return data[5] if 8 + data[1] == len(data) else None
    return None


class LinkError(RuntimeError):
    """The link cannot do what was asked (no vehicle, a bind error, no ACK)."""


class CommandRefused(LinkError):
    """A COMMAND_ACK that was not MAV_RESULT_ACCEPTED."""

    def __init__(self, command: int, result: int, what: str = "") -> None:
        self.command, self.result = command, result
        detail = f" ({what})" if what else ""
        super().__init__(
            f"the vehicle refused {command_name(command)}{detail}: MAV_RESULT_{result_name(result)}"
        )


class CompanionLink(MavClient):
    """A companion computer's link to one vehicle (module docstring)."""

    def __init__(
        self,
        device: str,
        identity: Identity | None = None,
        *,
        baud: int = 115200,
        vehicle_sysid: int | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        self.device = device
        self.identity = identity = identity or Identity()
        if device.startswith("udpin:"):
            try:
                check_udp_port_free(*parse_host_port(device))
            except (OSError, ValueError) as exc:
                raise LinkError(str(exc)) from None
        sysid = identity.sysid if identity.sysid is not None else (vehicle_sysid or 1)
        try:
            super().__init__(device, sysid, identity.compid, signing_key, baud, vehicle_sysid)
        except OSError as exc:
            raise LinkError(f"cannot open {device}: {exc}") from None
        except Exception as exc:  # pymavlink raises plain exceptions for bad device strings
            raise LinkError(f"cannot open {device!r}: {exc}") from None
        self.autopilot: Autopilot | None = None
        self.modes: ModeTable | None = None

    # --- identity and the vehicle --------------------------------------------------------

    def describe(self) -> str:
        return f"{self.device} (as {self.source_system}/{self.source_component})"

    def _set_source_system(self, sysid: int) -> None:
        self.source_system = sysid
        self.mav.srcSystem = sysid
        self.conn.source_system = sysid

    def connect(self, timeout_s: float = 10.0) -> Message:
        """Wait for the vehicle's autopilot heartbeat; learn its sysid, family and modes.

        LinkError names the connection when no heartbeat comes in ``timeout_s``.
        """
        try:
            hb = self.wait_vehicle(timeout_s)
        except ClientTimeout:
            which = f"sysid {self.vehicle_sysid}" if self._fixed_sysid else "any vehicle"
            raise LinkError(
                f"no vehicle heartbeat on {self.device} in {timeout_s:g} s (waiting for "
                f"{which}: an autopilot HEARTBEAT from component 1). Is the vehicle sending "
                "to this address (e.g. ArduPilot SITL or `mavtrack sim --udp HOST:PORT`)?"
            ) from None
        try:
            self.autopilot = Autopilot.from_heartbeat(hb.autopilot)
        except ValueError as exc:
            raise LinkError(f"vehicle {self.vehicle_sysid} on {self.device}: {exc}") from None
        self.modes = mode_table(self.autopilot)
        if self.identity.sysid is None:
            self._set_source_system(self.vehicle_sysid)
        return hb

    def only_parse(self, msg_ids: set[int]) -> None:
        """UDP: drop datagrams of one frame whose message id is not in ``msg_ids`` before
        pymavlink decodes them (its pure-Python decode is most of a busy link's cost).
        Datagrams holding several frames, and serial or TCP streams, are all parsed."""
        if not isinstance(self.conn, mavutil.mavudp):
            return
        recv = self.conn.recv
        wanted = frozenset(msg_ids)

        def filtered(n: int | None = None) -> bytes | str:
            while True:
                data = recv(n)
                if not data:
                    return data
                msgid = frame_msgid(data)
                if msgid is None or msgid in wanted:
                    return data
                self.skipped += 1

        self.skipped = 0
        self.conn.recv = filtered

    def add_hook(self, fn: Callable[[Message], None]) -> None:
        """Call ``fn(msg)`` for every message parsed from now on (all systems)."""
        self.conn.message_hooks.append(lambda _conn, msg: fn(msg))

    def wait_input(self, timeout_s: float) -> None:
        """Block until input is readable or ``timeout_s`` (wall) passes."""
        if timeout_s > 0:
            self.conn.select(timeout_s)

    def send_heartbeat(self) -> None:
        self.mav.heartbeat_send(
            self.identity.mav_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
        )

    # --- commands -----------------------------------------------------------------------

    def checked(
        self, command: int, *params: float, what: str = "", timeout_s: float = 1.5, tries: int = 3
    ) -> Ack:
        """COMMAND_LONG until ACKed (``tries`` sends); CommandRefused unless ACCEPTED.

        Retrying only on a missing ACK, as MAVSDK does; pass ``tries=1`` for commands that
        must not run twice (a second NAV_TAKEOFF in the air is refused).
        """
        for attempt in range(tries):
            try:
                ack = self.command(command, *params, timeout_s=timeout_s)
                break
            except ClientTimeout:
                if attempt == tries - 1:
                    raise LinkError(
                        f"no COMMAND_ACK for {command_name(command)} from vehicle "
                        f"{self.vehicle_sysid} on {self.device} ({tries} tries, "
                        f"{timeout_s:g} s each)"
                    ) from None
        if not ack.accepted:
            raise CommandRefused(command, ack.result, what)
        return ack

    def set_mode(self, custom_mode: int) -> Ack:
        """DO_SET_MODE to ``custom_mode`` of this vehicle's family; CommandRefused."""
        assert self.modes is not None, "connect() first"
        return self.checked(
            mavlink.MAV_CMD_DO_SET_MODE,
            *self.modes.set_mode_params(custom_mode),
            what=f"mode {self.modes.name(custom_mode)}",
        )

    def send_set_mode(self, custom_mode: int) -> None:
        """DO_SET_MODE without waiting for the ACK (for failsafe paths that must not block)."""
        assert self.modes is not None, "connect() first"
        self.send_command(mavlink.MAV_CMD_DO_SET_MODE, *self.modes.set_mode_params(custom_mode))

    def request_message(self, msg_id: int) -> None:
        """MAV_CMD_REQUEST_MESSAGE (512); the ACK and the message arrive through the hooks."""
        self.send_command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(msg_id))

    def set_message_interval(self, msg_id: int, rate_hz: float, timeout_s: float = 1.0) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL (511); False if refused or not ACKed."""
        try:
            ack = self.command(
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                float(msg_id),
                1e6 / rate_hz,
                timeout_s=timeout_s,
            )
        except ClientTimeout:
            return False
        return ack.accepted
