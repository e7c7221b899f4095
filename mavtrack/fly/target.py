"""The target as MAVLink reports it, AP_Follow style.

Fixes come from GLOBAL_POSITION_INT or FOLLOW_TARGET of the target's system
(``--target-sysid``, default 2, any component). As in ArduPilot's ``AP_Follow``:

- once a FOLLOW_TARGET with a position (est_capabilities bit 0) has been seen,
  GLOBAL_POSITION_INT of that system is ignored;
- fixes at lat = lon = 0 are dropped;
- each fix is stamped with the vehicle time it *arrived* (the target's own clock is
  another device's), and at a decision it is projected forward by its velocity,
  p + v (t - t_fix) (AP_Follow adds a jerk-limited acceleration term; our targets report
  none);
- it is lost after ``timeout_s`` (3 s, ``AP_FOLLOW_TIMEOUT_MS``) without a fix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavtrack.fly.state import ArenaFrame

TARGET_TIMEOUT_S = 3.0
FOLLOW_TARGET_POS = 1
"""est_capabilities bit 0: the message carries a position."""
FOLLOW_TARGET_VEL = 2


@dataclass
class TargetFix:
    t_s: float
    x: float
    y: float
    vn: float
    ve: float
    source: str


class TargetTracker:
    """The latest target fix and its forward projection (module docstring)."""

    def __init__(self, frame: ArenaFrame, sysid: int = 2, timeout_s: float = TARGET_TIMEOUT_S):
        self.frame = frame
        self.sysid = sysid
        self.timeout_s = timeout_s
        self.fix: TargetFix | None = None
        self.seen_follow_target = False
        self.fixes = 0

    def on_message(self, msg, t_s: float) -> TargetFix | None:
        """Take a message from the target's system; the new fix, if it was one."""
        kind = msg.get_type()
        if kind == "FOLLOW_TARGET":
            if not msg.est_capabilities & FOLLOW_TARGET_POS:
                return None
            self.seen_follow_target = True
            has_vel = msg.est_capabilities & FOLLOW_TARGET_VEL
            vn, ve = (msg.vel[0], msg.vel[1]) if has_vel else (0.0, 0.0)
            return self._take(msg.lat, msg.lon, float(vn), float(ve), t_s, kind)
        if kind == "GLOBAL_POSITION_INT" and not self.seen_follow_target:
            return self._take(msg.lat, msg.lon, msg.vx / 100.0, msg.vy / 100.0, t_s, kind)
        return None

    def _take(self, lat: int, lon: int, vn: float, ve: float, t_s: float, source: str):
        if lat == 0 and lon == 0:
            return None
        if not (math.isfinite(vn) and math.isfinite(ve)):
            vn = ve = 0.0
        x, y = self.frame.xy(lat, lon)
        self.fix = TargetFix(t_s, x, y, vn, ve, source)
        self.fixes += 1
        return self.fix

    def age_s(self, t_s: float) -> float:
        return math.inf if self.fix is None else t_s - self.fix.t_s

    def lost(self, t_s: float) -> bool:
        return self.age_s(t_s) > self.timeout_s

    def position_at(self, t_s: float) -> np.ndarray:
        """``[x, y, heading, speed]`` projected to ``t_s`` (heading, speed from the velocity)."""
        f = self.fix
        assert f is not None, "no target fix yet"
        dt = max(t_s - f.t_s, 0.0)
        return np.array(
            [f.x + f.ve * dt, f.y + f.vn * dt, math.atan2(f.ve, f.vn), math.hypot(f.vn, f.ve)]
        )
