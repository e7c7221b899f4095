"""Simulation clocks, injected into the server so that no logic reads wall time.

All clocks count simulated seconds from 0. The server asks :meth:`Clock.sim_time` how far
simulated time may advance now, and :meth:`Clock.wall_wait_s` how long to block in
``select`` before the next physics tick is due.

- :class:`RealTimeClock`: simulated time = ``speedup`` x elapsed wall time (1 = real time).
- :class:`FastClock`: as fast as the CPU allows; time is whatever has been simulated.
- :class:`LockstepClock`: advances only when the controller asks (see ``docs/sim.md``).
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable


class Clock(ABC):
    """Interface: how far simulated time may advance, and how long to wait for it."""

    name = "clock"

    @abstractmethod
    def sim_time(self, simulated_s: float) -> float:
        """Simulated time the server may reach now, given it has simulated ``simulated_s``."""

    @abstractmethod
    def wall_wait_s(self, next_tick_s: float, simulated_s: float) -> float | None:
        """Wall seconds to wait before ``next_tick_s`` is due; None waits for input."""

    def start(self) -> None:
        """Simulated time 0 is now (the server's loop starts): a real-time clock created
        earlier would otherwise begin behind, with a backlog of ticks to catch up."""
        return None

    def describe(self) -> str:
        return self.name


class RealTimeClock(Clock):
    """Simulated time runs ``speedup`` times faster than the injected wall clock."""

    name = "realtime"

    def __init__(self, speedup: float = 1.0, wall: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup must be a positive number, got {speedup}")
        self.speedup = float(speedup)
        self._wall = wall
        self._wall0 = wall()

    def start(self) -> None:
        self._wall0 = self._wall()

    def sim_time(self, simulated_s: float) -> float:
        return (self._wall() - self._wall0) * self.speedup

    def wall_wait_s(self, next_tick_s: float, simulated_s: float) -> float | None:
        return max(0.0, next_tick_s / self.speedup - (self._wall() - self._wall0))

    def describe(self) -> str:
        return "real time" if self.speedup == 1.0 else f"{self.speedup:g}x real time"


class FastClock(Clock):
    """No pacing: the server simulates ``batch_s`` at a time, serving the link in between."""

    name = "fast"

    def __init__(self, batch_s: float = 0.1) -> None:
        if not batch_s > 0:
            raise ValueError("batch_s must be positive")
        self.batch_s = float(batch_s)

    def sim_time(self, simulated_s: float) -> float:
        return simulated_s + self.batch_s

    def wall_wait_s(self, next_tick_s: float, simulated_s: float) -> float | None:
        return 0.0

    def describe(self) -> str:
        return "as fast as possible"


class LockstepClock(Clock):
    """Time advances only by :meth:`request`, called when a STEP command arrives."""

    name = "lockstep"

    def __init__(self) -> None:
        self.allowed_s = 0.0

    def request(self, seconds: float) -> float:
        """Allow ``seconds`` more of simulated time; returns the new horizon."""
        self.allowed_s += seconds
        return self.allowed_s

    def sim_time(self, simulated_s: float) -> float:
        return self.allowed_s

    def wall_wait_s(self, next_tick_s: float, simulated_s: float) -> float | None:
        return 0.0 if next_tick_s <= self.allowed_s + 1e-9 else None

    def describe(self) -> str:
        return "lockstep (advances on MAV_CMD_USER_1 STEP)"


SPEEDUP_MAX_WORDS = ("max", "inf", "fast")
"""Words ``--speedup`` accepts for "as fast as the CPU allows" (:class:`FastClock`)."""


def parse_speedup(speedup: float | str) -> float:
    """A ``--speedup`` value as simulated seconds per wall second; ``max`` is ``math.inf``.

    Raises ``ValueError`` unless it is a positive finite number or one of
    :data:`SPEEDUP_MAX_WORDS`.
    """
    if isinstance(speedup, str):
        if speedup.strip().lower() in SPEEDUP_MAX_WORDS:
            return math.inf
        try:
            speedup = float(speedup)
        except ValueError:
            raise ValueError(f"--speedup must be a number or 'max', got {speedup!r}") from None
        if math.isinf(speedup):
            raise ValueError("--speedup must be a positive number or 'max'")
    if math.isinf(speedup) and speedup > 0:
        return math.inf
    if not speedup > 0 or math.isnan(speedup):
        raise ValueError("--speedup must be a positive number or 'max'")
    return float(speedup)


def make_clock(speedup: float | str = 1.0, lockstep: bool = False) -> Clock:
    """The clock for the CLI's ``--speedup`` (see :func:`parse_speedup`) and ``--lockstep``."""
    if lockstep:
        return LockstepClock()
    speedup = parse_speedup(speedup)
    if math.isinf(speedup):
        return FastClock()
    return RealTimeClock(speedup)
