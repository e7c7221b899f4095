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
  ACK, so no telemetry is lost to a blocking wait;
- on UDP, once the vehicle is chosen, the link is locked on its address
  (:meth:`~sim.mavlink.protocol.udp_input.DatagramInput.lock`): everything we send goes
  there only (pymavlink's ``udpin`` sends to every address it heard from), and messages
  claiming the vehicle's system id from any other address are dropped, counted and
  warned about once;
- MAVLink 2 signing: a vehicle that signs its messages while we hold no key is seen from
  its heartbeat, and :meth:`check_heard` tells whether it still answers us (ArduPilot
  drops unsigned messages on every link but USB: ``libraries/GCS_MAVLink/GCS_Signing.cpp``,
  ``accept_unsigned_callback``);
- a warning when the vehicle evidently ignores our setpoints (it holds still while we
  command speed).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from typing import Any

from mavtrack.link.connection import check_udp_port_free, parse_host_port
from mavtrack.link.identity import Identity
from sim.mavlink.protocol.client import Ack, ClientTimeout, MavClient, Message
from sim.mavlink.protocol.dialect import command_name, mavlink, result_name
from sim.mavlink.protocol.modes import Autopilot, ModeTable, mode_table

FOLLOW_WINDOW_S = 10.0
"""Vehicle seconds of setpoints of at least :data:`FOLLOW_MIN_SPEED` while the vehicle
moves slower than :data:`FOLLOW_MAX_SPEED` before the link warns that it ignores them."""
FOLLOW_MIN_SPEED = 1.0
"""m/s. The controller's Eq. 1 setpoint is built from the measured state, so against a
vehicle that holds still it commands a_max x dt (2 m/s on the paper's tasks)."""
FOLLOW_MAX_SPEED = 0.5
"""m/s: above a hovering copter's GPS velocity noise."""
STREAM_FRESH_WALL_S = 0.25
"""A setpoint sent this recently (wall) counts as streaming."""

SIGNING_HINT = (
    "give the vehicle's MAVLink 2 signing key with --signing-key HEX or --signing-key-file "
    "FILE (ArduPilot drops unsigned messages on every link but USB once signing is set up: "
    "GCS_Signing.cpp, accept_unsigned_callback)"
)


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
        self.vehicle_signs = False
        """The vehicle's heartbeat carried a MAVLink 2 signature."""
        self.on_warning: Callable[[str], None] | None = None
        """Where link warnings go (the flight's event log); None: kept in ``warnings``."""
        self.warnings: list[str] = []
        if self.input is not None:
            self.input.on_foreign = self._foreign
        self._commanded: tuple[float, float] | None = None
        """(speed, wall time) of the last velocity setpoint sent."""
        self._ignored_since: float | None = None
        self._ignored_warned = False
        self.conn.message_hooks.append(self._watch_following)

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
                + self._rejected_hint()
            ) from None
        self.vehicle_signs = bool(hb._header.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED)
        sender = getattr(hb, "_sender", None)
        if self.input is not None and sender is not None:
            self.input.lock(sender, self.vehicle_sysid)
        if self.vehicle_signs and self.signing_key is None:
            self.warn(
                f"vehicle {self.vehicle_sysid} signs its messages (MAVLink 2 signing) and we "
                "send unsigned ones: it may ignore every command and setpoint; " + SIGNING_HINT
            )
        try:
            self.autopilot = Autopilot.from_heartbeat(hb.autopilot)
        except ValueError as exc:
            raise LinkError(f"vehicle {self.vehicle_sysid} on {self.device}: {exc}") from None
        self.modes = mode_table(self.autopilot)
        if self.identity.sysid is None:
            self._set_source_system(self.vehicle_sysid)
        return hb

    def only_parse(self, msg_ids: set[int], systems: set[int] | None = None) -> None:
        """UDP: decode only frames whose message id is in ``msg_ids`` (and, given
        ``systems``, whose system id is in it); the others are dropped on their header,
        before pymavlink's pure-Python decode (most of a busy link's cost), and counted
        as ``filtered``. Serial and TCP streams are all parsed."""
        if self.input is None:
            return
        wanted = frozenset(msg_ids)
        sysids = None if systems is None else frozenset(systems)
        if sysids is None:
            self.input.accept = lambda _s, _c, msgid: msgid in wanted
        else:
            self.input.accept = lambda s, _c, msgid: msgid in wanted and s in sysids

    @property
    def skipped(self) -> int:
        """Frames not decoded because :meth:`only_parse` did not want them."""
        return self.input.counts["filtered"] if self.input is not None else 0

    def link_stats(self) -> dict[str, Any]:
        """What the link received and dropped (UDP: :data:`~sim.mavlink.protocol.udp_input.
        COUNT_KEYS`), for the flight's result."""
        out: dict[str, Any] = {"vehicle_signs": self.vehicle_signs, "signing": self.signing_key
                               is not None}  # fmt: skip
        if self.input is not None:
            inp = self.input
            out |= dict(inp.counts)
            out["locked_to"] = None if inp.peer is None else f"{inp.peer[0]}:{inp.peer[1]}"
            out["rcvbuf_bytes"] = inp.rcvbuf_bytes
        out["warnings"] = list(self.warnings)
        return out

    def warn(self, text: str) -> None:
        self.warnings.append(text)
        if self.on_warning is not None:
            self.on_warning(text)

    def _foreign(self, addr: tuple[str, int], sysid: int, compid: int) -> None:
        peer = self.input.peer if self.input is not None else None
        where = f"{peer[0]}:{peer[1]}" if peer else "?"
        self.warn(
            f"messages claiming vehicle sysid {sysid} (first from component {compid}) arrive "
            f"from {addr[0]}:{addr[1]}, not from the vehicle's {where}: dropped and counted "
            "(link.foreign_address); this warning is given once"
        )

    def _rejected_hint(self) -> str:
        c = self.input.counts if self.input is not None else {}
        if c.get("bad_signature"):
            return (
                f" {c['bad_signature']} signed frames were rejected: their signature does not "
                "match --signing-key (is it the vehicle's key?)"
            )
        if c.get("unsigned"):
            return (
                f" {c['unsigned']} unsigned frames were rejected: --signing-key was given but "
                "the vehicle does not sign (drop the key, or set it up on the vehicle)"
            )
        return ""

    def check_heard(self, tries: int = 3, timeout_s: float = 1.0) -> None:
        """Does the vehicle answer us? MAV_CMD_REQUEST_MESSAGE(AUTOPILOT_VERSION), up to
        ``tries`` times; LinkError (naming --signing-key when the vehicle signs and we do
        not) if it never ACKs."""
        with contextlib.suppress(CommandRefused):  # a refusal is an answer: it hears us
            self.checked(
                mavlink.MAV_CMD_REQUEST_MESSAGE,
                float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
                what="AUTOPILOT_VERSION",
                timeout_s=timeout_s,
                tries=tries,
            )

    def send_velocity(self, north_m_s: float, east_m_s: float, *args: Any, **kw: Any) -> None:
        """:meth:`MavClient.send_velocity`, noted for the following check
        (:meth:`_watch_following`)."""
        super().send_velocity(north_m_s, east_m_s, *args, **kw)
        self.note_setpoint(north_m_s, east_m_s)

    def note_setpoint(self, north_m_s: float, east_m_s: float) -> None:
        """Record a horizontal velocity setpoint just sent, however it was encoded (the
        autopilot drivers send their own SET_POSITION_TARGET_LOCAL_NED), for
        :meth:`_watch_following`."""
        self._commanded = (math.hypot(north_m_s, east_m_s), time.monotonic())

    def _watch_following(self, _conn: object, msg: Message) -> None:
        """Warn once when the vehicle evidently ignores our setpoints: for
        :data:`FOLLOW_WINDOW_S` of its time, setpoints of at least :data:`FOLLOW_MIN_SPEED`
        stream while its GLOBAL_POSITION_INT ground speed stays under
        :data:`FOLLOW_MAX_SPEED` (a vehicle that drops them, e.g. unsigned ones, holds)."""
        if (
            self._ignored_warned
            or msg.get_type() != "GLOBAL_POSITION_INT"
            or msg.get_srcSystem() != self.vehicle_sysid
            or msg.get_srcComponent() != self.vehicle_compid
        ):
            return
        t, cmd = msg.time_boot_ms * 1e-3, self._commanded
        speed = math.hypot(msg.vx, msg.vy) * 0.01
        streaming = cmd is not None and time.monotonic() - cmd[1] < STREAM_FRESH_WALL_S
        if not (streaming and cmd[0] >= FOLLOW_MIN_SPEED and speed < FOLLOW_MAX_SPEED):
            self._ignored_since = None
            return
        if self._ignored_since is None or t < self._ignored_since:
            self._ignored_since = t
        if t - self._ignored_since >= FOLLOW_WINDOW_S:
            self._ignored_warned = True
            hint = "; " + SIGNING_HINT if self.vehicle_signs and self.signing_key is None else ""
            self.warn(
                f"vehicle {self.vehicle_sysid} does not follow our setpoints: for "
                f"{FOLLOW_WINDOW_S:g} s of its time we commanded {FOLLOW_MIN_SPEED:g} m/s or "
                f"more and it moved at under {FOLLOW_MAX_SPEED:g} m/s (is it in "
                f"GUIDED/OFFBOARD, and does it accept our messages?){hint}"
            )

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
                    hint = ""
                    if self.vehicle_signs and self.signing_key is None:
                        hint = (
                            ": the vehicle signs its messages and evidently drops our "
                            "unsigned ones; " + SIGNING_HINT
                        )
                    raise LinkError(
                        f"no COMMAND_ACK for {command_name(command)} from vehicle "
                        f"{self.vehicle_sysid} on {self.device} ({tries} tries, "
                        f"{timeout_s:g} s each){hint}"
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
