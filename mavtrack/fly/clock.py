"""Vehicle time: every timer of the controller runs on it.

The vehicle stamps its telemetry with ``time_boot_ms``. Between two stamped messages the
controller interpolates by wall time times the known speedup (1 on a real vehicle, K for
``mavtrack sim --speedup K``), so decisions, the setpoint stream and the failsafe timers
mean the same vehicle seconds at any speedup. When telemetry stops, the estimate keeps
running on the wall clock, which is what lets a stale-telemetry timer fire at all.

Each stamp re-anchors the estimate, also when it is a little behind (a simulator that
falls behind its nominal speedup on a loaded machine): the age of the newest telemetry
is then the wall time since it arrived times the speedup, never the vehicle's lag
accumulated. So the estimate may step back by that lag; nothing in the controller needs
it to be monotonic.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class VehicleClock:
    """Estimated vehicle time, anchored on telemetry stamps (module docstring)."""

    def __init__(self, speedup: float = 1.0, wall: Callable[[], float] = time.monotonic) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be positive, got {speedup}")
        self.speedup = float(speedup)
        self.wall = wall
        self._anchor_vehicle_s: float | None = None
        self._anchor_wall_s = wall()
        self.stamps = 0

    @property
    def anchored(self) -> bool:
        return self._anchor_vehicle_s is not None

    def observe(self, time_boot_ms: int) -> bool:
        """A telemetry stamp from the vehicle, received now; True for the first one."""
        first = self._anchor_vehicle_s is None
        self._anchor_vehicle_s, self._anchor_wall_s = time_boot_ms * 1e-3, self.wall()
        self.stamps += 1
        return first

    def now(self) -> float:
        """Vehicle seconds now: the last stamp plus the wall time since, times the speedup."""
        base = 0.0 if self._anchor_vehicle_s is None else self._anchor_vehicle_s
        return base + (self.wall() - self._anchor_wall_s) * self.speedup

    def wall_until(self, vehicle_s: float) -> float:
        """Wall seconds until the estimate reaches ``vehicle_s`` (0 if already past)."""
        return max(0.0, (vehicle_s - self.now()) / self.speedup)
