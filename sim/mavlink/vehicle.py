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

That is the ``ideal`` vehicle model. The ``firmware`` model (the default of
``mavtrack sim``) replaces the Eq. 1 body by a velocity vector shaped by the
autopilot's own limits and a nose that slews separately
(:mod:`sim.mavlink.firmware_model`): ATTITUDE.yaw is then the nose and
GLOBAL_POSITION_INT vx/vy the course. It also flies ArduCopter LOITER with the RC
throttle stick (``--rc-throttle``, SITL's 1000 µs by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from sim.dynamics import HEADING, SPEED, UAV_LIMITS, Limits, X, Y, kinematics_step, wrap_angle
from sim.mavlink import firmware_model as fm
from sim.mavlink.persona import ARDUPILOT, Behaviour, Persona, Result

__all__ = ["LandedState", "Result", "Vehicle", "VehicleParams", "VelocityTarget"]

GRAVITY_M_S2 = 9.80665
SETTLED_M_S = 1e-4
"""Firmware model: a velocity this close to its setpoint, with the acceleration as small,
is taken as reached (the shaping converges only asymptotically; a copter at rest reports
0)."""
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
    """PX4 MIS_TAKEOFF_ALT: takeoff altitude above the present one when param7 is NaN."""
    # --- the firmware model (names and defaults in the persona tables, docs/sim.md) ---
    accel_m_s2: float = 2.5
    """ArduPilot WPNAV_ACCEL (GUIDED's pva_control_start) / PX4 MPC_ACC_HOR (auto modes)."""
    jerk_m_s3: float = 5.0
    """ArduPilot PSC_JERK_XY / PX4 MPC_JERK_AUTO."""
    wpnav_speed_m_s: float = 10.0
    """ArduPilot WPNAV_SPEED: speed to a GUIDED position target."""
    yaw_slew_rad_s: float = math.radians(60.0)
    """ArduPilot ATC_SLEW_YAW (6000 cdeg/s) / PX4 MPC_YAWRAUTO_MAX (auto modes)."""
    yaw_rate_max_rad_s: float = 0.0
    """ArduPilot ATC_RATE_Y_MAX (0: no limit) / PX4 MC_YAWRATE_MAX."""
    yaw_p: float = 0.0
    """PX4 MC_YAW_P (OFFBOARD yaw is a P loop); 0: slew at the rate limit."""
    xy_vel_max_m_s: float = math.inf
    """PX4 MPC_XY_VEL_MAX: OFFBOARD horizontal speed cap (ArduPilot GUIDED has none)."""
    tilt_max_rad: float = math.radians(45.0)
    """PX4 MPC_TILTMAX_AIR: the OFFBOARD acceleration limit is g tan(tilt)."""
    vel_p: float = 1.8
    """PX4 MPC_XY_VEL_P_ACC."""
    vel_d: float = 0.2
    """PX4 MPC_XY_VEL_D_ACC."""
    pilot_speed_up_m_s: float = 2.5
    """ArduPilot PILOT_SPEED_UP."""
    pilot_speed_dn_m_s: float = 0.0
    """ArduPilot PILOT_SPEED_DN (0: PILOT_SPEED_UP)."""
    thr_dz: float = 100.0
    """ArduPilot THR_DZ, throttle deadzone around mid stick (0..1000 scale)."""
    disarm_delay_s: float = 10.0
    """ArduPilot DISARM_DELAY: disarm after this long landed with the stick low."""
    rc_throttle_us: float = 1000.0
    """RC3 input (µs). SITL's default is 1000 (``AP_RCProtocol_UDP``), the minimum."""


@dataclass(frozen=True)
class VelocityTarget:
    """A velocity setpoint resolved to the local frame (what GUIDED flies)."""

    north_m_s: float
    east_m_s: float
    yaw_rad: float | None = None
    """Absolute heading to turn to (MAVLink yaw, clockwise from north)."""
    yaw_rate_rad_s: float | None = None
    """Turn rate to hold; used when ``yaw_rad`` is None."""
    position_ne: tuple[float, float] | None = None
    """A horizontal position to go to and hold (north, east m; ArduCopter GUIDED
    ``set_destination``); the velocity is then ignored. No GUID_TIMEOUT applies."""
    alt_m: float | None = None
    """Altitude above home to hold (the setpoint's z position)."""
    climb_m_s: float | None = None
    """Climb rate to fly (-vz) when no altitude is given."""
    stop: bool = False
    """An invalid setpoint the autopilot answers by stopping (PX4's failsafe setpoint
    "stop and wait": zero velocity, height held on velocity)."""


class Vehicle:
    """One copter: arming, modes, takeoff/land, offboard velocity control, Eq. 1 motion."""

    def __init__(
        self,
        start: np.ndarray,
        params: VehicleParams | None = None,
        persona: Persona = ARDUPILOT,
        model: str = "ideal",
    ) -> None:
        if model not in fm.VEHICLE_MODELS:
            raise ValueError(f"vehicle model must be one of {fm.VEHICLE_MODELS}, got {model!r}")
        self.model = model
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
        self.vel_ne = [0.0, 0.0]
        """Firmware model: velocity (north, east), m/s; the course."""
        self.acc_ne = [0.0, 0.0]
        """Firmware model: acceleration (north, east), m/s^2."""
        self.nose_rad = float(self.state[HEADING])
        """Firmware model: the nose (yaw), clockwise from north."""
        self.landed_at_s: float | None = None
        """When the last touch-down in flight happened (ArduPilot's DISARM_DELAY)."""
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
    def firmware(self) -> bool:
        return self.model == "firmware"

    @property
    def heading_rad(self) -> float:
        """The nose (ATTITUDE.yaw): Eq. 1's heading in the ideal model."""
        return self.nose_rad if self.firmware else float(self.state[HEADING])

    @property
    def speed_m_s(self) -> float:
        return float(self.state[SPEED])

    def velocity_ned(self) -> tuple[float, float, float]:
        """(north, east, down) velocity, m/s: the course."""
        if self.firmware:
            return self.vel_ne[0], self.vel_ne[1], -self.climb_m_s
        v, h = self.state[SPEED], self.state[HEADING]
        return float(v * math.cos(h)), float(v * math.sin(h)), -self.climb_m_s

    def position_ned(self) -> tuple[float, float, float]:
        """(north, east, down) position from the local origin (home), m."""
        return float(self.state[Y]), float(self.state[X]), -self.alt_m

    def roll_pitch(self) -> tuple[float, float]:
        """Attitude implied by the last controls: coordinated-turn roll, pitch for accel
        (firmware model: the tilt that makes the horizontal acceleration)."""
        if self.firmware:
            c, s = math.cos(self.nose_rad), math.sin(self.nose_rad)
            fwd = self.acc_ne[0] * c + self.acc_ne[1] * s
            right = -self.acc_ne[0] * s + self.acc_ne[1] * c
            return math.atan(right / GRAVITY_M_S2), -math.atan(fwd / GRAVITY_M_S2)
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
        self.landed_at_s = None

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
        if self._fresh_target() is None:
            return None, 0.0, 0.0
        t = self.target
        if t.stop:
            return None, 0.0, 0.0
        vn, ve = t.north_m_s, t.east_m_s
        if t.position_ne is not None:  # toward the point, arriving at rest
            en, ee = t.position_ne[0] - self.state[Y], t.position_ne[1] - self.state[X]
            dist = math.hypot(en, ee)
            v = min(math.sqrt(2.0 * lim.accel_max * dist), lim.speed_max)
            vn, ve = (en * v / dist, ee * v / dist) if dist > 0.05 else (0.0, 0.0)
        if t.yaw_rad is not None:
            ref = t.yaw_rad
        elif t.yaw_rate_rad_s is not None:
            ref = self.heading_rad
        elif math.hypot(vn, ve) > 0.1:
            ref = math.atan2(ve, vn)
        else:
            return None, 0.0, 0.0
        # Speed is the setpoint's component along the heading it flies: an Eq. 1 body
        # cannot side-slip, and it never flies against the commanded velocity.
        speed = max(0.0, vn * math.cos(ref) + ve * math.sin(ref))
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
        if self.firmware:
            self._step_firmware(dt)
        else:
            omega, n = self.controls(dt)
            if self.flying and self.alt_m > 0.0:
                self.state = kinematics_step(self.state, omega, n, self.params.limits, dt)
            self.last_turn_rate, self.last_accel = omega, n
        self._vertical(dt)
        self.time_s += dt
        self.persona.on_tick(self)

    # --- the firmware model -------------------------------------------------------------

    def _fresh_target(self) -> VelocityTarget | None:
        """The setpoint flown now: GUIDED / OFFBOARD, in the air, within GUID_TIMEOUT
        (a position target never times out: ``ModeGuided::pos_control_run``)."""
        t = self.target
        if self.behaviour is not Behaviour.OFFBOARD or t is None:
            return None
        if t.position_ne is None and self.time_s - self.target_time_s > self.params.guid_timeout_s:
            return None
        return t

    def _firmware_references(self, dt: float) -> tuple[tuple[float, float], float | None, float]:
        """(velocity setpoint north/east, yaw target or None, yaw-rate command)."""
        p = self.params
        n, e = float(self.state[Y]), float(self.state[X])
        if self.behaviour is Behaviour.RTL:
            d = math.hypot(n, e)
            if d < 0.5 and math.hypot(*self.vel_ne) < 0.1:
                self.enter_mode(self.persona.modes.land, "rtl home")
                return (0.0, 0.0), None, 0.0
            speed = min(p.rtl_speed_m_s, math.sqrt(2.0 * p.accel_m_s2 * max(d - 0.5, 0.0)))
            bearing = math.atan2(-e, -n)
            return (speed * math.cos(bearing), speed * math.sin(bearing)), bearing, 0.0
        t = self._fresh_target()
        if t is None or t.stop:
            return (0.0, 0.0), None, 0.0
        if t.position_ne is not None:
            en, ee = t.position_ne[0] - n, t.position_ne[1] - e
            dist = math.hypot(en, ee)
            v = self.persona.position_speed(self, dist, dt)
            vel = (en * v / dist, ee * v / dist) if dist > 0.0 else (0.0, 0.0)
        else:
            vel = (t.north_m_s, t.east_m_s)
        if t.yaw_rad is not None:
            return vel, t.yaw_rad, 0.0
        if t.yaw_rate_rad_s is not None:
            return vel, None, t.yaw_rate_rad_s
        if self.persona.yaw_follows_velocity and math.hypot(*vel) > 0.1:
            return vel, math.atan2(vel[1], vel[0]), 0.0
        return vel, None, 0.0

    def _step_firmware(self, dt: float) -> None:
        """Shape the velocity and slew the nose as the persona's controllers do."""
        if not self.flying or self.alt_m <= 0.0:
            self.vel_ne, self.acc_ne = [0.0, 0.0], [0.0, 0.0]
            self.last_turn_rate = 0.0
            return
        vel_sp, yaw_target, yaw_rate = self._firmware_references(dt)
        an, ae = self.persona.track_velocity(self, vel_sp, dt)
        self.acc_ne = [an, ae]
        self.vel_ne = [self.vel_ne[0] + an * dt, self.vel_ne[1] + ae * dt]
        settle = math.hypot(self.vel_ne[0] - vel_sp[0], self.vel_ne[1] - vel_sp[1])
        if settle < SETTLED_M_S and math.hypot(an, ae) < SETTLED_M_S:
            self.vel_ne, self.acc_ne = [vel_sp[0], vel_sp[1]], [0.0, 0.0]
        rate_max, gain = self.persona.yaw_limits(self)
        if yaw_target is not None:
            rate = fm.slew_yaw(self.nose_rad, yaw_target, rate_max, gain, dt)
        else:
            rate = min(max(yaw_rate, -rate_max), rate_max)
        self.nose_rad = float(wrap_angle(self.nose_rad + rate * dt))
        self.last_turn_rate = rate
        self.state[Y] += self.vel_ne[0] * dt
        self.state[X] += self.vel_ne[1] * dt
        speed = math.hypot(*self.vel_ne)
        self.state[SPEED] = speed
        self.state[HEADING] = (
            math.atan2(self.vel_ne[1], self.vel_ne[0]) if speed > 1e-3 else self.nose_rad
        )
        self.last_accel = an * math.cos(self.state[HEADING]) + ae * math.sin(self.state[HEADING])

    def _commanded_climb(self) -> float | None:
        """Climb rate a fresh setpoint asks for (z position or vz), None when it asks none."""
        t = self._fresh_target()
        if t is None:
            return None
        p = self.params
        if t.alt_m is not None:  # PSC_POSZ_P / MPC_Z_P = 1
            rate = t.alt_m - self.alt_m
        elif t.climb_m_s is not None:
            rate = t.climb_m_s
        else:
            return None
        return min(max(rate, -p.descent_m_s), p.climb_m_s)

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
        elif self.landed_state == LandedState.IN_AIR:
            rate = self._commanded_climb()
            if rate is None and self.firmware:
                rate = self.persona.pilot_climb_rate(self)
            self.climb_m_s = rate or 0.0
            self.alt_m += self.climb_m_s * dt
            if self.alt_m <= 0.0:  # a descent in LOITER (or by setpoint) met the ground
                self._touch_down()
                self.landed_at_s = self.time_s + dt
        else:
            self.climb_m_s = 0.0

    def _touch_down(self) -> None:
        self.alt_m = 0.0
        self.climb_m_s = 0.0
        self.state[SPEED] = 0.0
        self.vel_ne, self.acc_ne = [0.0, 0.0], [0.0, 0.0]
        self.landed_state = LandedState.ON_GROUND
        self.target = None
