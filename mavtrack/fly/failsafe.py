"""The controller's failsafes: what each watches, when it fires, and what it does.

All timers are in vehicle time (:mod:`mavtrack.fly.clock`), so they behave the same at
any ``--speedup``. Checked every loop pass, highest priority first:

- heartbeat lost: no vehicle HEARTBEAT for ``heartbeat_timeout_s`` (3 s, MAVSDK's):
  stop commanding; exit 3 after ``heartbeat_grace_s`` (10 s) without one.
- pilot override: the mode leaves GUIDED (ArduPilot) / OFFBOARD (PX4): stop sending
  setpoints at once; end (exit 4), or with ``resume_on_guided`` resume when it is back.
- telemetry stale: no vehicle GLOBAL_POSITION_INT for ``telemetry_timeout_s`` (1 s):
  zero-velocity setpoint until it is fresh again.
- target lost: no target fix for ``target_timeout_s`` (3 s, AP_Follow's): hover; after
  ``lost_hold_s`` (10 s) more, the exit mode (BRAKE / HOLD) and end (exit 5).
- a policy output that is NaN, infinite or outside [-1, 1]: never sent, the step holds
  (zero velocity), counted.
- Ctrl-C / SIGTERM: zero velocity, then the exit mode (BRAKE / HOLD by default), exit 0.

The table with measured reaction times is in ``docs/fly.md``.

Neither ArduPilot's nor PX4's own follow mode aborts on a lost target (they hover
forever, ArduPilot #15296), hence the hold after ``lost_hold_s``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum


class Failsafe(StrEnum):
    """The controller's state as the status line and the report name it."""

    OK = "ok"
    HEARTBEAT_LOST = "heartbeat-lost"
    OVERRIDE = "pilot-override"
    TELEMETRY_STALE = "telemetry-stale"
    TARGET_LOST = "target-lost"

    @property
    def commanding(self) -> bool:
        """Whether setpoints are sent in this state."""
        return self not in (Failsafe.HEARTBEAT_LOST, Failsafe.OVERRIDE)


EXIT_OK = 0
EXIT_ERROR = 1
EXIT_HEARTBEAT_LOST = 3
EXIT_OVERRIDE = 4
EXIT_TARGET_LOST = 5


@dataclass(frozen=True)
class FailsafeConfig:
    telemetry_timeout_s: float = 1.0
    target_timeout_s: float = 3.0
    lost_hold_s: float = 10.0
    heartbeat_timeout_s: float = 3.0
    heartbeat_grace_s: float = 10.0
    resume_on_guided: bool = False

    def __post_init__(self) -> None:
        for name in ("telemetry_timeout_s", "target_timeout_s", "heartbeat_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")
        if self.lost_hold_s < 0:
            raise ValueError("lost_hold_s must be >= 0")
        if self.heartbeat_grace_s < self.heartbeat_timeout_s:
            raise ValueError("heartbeat_grace_s must be >= heartbeat_timeout_s")


@dataclass(frozen=True)
class Inputs:
    """What the failsafes look at, as ages in vehicle seconds."""

    heartbeat_age_s: float
    telemetry_age_s: float
    target_age_s: float
    in_offboard_mode: bool


def assess(inp: Inputs, cfg: FailsafeConfig) -> Failsafe:
    """The highest-priority failsafe that holds now (module docstring)."""
    if inp.heartbeat_age_s > cfg.heartbeat_timeout_s:
        return Failsafe.HEARTBEAT_LOST
    if not inp.in_offboard_mode:
        return Failsafe.OVERRIDE
    if inp.telemetry_age_s > cfg.telemetry_timeout_s:
        return Failsafe.TELEMETRY_STALE
    if inp.target_age_s > cfg.target_timeout_s:
        return Failsafe.TARGET_LOST
    return Failsafe.OK


@dataclass
class Event:
    """Something the controller did or saw, with both clocks."""

    t_s: float
    """Vehicle time."""
    wall_s: float
    """Wall seconds since the controller started."""
    kind: str
    text: str
    level: str = "INFO"

    def as_dict(self) -> dict:
        return {
            "t_s": round(self.t_s, 3),
            "wall_s": round(self.wall_s, 4),
            "kind": self.kind,
            "text": self.text,
            "level": self.level,
        }


@dataclass
class Counters:
    decisions: int = 0
    setpoints: int = 0
    invalid_actions: int = 0
    fence_holds: int = 0
    speed_capped: int = 0
    late_decisions: int = 0
    missed_stream_slots: int = 0
    max_setpoint_gap_s: float = 0.0
    """Longest vehicle-time gap between two setpoints while tracking and commanding."""
    failsafe_entries: dict[str, int] = field(default_factory=dict)
