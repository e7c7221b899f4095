"""The ``firmware`` vehicle model: how ArduCopter's and PX4's controllers move a copter.

The ``ideal`` model is Eq. 1 (:mod:`sim.dynamics`): speed along the heading, no
side-slip. The ``firmware`` model instead carries a horizontal velocity vector that
tracks the commanded one through the autopilot's own shaping, and a nose (yaw) that
slews on its own. The vehicle follows the shaped reference exactly (no airframe,
wind or estimator error is modelled): deterministic and a few float operations per
tick. The per-autopilot choice of law and limits is the persona's
(:meth:`sim.mavlink.persona.Persona.track_velocity`, ``yaw_rate_limit``); this module
holds the maths they share.

Sources:

- ArduPilot ``libraries/AP_Math/control.cpp``: ``sqrt_controller``,
  ``shape_vel_accel_xy`` (called by ``AC_PosControl::input_vel_accel_NE_cm`` from
  ``ModeGuided::velaccel_control_run``): a velocity error becomes an acceleration
  through a square-root controller with ``KPa = jerk_max / accel_max``, limited to
  ``accel_max``, and the acceleration changes at most ``jerk_max`` per second.
- ArduPilot ``ArduCopter/Attitude.cpp`` ``get_pilot_desired_climb_rate``: the LOITER
  climb rate from the throttle stick (:func:`pilot_climb_rate`).
- PX4 ``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``
  (``_velocityControl``): the OFFBOARD velocity loop is a PID on the velocity error
  whose acceleration is limited by the tilt limit MPC_TILTMAX_AIR
  (:func:`velocity_p_step`).
"""

from __future__ import annotations

import math

GRAVITY_M_S2 = 9.80665

VEHICLE_MODELS = ("firmware", "ideal")
"""``mavtrack sim --vehicle-model`` choices; the first is the default."""


def limit_length(x: float, y: float, limit: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    if n > limit > 0.0:
        return x * limit / n, y * limit / n
    return x, y


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """ArduPilot ``AP_Math/control.cpp`` ``sqrt_controller``: proportional near zero,
    square root (constant deceleration ``second_ord_lim``) far away, and never more
    than the error can absorb in one ``dt``."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error)
    else:
        linear = second_ord_lim / (p * p)
        if error > linear:
            rate = math.sqrt(2.0 * second_ord_lim * (error - linear / 2.0))
        elif error < -linear:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - linear / 2.0))
        else:
            rate = error * p
    if dt > 0.0:
        bound = abs(error) / dt
        rate = min(max(rate, -bound), bound)
    return rate


def shape_vel_accel_xy(
    vel_in: tuple[float, float],
    vel: tuple[float, float],
    accel: tuple[float, float],
    accel_max: float,
    jerk_max: float,
    dt: float,
) -> tuple[float, float]:
    """ArduPilot ``shape_vel_accel_xy``: the new acceleration (north, east) that moves
    ``vel`` toward ``vel_in`` within ``accel_max`` (m/s^2) and ``jerk_max`` (m/s^3).

    ``KPa = jerk_max / accel_max``, the correction from ``sqrt_controller`` on the velocity
    error, limited to ``accel_max``, then ``shape_accel_xy`` limits its change to
    ``jerk_max dt``. (Recent releases limit the correction along and across the velocity
    separately, ``limit_accel_corner_xy``; this limits its length.)"""
    ex, ey = vel_in[0] - vel[0], vel_in[1] - vel[1]
    err = math.hypot(ex, ey)
    kpa = jerk_max / accel_max
    if err > 0.0:
        mag = sqrt_controller(err, kpa, jerk_max, dt)
        ax, ay = ex * mag / err, ey * mag / err
    else:
        ax, ay = 0.0, 0.0
    ax, ay = limit_length(ax, ay, accel_max)
    dx, dy = limit_length(ax - accel[0], ay - accel[1], jerk_max * dt)
    return accel[0] + dx, accel[1] + dy


def velocity_p_step(
    vel_sp: tuple[float, float],
    vel: tuple[float, float],
    gain_p: float,
    gain_d: float,
    tilt_max_rad: float,
) -> tuple[float, float]:
    """PX4 ``PositionControl::_velocityControl`` horizontally: ``a = P e - D a``, solved
    for the acceleration the vehicle then has (``a = P e / (1 + D)``), limited to what
    the tilt limit allows (``g tan(MPC_TILTMAX_AIR)``, ``ControlMath::limitTilt``).
    The integrator is left out: it only trims biases, and the model has none."""
    ax = gain_p * (vel_sp[0] - vel[0]) / (1.0 + gain_d)
    ay = gain_p * (vel_sp[1] - vel[1]) / (1.0 + gain_d)
    return limit_length(ax, ay, GRAVITY_M_S2 * math.tan(tilt_max_rad))


def slew_yaw(nose: float, target: float, rate_max: float, gain: float, dt: float) -> float:
    """Yaw rate (rad/s) that turns ``nose`` toward ``target`` the short way: ``gain``
    times the error (or the whole error in one tick when ``gain`` is 0), at most
    ``rate_max``."""
    err = (target - nose + math.pi) % (2.0 * math.pi) - math.pi
    rate = err / dt if gain <= 0.0 else gain * err
    rate = min(rate, abs(err) / dt) if rate > 0 else max(rate, -abs(err) / dt)
    return min(max(rate, -rate_max), rate_max)


def rc_control_in(pwm_us: float, rc_min: float = 1100.0, rc_max: float = 1900.0) -> float:
    """``RC_Channel::get_control_in`` of a throttle channel: 0..1000 over RC3_MIN..RC3_MAX
    (ArduPilot defaults 1100..1900 µs), clipped."""
    return min(max((pwm_us - rc_min) / (rc_max - rc_min) * 1000.0, 0.0), 1000.0)


def pilot_climb_rate(
    control_in: float, speed_up: float, speed_dn: float, deadzone: float, mid: float = 500.0
) -> float:
    """``Copter::get_pilot_desired_climb_rate`` (``ArduCopter/Attitude.cpp``), m/s.

    Below ``mid - THR_DZ`` the copter descends, at ``get_pilot_speed_dn()`` (PILOT_SPEED_DN,
    or PILOT_SPEED_UP when that is 0) at the bottom of the stick; above ``mid + THR_DZ``
    it climbs up to PILOT_SPEED_UP; in between it holds. ``mode_loiter.cpp`` then
    constrains it to [-speed_dn, speed_up].
    """
    dn = speed_dn if speed_dn > 0.0 else speed_up
    deadzone = min(max(deadzone, 0.0), 400.0)
    top, bottom = mid + deadzone, mid - deadzone
    control_in = min(max(control_in, 0.0), 1000.0)
    if control_in < bottom:
        rate = dn * (control_in - bottom) / bottom
    elif control_in > top:
        rate = speed_up * (control_in - top) / (1000.0 - top)
    else:
        rate = 0.0
    return min(max(rate, -dn), speed_up)
