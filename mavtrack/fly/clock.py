"""Vehicle time: every timer of the controller runs on it.

The vehicle stamps its telemetry with ``time_boot_ms``. Between two stamped messages the
controller interpolates by wall time times the known speedup (1 on a real vehicle, K for
``mavtrack sim --speedup K``), so decisions, the setpoint stream and the failsafe timers
mean the same vehicle seconds at any speedup. When telemetry stops, the estimate keeps
running on the wall clock, which is what lets a stale-telemetry timer fire at all.
"""

from __future__ import annotations

import time
from collections.abc import Callable

REBOOT_JUMP_S = 5.0
"""A stamp this far behind the estimate means the vehicle rebooted: re-anchor there."""


class VehicleClock:
    """Estimated vehicle time, anchored on telemetry stamps (module docstring)."""

    def __init__(self, speedup: float = 1.0, wall: Callable[[], float] = time.monotonic) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be positive, got {speedup}")
        self.speedup = float(speedup)
        self.wall = wall
        self._anchor_vehicle_s: float | None = None
        self._anchor_wall_s = wall()
        self._last_s = 0.0
        self.stamps = 0

    @property
    def anchored(self) -> bool:
        return self._anchor_vehicle_s is not None

    def observe(self, time_boot_ms: int) -> None:
        """A telemetry stamp from the vehicle, received now."""
        stamp_s = time_boot_ms * 1e-3
        now_wall = self.wall()
        if self._anchor_vehicle_s is not None and stamp_s < self._last_s - REBOOT_JUMP_S:
            self._last_s = stamp_s  # reboot: time starts again
        self._anchor_vehicle_s, self._anchor_wall_s = stamp_s, now_wall
        self.stamps += 1

    def now(self) -> float:
        """Vehicle seconds now; never decreases (between reboots)."""
        base = 0.0 if self._anchor_vehicle_s is None else self._anchor_vehicle_s
        est = base + (self.wall() - self._anchor_wall_s) * self.speedup
        self._last_s = max(self._last_s, est)
        return self._last_s

    def wall_until(self, vehicle_s: float) -> float:
        """Wall seconds until the estimate reaches ``vehicle_s`` (0 if already past)."""
        return max(0.0, (vehicle_s - self.now()) / self.speedup)
