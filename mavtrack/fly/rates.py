"""The telemetry-rate watchdog: the rates actually received, re-asserted when they fall.

A GCS can change what the vehicle sends behind the controller's back: ArduPilot's
``GCS_MAVLINK::handle_request_data_stream`` (``libraries/GCS_MAVLink/GCS_Common.cpp``)
calls ``initialise_message_intervals_for_stream``, so the REQUEST_DATA_STREAM(ALL, 4 Hz)
that MAVProxy sends every 15 s resets our 10 Hz GLOBAL_POSITION_INT and ATTITUDE to
4 Hz. The watchdog counts each wanted message over the last :data:`WINDOW_S` of vehicle
time; below :data:`LOW_FRACTION` of the asked rate it asks for it again
(MAV_CMD_SET_MESSAGE_INTERVAL, not waiting for the ACK) and says so once per message.
After :data:`MAX_QUICK_TRIES` re-asserts that did not bring the rate back it backs off
to one every :data:`SLOW_RETRY_S` (a link that cannot carry the rate is not flooded).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

WINDOW_S = 2.0
LOW_FRACTION = 0.7
HOLDOFF_S = 1.5
"""Vehicle seconds after a re-assert before the rate is judged again (the window refills)."""
MAX_QUICK_TRIES = 3
SLOW_RETRY_S = 10.0
START_GRACE_S = 2.0
"""Vehicle seconds after the first request before the rate is judged at all."""


@dataclass
class _Stream:
    name: str
    hz: float
    times: deque = field(default_factory=deque)
    next_check_t: float = 0.0
    tries_without_recovery: int = 0
    warned: bool = False
    reasserts: int = 0


class RateWatchdog:
    """Received rates of the wanted messages (module docstring)."""

    def __init__(self, wanted: dict[int, tuple[str, float]]) -> None:
        self.streams = {mid: _Stream(name, hz) for mid, (name, hz) in wanted.items()}
        self.started = False

    def start(self, now_s: float) -> None:
        """The rates were asked for at vehicle time ``now_s``."""
        self.started = True
        for s in self.streams.values():
            s.next_check_t = now_s + START_GRACE_S

    def on_message(self, msg_id: int, t_s: float) -> None:
        s = self.streams.get(msg_id)
        if s is not None:
            s.times.append(t_s)

    def hz(self, msg_id: int, now_s: float) -> float:
        """Received rate over the last window, Hz."""
        s = self.streams[msg_id]
        cut = now_s - WINDOW_S
        while s.times and s.times[0] <= cut:
            s.times.popleft()
        return len(s.times) / WINDOW_S

    def due(self, now_s: float) -> list[tuple[int, float, bool]]:
        """(msg id, measured Hz, first time low) of each message to ask for again now."""
        out = []
        if not self.started:
            return out
        for mid, s in self.streams.items():
            if now_s < s.next_check_t:
                continue
            measured = self.hz(mid, now_s)
            if measured >= LOW_FRACTION * s.hz:
                s.tries_without_recovery = 0
                continue
            s.tries_without_recovery += 1
            s.reasserts += 1
            quick = s.tries_without_recovery <= MAX_QUICK_TRIES
            s.next_check_t = now_s + (HOLDOFF_S if quick else SLOW_RETRY_S)
            out.append((mid, measured, not s.warned))
            s.warned = True
        return out

    def summary(self, now_s: float) -> dict[str, dict[str, float]]:
        return {
            s.name: {"asked_hz": s.hz, "received_hz": self.hz(mid, now_s), "reasserts": s.reasserts}
            for mid, s in self.streams.items()
        }


class EventRate:
    """Events per vehicle second over the last ``window_s``."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self.times: list[float] = []

    def add(self, t_s: float) -> None:
        self.times.append(t_s)

    def hz(self, now_s: float) -> float:
        cut = now_s - self.window_s
        while self.times and self.times[0] < cut:
            self.times.pop(0)
        return len(self.times) / self.window_s
