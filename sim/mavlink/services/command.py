"""Command protocol: COMMAND_LONG and COMMAND_INT in, one COMMAND_ACK out for each.

Handlers are registered per MAV_CMD by the other services and the server; a command with
no handler is ACKed MAV_RESULT_UNSUPPORTED. The ACK echoes the requester's system and
component ids (MAVSDK and MAVProxy drop ACKs addressed elsewhere).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from sim.mavlink.events import EventLog
from sim.mavlink.protocol.dialect import MAVLink, command_name, mavlink, result_name


@dataclass(frozen=True)
class CommandRequest:
    """A command from either message, with params 1-7 as floats (COMMAND_INT's x, y as-is)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    src_system: int
    src_component: int
    is_int: bool = False
    frame: int = 0

    def param(self, i: int) -> float:
        """Param ``i`` (1-based)."""
        return self.params[i - 1]


@dataclass(frozen=True)
class CommandReply:
    result: int
    result_param2: int = 0


ALREADY_ACKED = CommandReply(-1)
"""A handler's reply when it sent the ACK itself (before a requested message)."""

Handler = Callable[[CommandRequest], CommandReply | int]


class CommandService:
    """Dispatches commands to handlers and ACKs every one."""

    def __init__(self, mav: MAVLink, events: EventLog) -> None:
        self.mav = mav
        self.events = events
        self.handlers: dict[int, Handler] = {}

    def register(self, command: int, handler: Handler) -> None:
        self.handlers[command] = handler

    @staticmethod
    def request_from(msg: mavlink.MAVLink_message) -> CommandRequest:
        if msg.get_type() == "COMMAND_INT":
            params = (
                msg.param1,
                msg.param2,
                msg.param3,
                msg.param4,
                float(msg.x),
                float(msg.y),
                msg.z,
            )
            return CommandRequest(
                msg.command, params, msg.get_srcSystem(), msg.get_srcComponent(), True, msg.frame
            )
        params = (
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.param5,
            msg.param6,
            msg.param7,
        )
        return CommandRequest(msg.command, params, msg.get_srcSystem(), msg.get_srcComponent())

    def handle(self, msg: mavlink.MAVLink_message) -> CommandReply:
        """Run the command's handler and send its COMMAND_ACK."""
        req = self.request_from(msg)
        handler = self.handlers.get(req.command)
        if handler is None:
            reply = CommandReply(mavlink.MAV_RESULT_UNSUPPORTED)
        else:
            try:
                out = handler(req)
            except Exception as exc:  # a handler bug must not take the link down
                self.events.note("command_error", f"{command_name(req.command)}: {exc!r}")
                out = mavlink.MAV_RESULT_FAILED
            reply = out if isinstance(out, CommandReply) else CommandReply(int(out))
        if reply.result >= 0:
            self.ack(req.command, reply, req.src_system, req.src_component)
        else:
            reply = CommandReply(mavlink.MAV_RESULT_ACCEPTED)
        if req.command == mavlink.MAV_CMD_USER_1 and reply.result == mavlink.MAV_RESULT_ACCEPTED:
            self.events.count("steps")  # lockstep STEPs are routine traffic
            return reply
        text = f"{command_name(req.command)}{_fmt(req.params)} -> {result_name(reply.result)}"
        if reply.result == mavlink.MAV_RESULT_ACCEPTED:
            self.events.count("commands_accepted")
            self.events.logger.info("command %s", text)
        else:  # refused commands are counted by result, and rate-limited in the log
            self.events.note(f"command_{result_name(reply.result).lower()}", text, logging.INFO)
        return reply

    def ack(self, command: int, reply: CommandReply, system: int, component: int) -> None:
        self.mav.send(
            self.mav.command_ack_encode(
                command, reply.result, 0, reply.result_param2, system, component
            )
        )


def _fmt(params: tuple[float, ...]) -> str:
    shown = [f"{p:g}" for p in params]
    while shown and shown[-1] in ("0", "-0"):
        shown.pop()
    return "(" + ", ".join(shown) + ")" if shown else ""


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)
