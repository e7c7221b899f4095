"""Vehicle time: every timer of the controller runs on it.

The vehicle stamps its telemetry with ``time_boot_ms``. Between two stamped messages the
controller interpolates by wall time times the known speedup (1 on a real vehicle, K for
``mavtrack sim --speedup K``), so decisions, the setpoint stream and the failsafe timers
mean the same vehicle seconds at any speedup. When telemetry stops, the estimate keeps
running on the wall clock, which is what lets a stale-telemetry timer fire at all.

A stamp ahead of the estimate re-anchors it. So does one far behind (more than
:data:`LATE_WALL_S` of wall time, times the speedup: a simulator that falls behind its
nominal speedup on a loaded machine, a rebooted vehicle): the age of the newest telemetry
is then the wall time since it arrived times the speedup, never the vehicle's lag
accumulated, and the estimate steps back by that lag (nothing in the controller needs it
to be monotonic). A stamp only a little behind was delivered late (the vehicle sent it
late, the link or this process were slow): it pulls the estimate back by
:data:`LATE_PULL` of its lag only. Without that, each telemetry message's delivery delay,
times the speedup, would shift the setpoint stream's schedule: at 20x, 1 ms of wall delay
is 20 ms of vehicle time (``tools/bench_fly.py`` measured it, ``docs/fly.md``).
"""

from __future__ import annotations

import time
from collections.abc import Callable

LATE_WALL_S = 0.002
"""A stamp up to this much wall time behind the estimate (times the speedup in vehicle
time) counts as delivered late and does not re-anchor it."""
LATE_PULL = 0.1
"""Fraction of a late stamp's lag the estimate is pulled back by."""


class VehicleClock:
    """Estimated vehicle time, anchored on telemetry stamps (module docstring)."""

    def __init__(
        self,
        speedup: float = 1.0,
        wall: Callable[[], float] = time.monotonic,
        late_wall_s: float = LATE_WALL_S,
    ) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be positive, got {speedup}")
        if not late_wall_s >= 0:
            raise ValueError(f"late_wall_s must be >= 0, got {late_wall_s}")
        self.speedup = float(speedup)
        self.wall = wall
        self.late_s = late_wall_s * self.speedup
        """Vehicle seconds: a stamp at most this far behind the estimate arrived late."""
        self._anchor_vehicle_s: float | None = None
        self._anchor_wall_s = wall()
        self.stamps = 0
        self.late_stamps = 0

    @property
    def anchored(self) -> bool:
        return self._anchor_vehicle_s is not None

    def observe(self, time_boot_ms: int) -> bool:
        """A telemetry stamp from the vehicle, received now; True for the first one."""
        first = self._anchor_vehicle_s is None
        stamp, wall = time_boot_ms * 1e-3, self.wall()
        self.stamps += 1
        if not first:
            behind = self._anchor_vehicle_s + (wall - self._anchor_wall_s) * self.speedup - stamp
            if 0.0 < behind <= self.late_s:
                # Late, not slow: keep the estimate, and only pull it back by a fraction,
                # which follows a vehicle a little slower than its speedup.
                self._anchor_vehicle_s -= LATE_PULL * behind
                self.late_stamps += 1
                return False
        self._anchor_vehicle_s, self._anchor_wall_s = stamp, wall
        return first

    def now(self) -> float:
        """Vehicle seconds now: the last stamp plus the wall time since, times the speedup."""
        base = 0.0 if self._anchor_vehicle_s is None else self._anchor_vehicle_s
        return base + (self.wall() - self._anchor_wall_s) * self.speedup

    def wall_until(self, vehicle_s: float) -> float:
        """Wall seconds until the estimate reaches ``vehicle_s`` (0 if already past)."""
        return max(0.0, (vehicle_s - self.now()) / self.speedup)
