"""What a flight is given and what it gives back: :class:`FlightConfig` (``mavtrack fly``'s
flags, one to one), the live :class:`Status`, the :class:`FlightResult`, and
:class:`FlightError` for a flight that cannot start or go on."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from mavtrack.fly.autopilots import EXIT_MODES
from mavtrack.fly.failsafe import Counters, Event, FailsafeConfig
from mavtrack.fly.setpoints import SafetyLimits
from sim.mavlink.protocol.geo import GeoPoint
from sim.tracking import ObservationScales, RewardParams


class FlightError(RuntimeError):
    """The flight cannot start or go on (refused command, no home, takeoff timeout)."""


@dataclass
class FlightConfig:
    """Everything the loop needs; ``mavtrack fly`` flags map one to one."""

    steps: int | None = None
    """Decision steps to fly (400 with ``--sim``); None: until stopped."""
    takeoff: bool = False
    altitude_m: float = 50.0
    origin: GeoPoint | None = None
    """Arena origin; None: the vehicle's HOME_POSITION."""
    target_sysid: int = 2
    speedup: float = 1.0
    stream_hz: float = 20.0
    telemetry_hz: float = 10.0
    """Asked of the vehicle for GLOBAL_POSITION_INT and ATTITUDE (SET_MESSAGE_INTERVAL)."""
    scales: ObservationScales = ObservationScales()
    reward_params: RewardParams = RewardParams()
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)
    exit_mode: str = "auto"
    """How the flight ends (``--exit-mode``): ``auto`` is BRAKE on ArduPilot, HOLD on
    PX4, both holding height whatever the throttle stick (:mod:`mavtrack.fly.autopilots`)."""
    course_speed_m_s: float = 1.0
    """Eq. 4's heading is the course over ground above this ground speed, the nose below."""
    takeoff_timeout_s: float | None = None
    """Vehicle seconds for the climb; default altitude / 1 m/s + 30 s."""
    pilot_timeout_s: float | None = None
    """Without ``--takeoff``: vehicle seconds to wait for the pilot; None waits forever."""
    status_period_s: float = 0.25
    """Wall seconds between status callbacks."""

    @property
    def decision_period_s(self) -> float:
        return self.scales.limits.dt

    def __post_init__(self) -> None:
        if self.steps is not None and self.steps < 1:
            raise ValueError("steps must be >= 1")
        if not 0 < self.altitude_m <= 10_000:
            raise ValueError("altitude must be in (0, 10000] m")
        if not 2.0 < self.stream_hz <= 100.0:
            raise ValueError("stream rate must be in (2, 100] Hz (PX4 needs > 2 Hz)")
        if not 0.5 <= self.telemetry_hz <= 50.0:
            raise ValueError("telemetry rate must be in [0.5, 50] Hz")
        if not self.speedup > 0:
            raise ValueError("speedup must be positive")
        if self.exit_mode not in EXIT_MODES:
            raise ValueError(f"exit mode must be one of {', '.join(EXIT_MODES)}")
        if not self.course_speed_m_s >= 0:
            raise ValueError("course speed threshold must be >= 0")

    @property
    def land_on_exit(self) -> bool:
        return self.exit_mode == "land"


@dataclass
class Status:
    """What the live status line shows."""

    phase: str
    t_s: float
    step: int
    steps: int | None
    mode: str
    armed: bool
    failsafe: str
    distance_m: float | None
    decision_hz: float
    stream_hz: float
    alt_m: float | None


@dataclass
class FlightResult:
    """A flight's outcome: the decision-step record, events, counters, exit code."""

    exit_code: int
    reason: str
    autopilot: str
    frame: dict[str, Any]
    distances: list[float] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    terms: dict[str, list[float]] = field(default_factory=dict)
    uav: list[list[float]] = field(default_factory=list)
    target: list[list[float]] = field(default_factory=list)
    actions: list[list[float]] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    counters: Counters = field(default_factory=Counters)
    vehicle_time_s: float = 0.0
    """Vehicle seconds tracked: t_0 to the end of the last decision step."""
    wall_time_s: float = 0.0
    takeoff_wall_s: float | None = None
    decision_latency_ms: list[float] = field(default_factory=list)
    """Per decision: wall ms from the loop pass that decides to its setpoint sent
    (observation, policy, setpoint, send)."""
    decision_due_latency_ms: list[float] = field(default_factory=list)
    """Per decision: wall ms from its due time t_k (on the vehicle clock) to its setpoint
    sent: wake-up, input parsing, observation, policy, setpoint, send."""
    decision_sends: list[tuple[float, float]] = field(default_factory=list)
    """Per decision sent: (t_k vehicle s, wall clock just before its send)."""
    sim_summary: str | None = None
    """``--sim``: the simulator's exit line."""
    link: dict[str, Any] = field(default_factory=dict)
    """What the link received and dropped (:meth:`CompanionLink.link_stats`)."""
    telemetry: dict[str, Any] = field(default_factory=dict)
    """The rate watchdog's view at the end: asked and received Hz, re-asserts; and
    ``tracking_gpi_hz``, vehicle GLOBAL_POSITION_INT received per tracked second."""
    exit_mode: str | None = None
    """The mode the flight ended in (or ``GUIDED``: left in it on zero velocity)."""
    vehicle_speed_cap_m_s: float | None = None
    """The vehicle's own speed limit read at start (PX4 MPC_XY_VEL_MAX), if any."""
