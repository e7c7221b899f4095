"""Parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET over a small
set of real parameters (each changes the simulation when set).

All values travel as MAV_PARAM_TYPE_REAL32. A PARAM_SET that is out of range, non-finite
or for a read-only parameter is answered with the unchanged value, as ArduPilot does; a
name that does not exist gets no answer.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from sim.mavlink.events import EventLog
from sim.mavlink.protocol.dialect import MAVLink, mavlink


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (<= 16 chars), default, range, unit and what it does."""

    name: str
    default: float
    min: float
    max: float
    unit: str
    description: str
    read_only: bool = False

    def __post_init__(self) -> None:
        if len(self.name) > 16:
            raise ValueError(f"parameter name {self.name!r} is longer than 16 characters")


class ParamTable:
    """Values by name, in a fixed order (the PARAM_VALUE index), with change callbacks."""

    def __init__(self, specs: list[ParamSpec]) -> None:
        self.specs = {s.name: s for s in specs}
        self.order = [s.name for s in specs]
        self.values = {s.name: float(s.default) for s in specs}
        self.on_change: list[Callable[[str, float], None]] = []

    def __len__(self) -> int:
        return len(self.order)

    def get(self, name: str) -> float:
        return self.values[name]

    def set(self, name: str, value: float) -> bool:
        """Set ``name`` if the value is allowed; True when it changed or was equal."""
        spec = self.specs.get(name)
        if spec is None or spec.read_only or not math.isfinite(value):
            return False
        if not spec.min <= value <= spec.max:
            return False
        try:  # a callback may refuse a value that is in range but inconsistent
            for callback in self.on_change:
                callback(name, float(value))
        except ValueError:
            return False
        self.values[name] = float(value)
        return True


def _name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return raw.rstrip("\x00").strip()


class ParamService:
    """Answers the parameter protocol from a :class:`ParamTable`."""

    def __init__(self, mav: MAVLink, table: ParamTable, events: EventLog) -> None:
        self.mav = mav
        self.table = table
        self.events = events

    def send_value(self, name: str) -> None:
        self.mav.send(
            self.mav.param_value_encode(
                name.encode("ascii"),
                self.table.get(name),
                mavlink.MAV_PARAM_TYPE_REAL32,
                len(self.table),
                self.table.order.index(name),
            )
        )

    def handle(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for name in self.table.order:
                self.send_value(name)
        elif kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if msg.param_index >= len(self.table):
                    self.events.note("param_unknown", f"index {msg.param_index}")
                    return
                name = self.table.order[msg.param_index]
            else:
                name = _name(msg.param_id)
            if name not in self.table.specs:
                self.events.note("param_unknown", repr(name))
                return
            self.send_value(name)
        elif kind == "PARAM_SET":
            name = _name(msg.param_id)
            if name not in self.table.specs:
                self.events.note("param_unknown", f"PARAM_SET {name!r}")
                return
            old = self.table.get(name)
            if self.table.set(name, float(msg.param_value)):
                self.events.logger.info("param %s = %g (was %g)", name, self.table.get(name), old)
            else:
                spec = self.table.specs[name]
                self.events.note(
                    "param_rejected",
                    f"{name} = {msg.param_value!r} (range {spec.min:g}..{spec.max:g})",
                )
            self.send_value(name)
