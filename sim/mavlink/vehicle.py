"""The simulated copter: Eq. 1 in the horizontal plane at the physics rate, fixed altitude.

No MAVLink here: the services translate messages into calls on :class:`Vehicle`, and the
vehicle's state into telemetry.

Horizontal motion is the Eq. 1 body of :mod:`sim.dynamics` (x east, y north, heading
clockwise from north = MAVLink yaw, speed along the heading), integrated by
:func:`sim.dynamics.kinematics_step` with ``dt = 1 / physics_rate``. Each tick the
controller turns the velocity/yaw setpoint into the Eq. 1 controls by slewing at the
limits (time-optimal tracking)::

    omega = clip(wrap(heading_ref - heading) / dt, -turn_rate_max, turn_rate_max)
    n     = clip((speed_ref - speed) / dt, -accel_max, accel_max)

so |accel| <= 2 m/s^2, v <= 20 m/s and |yaw rate| <= 3 rad/s, as in Eq. 1. Altitude is
not part of Eq. 1: the vehicle climbs at WPNAV_SPEED_UP to the takeoff altitude, holds it,
and descends at WPNAV_SPEED_DN / LAND_SPEED when landing.

Which modes exist, what each does and what the autopilot does by itself come from its
:class:`~sim.mavlink.persona.Persona` (ArduPilot Copter or PX4); the model flies the
mode's :class:`~sim.mavlink.persona.Behaviour`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from sim.dynamics import HEADING, SPEED, UAV_LIMITS, Limits, X, Y, kinematics_step, wrap_angle
from sim.mavlink.persona import ARDUPILOT, Behaviour, Persona, Result

__all__ = ["LandedState", "Result", "Vehicle", "VehicleParams", "VelocityTarget"]

GRAVITY_M_S2 = 9.80665
FORCE_DISARM_MAGIC = 21196.0
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm in flight (ArduPilot)."""


class LandedState(IntEnum):
    """MAV_LANDED_STATE values reported in EXTENDED_SYS_STATE."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass
class VehicleParams:
    """Tunable vehicle behaviour; the param service writes these (names in ``docs/sim.md``)."""

    limits: Limits = UAV_LIMITS
    """Eq. 1 limits: speed_max (m/s), accel_max (m/s^2), turn_rate_max (rad/s)."""
    guid_timeout_s: float = 3.0
    """GUID_TIMEOUT: brake to a stop when no setpoint arrived for this long."""
    climb_m_s: float = 2.5
    """WPNAV_SPEED_UP, takeoff climb rate."""
    descent_m_s: float = 1.5
    """WPNAV_SPEED_DN, landing descent rate above ``land_slow_alt_m``."""
    land_m_s: float = 0.5
    """LAND_SPEED, final descent rate."""
    land_slow_alt_m: float = 10.0
    """Below this altitude the descent slows to LAND_SPEED."""
    rtl_speed_m_s: float = 10.0
    """RTL_SPEED, horizontal speed home."""
    offboard_loss_s: float = 1.0
    """PX4 COM_OF_LOSS_T: offboard loss after this long without a setpoint."""
    offboard_loss_action: float = 5.0
    """PX4 COM_OBL_RC_ACT: the mode offboard loss switches to (persona table)."""
    takeoff_alt_m: float = 2.5
    """PX4 MIS_TAKEOFF_ALT: default and minimum takeoff altitude above home."""


@dataclass(frozen=True)
class VelocityTarget:
    """A velocity setpoint resolved to the local frame (what GUIDED flies)."""

    north_m_s: float
    east_m_s: float
    yaw_rad: float | None = None
    """Absolute heading to turn to (MAVLink yaw, clockwise from north)."""
    yaw_rate_rad_s: float | None = None
    """Turn rate to hold; used when ``yaw_rad`` is None."""


class Vehicle:
    """One copter: arming, modes, takeoff/land, offboard velocity control, Eq. 1 motion."""

    def __init__(
        self,
        start: np.ndarray,
        params: VehicleParams | None = None,
        persona: Persona = ARDUPILOT,
    ) -> None:
        self.persona = persona
        self.params = params or VehicleParams(**persona.vehicle_defaults)
        self.state = np.array(start, dtype=np.float64).reshape(4)
        self.state[SPEED] = 0.0
        self.alt_m = 0.0
        """Altitude above home, m (up)."""
        self.climb_m_s = 0.0
        self.takeoff_alt_m = 0.0
        self.armed = False
        self.arming_refused = False
        """Fault injection: every arm request is refused (pre-arm checks failing)."""
        self.mode = persona.mode(persona.boot_mode)
        self.landed_state = LandedState.ON_GROUND
        self.target: VelocityTarget | None = None
        self.target_time_s = -math.inf
        self.last_setpoint_s = -math.inf
        """Vehicle time of the last valid setpoint, in any mode (PX4's offboard signal)."""
        self.last_turn_rate = 0.0
        self.last_accel = 0.0
        self.time_s = 0.0
        self.airborne_time_s: float | None = None
        """Simulated time at which the last takeoff reached its altitude."""
        self.mode_changes: list[tuple[float, int, str]] = []
        """(time_s, custom_mode, reason) of every mode change; reason "command" or what
        the autopilot or a pilot did ("offboard loss", "takeoff done", "pilot", ...)."""

    # --- state --------------------------------------------------------------------------

    @property
    def behaviour(self) -> Behaviour:
        return self.persona.behaviour(self.mode)

    @property
    def mode_name(self) -> str:
        return self.persona.mode_name(self.mode)

    @property
    def flying(self) -> bool:
        return self.landed_state != LandedState.ON_GROUND

    @property
    def climbing(self) -> bool:
        return self.landed_state == LandedState.TAKEOFF

    def setpoint_fresh(self, max_age_s: float) -> bool:
        """Whether a setpoint arrived less than ``max_age_s`` ago (vehicle time)."""
        return self.time_s - self.last_setpoint_s < max_age_s - 1e-9

    @property
    def heading_rad(self) -> float:
        return float(self.state[HEADING])

    @property
    def speed_m_s(self) -> float:
        return float(self.state[SPEED])

    def velocity_ned(self) -> tuple[float, float, float]:
        """(north, east, down) velocity, m/s."""
        v, h = self.state[SPEED], self.state[HEADING]
        return float(v * math.cos(h)), float(v * math.sin(h)), -self.climb_m_s

    def position_ned(self) -> tuple[float, float, float]:
        """(north, east, down) position from the local origin (home), m."""
        return float(self.state[Y]), float(self.state[X]), -self.alt_m

    def roll_pitch(self) -> tuple[float, float]:
        """Attitude implied by the last controls: coordinated-turn roll, pitch for accel."""
        roll = math.atan(self.speed_m_s * self.last_turn_rate / GRAVITY_M_S2)
        pitch = -math.atan(self.last_accel / GRAVITY_M_S2)
        return roll, pitch

    # --- actions ------------------------------------------------------------------------

    def arm(self, arm: bool, force: bool = False) -> Result:
        """Arm or disarm. Arming follows the persona's rules; disarming in flight needs
        ``force``. Refusals are the persona's (ArduPilot FAILED, PX4 TEMPORARILY_REJECTED)."""
        if arm:
            if self.armed:
                return Result.ACCEPTED
            if self.arming_refused:
                return self.persona.refusal
            result = self.persona.may_arm(self)
            if result is Result.ACCEPTED:
                self.armed = True
            return result
        if not self.armed:
            return Result.ACCEPTED
        if self.flying and not force:
            return self.persona.refusal
        self.armed = False
        if self.flying:  # forced: the motors stop and it drops to the ground
            self._touch_down()
        return Result.ACCEPTED

    def set_mode(self, mode: int) -> Result:
        """A commanded mode switch, by ``custom_mode``; the persona's rules apply."""
        new = self.persona.mode(mode)
        if new is None:
            return self.persona.unknown_mode()
        result = self.persona.may_enter(self, new)
        if result is Result.ACCEPTED:
            self.enter_mode(new, "command")
        return result

    def enter_mode(self, mode: int, reason: str) -> None:
        """Switch to ``mode`` without checks (the autopilot's own switches, a pilot's)."""
        new = self.persona.mode(mode)
        if new is None:
            raise ValueError(f"{self.persona.name} mode {mode} is not simulated")
        if new != self.mode:
            if not self.persona.keeps_setpoints:
                self.target = None
                self.target_time_s = -math.inf
            self.mode_changes.append((self.time_s, int(new), reason))
        self.mode = new
        b = self.behaviour
        if b is Behaviour.LAND and self.flying:
            self.landed_state = LandedState.LANDING
        elif self.landed_state == LandedState.LANDING:
            self.landed_state = LandedState.IN_AIR  # a landing ends where it is, hovering

    def takeoff(self, alt_m: float, home_alt_m: float = 0.0) -> Result:
        """MAV_CMD_NAV_TAKEOFF with param7 = ``alt_m``: above home for ArduPilot (needs
        GUIDED, armed, on the ground), AMSL for PX4 (``home_alt_m`` is home's AMSL)."""
        return self.persona.takeoff(self, alt_m, home_alt_m)

    def start_climb(self, alt_m: float) -> None:
        """Climb at the takeoff rate to ``alt_m`` above home (never down)."""
        self.takeoff_alt_m = max(float(alt_m), self.alt_m)
        self.landed_state = LandedState.TAKEOFF

    def land(self) -> Result:
        return self.set_mode(self.persona.modes.land)

    def set_velocity_target(self, target: VelocityTarget) -> bool:
        """A valid setpoint arrived; True if it is flown (offboard mode, in the air).

        PX4 keeps it in any mode, so that it is flown from the switch to OFFBOARD on;
        ArduPilot drops it outside GUIDED.
        """
        self.last_setpoint_s = self.time_s
        flown = self.behaviour is Behaviour.OFFBOARD and self.flying
        if flown or self.persona.keeps_setpoints:
            self.target = target
            self.target_time_s = self.time_s
        return flown

    def brake(self) -> None:
        """Drop the setpoint: decelerate to a stop and hold heading (unknown frame, timeout)."""
        self.target = None
        self.target_time_s = -math.inf

    # --- physics ------------------------------------------------------------------------

    def _references(self) -> tuple[float | None, float | None, float]:
        """(heading_ref, turn_rate_ref, speed_ref) for this tick; one of the first two set."""
        lim = self.params.limits
        b = self.behaviour
        if b is Behaviour.RTL:
            d = math.hypot(self.state[X], self.state[Y])
            if d < 0.5 and self.speed_m_s < 0.1:
                self.enter_mode(self.persona.modes.land, "rtl home")
                return None, 0.0, 0.0
            home_bearing = math.atan2(-self.state[X], -self.state[Y])
            stop_speed = math.sqrt(2.0 * lim.accel_max * max(d - 0.5, 0.0))
            return home_bearing, None, min(self.params.rtl_speed_m_s, stop_speed)
        fresh = (self.time_s - self.target_time_s) <= self.params.guid_timeout_s
        if b is not Behaviour.OFFBOARD or self.target is None or not fresh:
            return None, 0.0, 0.0
        t = self.target
        if t.yaw_rad is not None:
            ref = t.yaw_rad
        elif t.yaw_rate_rad_s is not None:
            ref = self.heading_rad
        elif math.hypot(t.north_m_s, t.east_m_s) > 0.1:
            ref = math.atan2(t.east_m_s, t.north_m_s)
        else:
            return None, 0.0, 0.0
        # Speed is the setpoint's component along the heading it flies: an Eq. 1 body
        # cannot side-slip, and it never flies against the commanded velocity.
        speed = max(0.0, t.north_m_s * math.cos(ref) + t.east_m_s * math.sin(ref))
        if t.yaw_rad is None and t.yaw_rate_rad_s is not None:
            return None, t.yaw_rate_rad_s, speed
        return ref, None, speed

    def controls(self, dt: float) -> tuple[float, float]:
        """The Eq. 1 controls (omega, n) this tick, slewing to the references at the limits."""
        lim = self.params.limits
        if not self.flying or self.alt_m <= 0.0:
            return 0.0, 0.0
        heading_ref, rate_ref, speed_ref = self._references()
        if heading_ref is not None:
            omega = float(wrap_angle(heading_ref - self.heading_rad)) / dt
        else:
            omega = float(rate_ref or 0.0)
        omega = min(max(omega, -lim.turn_rate_max), lim.turn_rate_max)
        n = min(max((speed_ref - self.speed_m_s) / dt, -lim.accel_max), lim.accel_max)
        return omega, n

    def step(self, dt: float) -> None:
        """Advance one physics tick of ``dt`` seconds."""
        omega, n = self.controls(dt)
        if self.flying and self.alt_m > 0.0:
            self.state = kinematics_step(self.state, omega, n, self.params.limits, dt)
        self.last_turn_rate, self.last_accel = omega, n
        self._vertical(dt)
        self.time_s += dt
        self.persona.on_tick(self)

    def _vertical(self, dt: float) -> None:
        p = self.params
        if self.landed_state == LandedState.TAKEOFF:
            self.climb_m_s = p.climb_m_s
            self.alt_m = min(self.alt_m + p.climb_m_s * dt, self.takeoff_alt_m)
            if self.alt_m >= self.takeoff_alt_m - 1e-9:
                self.alt_m = self.takeoff_alt_m
                self.landed_state = LandedState.IN_AIR
                self.climb_m_s = 0.0
                self.airborne_time_s = self.time_s + dt
        elif self.landed_state == LandedState.LANDING:
            rate = p.descent_m_s if self.alt_m > p.land_slow_alt_m else p.land_m_s
            self.climb_m_s = -rate
            self.alt_m = max(self.alt_m - rate * dt, 0.0)
            if self.alt_m <= 0.0:
                self._touch_down()
                self.armed = False  # both disarm after landing in LAND
                if self.persona.mode_after_landing is not None:
                    self.enter_mode(self.persona.mode_after_landing, "landed")
        else:
            self.climb_m_s = 0.0

    def _touch_down(self) -> None:
        self.alt_m = 0.0
        self.climb_m_s = 0.0
        self.state[SPEED] = 0.0
        self.landed_state = LandedState.ON_GROUND
        self.target = None
