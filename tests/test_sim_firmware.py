"""The firmware vehicle model and the personas' firmware behaviours (issue 16 §1), over
real MAVLink on loopback UDP in lockstep. Each test names the firmware source it follows."""

from __future__ import annotations

import dataclasses
import itertools
import math

import pytest

from sim.mavlink.client import VehicleClient
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.geo import DEFAULT_HOME
from sim.mavlink.protocol.modes import CopterMode, Px4Mode
from sim.mavlink.server import SimConfig
from sim.mavlink.testing import sim_and_client
from sim.mavlink.vehicle import LandedState

pytestmark = pytest.mark.timeout(60)

HZ = 50
AP = SimConfig(task="task1", lockstep=True)
"""ArduPilot, the default (firmware) vehicle model, SITL's RC throttle (1000 us)."""
PX4 = dataclasses.replace(AP, autopilot="px4")
GPI = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
MASK_POSITION = 0x0DF8
"""x, y, z used; velocity, acceleration, yaw rate ignored; yaw used."""
MASK_VXY_Z = 0x09E3
"""vx, vy and z position used (x, y, vz, accelerations and yaw rate ignored)."""
MASK_VXY = 0x09E7
"""vx, vy only: z has neither a position nor a velocity."""


def ap_take_off(c: VehicleClient, alt_m: float = 20.0) -> None:
    assert c.set_mode(CopterMode.GUIDED).accepted
    assert c.arm().accepted
    assert c.takeoff(alt_m).accepted
    c.step(round(alt_m / 2.5 * HZ) + HZ)


def px4_offboard(c: VehicleClient, alt_m: float = 20.0) -> None:
    assert c.arm().accepted
    takeoff = c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 584.0 + alt_m)
    assert takeoff.accepted
    c.step(round(alt_m / 1.5 * HZ) + HZ)
    c.send_velocity(0.0, 0.0, yaw_rad=0.0)
    c.step(1)
    assert c.set_mode(Px4Mode.OFFBOARD).accepted


def fly(c: VehicleClient, seconds: float, vn: float, ve: float, yaw: float | None = None):
    """Velocity setpoints at 10 Hz for ``seconds``; the GLOBAL_POSITION_INTs seen."""
    seen = []
    for _ in range(round(seconds * 10)):
        c.send_velocity(vn, ve, yaw_rad=yaw)
        _, msgs = c.step_messages(HZ // 10)
        seen += [
            m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1
        ]
    return seen


def accelerations(seen) -> list[float]:
    """North accelerations between successive GLOBAL_POSITION_INTs, m/s^2."""
    return [
        (b.vx - a.vx) / 100.0 / ((b.time_boot_ms - a.time_boot_ms) / 1000.0)
        for a, b in itertools.pairwise(seen)
    ]


def speed(c: VehicleClient) -> float:
    m = c.latest("GLOBAL_POSITION_INT")
    return math.hypot(m.vx, m.vy) / 100.0


def rel_alt(c: VehicleClient) -> float:
    return c.latest("GLOBAL_POSITION_INT").relative_alt / 1000.0


# --- §1.1 LOITER, the throttle stick, BRAKE, GUIDED position hold ---------------------


def test_loiter_sinks_at_pilot_speed_dn_with_sitls_stick_then_lands_and_disarms():
    """``ArduCopter/mode_loiter.cpp`` ``ModeLoiter::run`` takes the climb rate from
    ``get_pilot_desired_climb_rate`` (``ArduCopter/Attitude.cpp``): SITL's throttle rests
    at 1000 us (below RC3_MIN 1100, control_in 0), below the THR_DZ deadband, so it sinks
    at PILOT_SPEED_DN (0 = PILOT_SPEED_UP, 250 cm/s). On the ground it disarms after
    DISARM_DELAY (``motors.cpp`` ``auto_disarm_check``)."""
    with sim_and_client(AP) as (srv, c):
        ap_take_off(c, 20.0)
        assert c.set_mode(CopterMode.LOITER).accepted
        c.step(4 * HZ)
        assert rel_alt(c) == pytest.approx(20.0 - 4 * 2.5, abs=0.1)
        assert c.latest("GLOBAL_POSITION_INT").vz == pytest.approx(250, abs=1)  # down, cm/s
        c.step(5 * HZ)
        assert srv.vehicle.landed_state == LandedState.ON_GROUND
        assert srv.vehicle.armed  # DISARM_DELAY (10 s) not yet over
        c.step(10 * HZ)
        assert not c.latest("HEARTBEAT").base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert c.param_get("PILOT_SPEED_DN") == 0.0 and c.param_get("PILOT_SPEED_UP") == 250.0


@pytest.mark.parametrize(("pwm", "climb"), [(1500.0, 0.0), (1900.0, 2.5)])
def test_loiter_holds_with_the_stick_centred_and_climbs_at_full_stick(pwm, climb):
    """``get_pilot_desired_climb_rate``: inside the deadband (mid 500 +- THR_DZ 100) the
    height holds; full stick climbs at PILOT_SPEED_UP."""
    with sim_and_client(dataclasses.replace(AP, rc_throttle_us=pwm)) as (srv, c):
        ap_take_off(c, 20.0)
        assert c.set_mode(CopterMode.LOITER).accepted
        c.step(4 * HZ)
        assert rel_alt(c) == pytest.approx(20.0 + 4 * climb, abs=0.1)
        assert "RC throttle" in srv.status_line()


def test_brake_holds_position_and_height_without_stick_input():
    """``ArduCopter/mode_brake.cpp`` ``ModeBrake::run``: stop at BRAKE_MODE_DECEL_RATE
    (750 cm/s/s) and hold the altitude (climb rate 0); no pilot input is read, so SITL's
    low stick does not bring it down. Mode 17."""
    with sim_and_client(AP) as (_, c):
        ap_take_off(c, 20.0)
        fly(c, 5.0, 0.0, 5.0, yaw=math.pi / 2)
        assert c.set_mode(CopterMode.BRAKE).accepted
        c.step(10 * HZ)
        assert c.latest("HEARTBEAT").custom_mode == 17 == CopterMode.BRAKE
        assert speed(c) < 0.05
        east = c.latest("LOCAL_POSITION_NED").y
        c.step(60 * HZ)
        assert rel_alt(c) == pytest.approx(20.0, abs=0.01)
        assert c.latest("LOCAL_POSITION_NED").y == pytest.approx(east, abs=0.05)
        assert c.arm(False).result == mavlink.MAV_RESULT_FAILED  # in the air


def test_guided_position_target_goes_there_and_holds_without_guid_timeout():
    """``GCS_MAVLink_Copter.cpp`` ``handle_message_set_position_target_local_ned``: x, y,
    z with velocity ignored is ``ModeGuided::set_destination``; ``pos_control_run`` has no
    GUID_TIMEOUT, so the point (and height) is held without further setpoints."""
    with sim_and_client(AP) as (srv, c):
        ap_take_off(c, 20.0)
        start = c.latest("LOCAL_POSITION_NED")
        c.mav.set_position_target_local_ned_send(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, MASK_POSITION, start.x + 30.0, start.y,
            -25.0, 0, 0, 0, 0, 0, 0, 0.0, 0,
        )  # fmt: skip
        c.step(40 * HZ)
        lp = c.latest("LOCAL_POSITION_NED")
        assert lp.x == pytest.approx(start.x + 30.0, abs=0.1)
        assert lp.y == pytest.approx(start.y, abs=0.1)
        assert rel_alt(c) == pytest.approx(25.0, abs=0.1)
        assert speed(c) < 0.05
        assert "setpoint_unsupported_mask" not in srv.events.counts


# --- §1.2 turning dynamics -------------------------------------------------------------


def test_guided_velocity_is_shaped_by_wpnav_accel_and_psc_jerk_with_no_speed_cap():
    """``ModeGuided::velaccel_control_run`` -> ``AC_PosControl::input_vel_accel_NE_cm``
    -> ``shape_vel_accel_xy`` (``AP_Math/control.cpp``): the acceleration rises at most
    PSC_JERK_XY (5 m/s^3) to at most WPNAV_ACCEL (250 cm/s/s); GUIDED velocity has no
    speed cap (``set_velaccel`` passes it on)."""
    with sim_and_client(AP) as (srv, c):
        ap_take_off(c, 20.0)
        t0 = srv.time_s
        seen = fly(c, 14.0, 25.0, 0.0, yaw=0.0)
        assert max(accelerations(seen)) <= 2.5 + 0.05
        t1 = seen[1].time_boot_ms / 1000.0 - t0
        assert seen[1].vx / 100.0 <= 0.5 * 5.0 * t1**2 + 5.0 * t1 / HZ + 0.01  # jerk-limited
        assert seen[-1].vx > 2490
        assert c.param_get("WPNAV_ACCEL") == 250.0 and c.param_get("PSC_JERK_XY") == 5.0
        assert c.param_set("WPNAV_ACCEL", 100.0) == 100.0
        seen = fly(c, 4.0, 0.0, 0.0, yaw=0.0)
        assert min(accelerations(seen)) >= -1.0 - 0.05


def test_the_nose_slews_at_atc_slew_yaw_and_lags_the_course():
    """``AC_AttitudeControl::get_slew_yaw_max_degs``: the yaw target moves at ATC_SLEW_YAW
    (6000 cdeg/s), or ATC_RATE_Y_MAX when that is lower. ATTITUDE.yaw is the nose;
    GLOBAL_POSITION_INT vx/vy the course, which turns on its own (acceleration limited)."""
    with sim_and_client(AP) as (_, c):
        ap_take_off(c, 20.0)
        fly(c, 8.0, 5.0, 0.0, yaw=0.0)
        fly(c, 0.5, 0.0, 5.0, yaw=math.pi / 2)
        nose = math.degrees(c.latest("ATTITUDE").yaw)
        assert nose == pytest.approx(30.0, abs=1.5)  # 60 deg/s x 0.5 s
        m = c.latest("GLOBAL_POSITION_INT")
        course = math.degrees(math.atan2(m.vy, m.vx))
        assert abs(course - nose) > 5.0  # the nose is not the direction of travel
        assert abs(c.latest("ATTITUDE").yawspeed - math.radians(60.0)) < 1e-3
        fly(c, 2.0, 0.0, 5.0, yaw=math.pi / 2)
        assert math.degrees(c.latest("ATTITUDE").yaw) == pytest.approx(90.0, abs=0.01)
        assert c.param_set("ATC_RATE_Y_MAX", 20.0) == 20.0
        fly(c, 1.0, 0.0, 5.0, yaw=0.0)
        assert math.degrees(c.latest("ATTITUDE").yaw) == pytest.approx(70.0, abs=1.5)


# --- §1.3 PX4 speed cap ----------------------------------------------------------------


def test_px4_offboard_caps_speed_at_mpc_xy_vel_max_and_the_tilt_limits_acceleration():
    """``MulticopterPositionControl::Run`` -> ``PositionControl::setVelocityLimits``
    (MPC_XY_VEL_MAX, 12 m/s) in OFFBOARD, and the velocity loop's acceleration is
    limited by MPC_TILTMAX_AIR (``ControlMath::limitTilt``: g tan 45 deg). Parameters set
    over MAVLink stay set."""
    with sim_and_client(PX4) as (_, c):
        px4_offboard(c)
        seen = fly(c, 10.0, 20.0, 0.0, yaw=0.0)
        assert speed(c) == pytest.approx(12.0, abs=0.05)
        assert max(accelerations(seen)) <= 9.81 * math.tan(math.radians(45.0)) + 0.05
        assert c.param_get("MPC_XY_VEL_MAX") == 12.0
        assert c.param_set("MPC_XY_VEL_MAX", 8.0) == 8.0
        fly(c, 5.0, 20.0, 0.0, yaw=0.0)
        assert speed(c) == pytest.approx(8.0, abs=0.05)
        assert c.param_get("MPC_XY_VEL_MAX") == 8.0


# --- §1.4 REQUEST_DATA_STREAM ----------------------------------------------------------


def gpi_per_second(c: VehicleClient, seconds: int = 2) -> float:
    _, msgs = c.step_messages(seconds * HZ)
    n = sum(1 for m in msgs if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1)
    return n / seconds


@pytest.mark.parametrize(("config", "after"), [(AP, 4.0), (PX4, 10.0)])
def test_request_data_stream_overwrites_intervals_on_ardupilot_and_not_on_px4(config, after):
    """ArduPilot ``GCS_Common.cpp`` ``handle_request_data_stream`` ->
    ``initialise_message_intervals_for_stream``: MAVProxy's REQUEST_DATA_STREAM(ALL,
    4 Hz) replaces a SET_MESSAGE_INTERVAL of 10 Hz. PX4 ``mavlink_receiver.cpp`` has no
    REQUEST_DATA_STREAM handler: the interval stays."""
    with sim_and_client(config) as (_, c):
        ack = c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(GPI), 100_000.0)
        assert ack.accepted
        c.step(HZ)
        assert gpi_per_second(c) == 10.0
        c.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 4, 1)
        c.step(HZ)
        assert gpi_per_second(c) == after


# --- §1.5 PX4 setpoint acceptance ------------------------------------------------------


def test_px4_takes_local_ned_and_body_ned_only():
    """``mavlink_receiver.cpp`` ``handle_message_set_position_target_local_ned``: any frame
    but LOCAL_NED and BODY_NED is "coordinate frame unsupported" and dropped, so it
    feeds no offboard signal (OFFBOARD is refused)."""
    with sim_and_client(PX4) as (srv, c):
        assert c.arm().accepted
        for frame in (mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
            c.send_velocity(1.0, 0.0, yaw_rad=0.0, frame=frame)
        c.step(1)
        assert srv.events.counts["setpoint_unknown_frame"] == 2
        assert c.set_mode(Px4Mode.OFFBOARD).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        c.send_velocity(1.0, 0.0, yaw_rad=0.0, frame=mavlink.MAV_FRAME_BODY_NED)
        c.step(1)
        assert c.set_mode(Px4Mode.OFFBOARD).accepted


def test_px4_needs_z_in_a_velocity_setpoint_and_holds_a_z_position_with_vx_vy():
    """``PositionControl::_inputValid``: every axis needs a position, velocity or
    acceleration. vx, vy without z is received (the offboard signal lives) but the
    position controller flies ``generateFailsafeSetpoint`` (stop, hold height on
    velocity). vx, vy with a z position is flown, the height held on position."""
    with sim_and_client(PX4) as (srv, c):
        px4_offboard(c, 20.0)
        fly(c, 5.0, 5.0, 0.0, yaw=0.0)
        for _ in range(50):
            c.mav.set_position_target_local_ned_send(
                0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, MASK_VXY, 0, 0, 0, 5.0, 0, 0,
                0, 0, 0, 0.0, 0,
            )  # fmt: skip
            c.step(HZ // 10)
        assert speed(c) < 0.05
        assert c.latest("HEARTBEAT").custom_mode == Px4Mode.OFFBOARD  # no offboard loss
        assert srv.events.counts["setpoint_invalid"] == 50
        for _ in range(100):
            c.mav.set_position_target_local_ned_send(
                0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, MASK_VXY_Z, 0, 0, -25.0, 0, 5.0, 0,
                0, 0, 0, math.pi / 2, 0,
            )  # fmt: skip
            c.step(HZ // 10)
        assert rel_alt(c) == pytest.approx(25.0, abs=0.05)
        assert c.latest("GLOBAL_POSITION_INT").vy == pytest.approx(500, abs=2)


# --- §1.6 ArduCopter NaN velocity -------------------------------------------------------


def test_guided_stops_on_a_nan_velocity_instead_of_dropping_it():
    """``GCS_MAVLink_Copter.cpp``: ``sane_vel_or_acc_vector`` fails on NaN, and the
    handler stops the vehicle (``mode_guided.init`` / ``hold_position``), it does not
    keep flying the last setpoint."""
    with sim_and_client(AP) as (srv, c):
        ap_take_off(c, 20.0)
        fly(c, 8.0, 5.0, 0.0, yaw=0.0)
        c.send_velocity(math.nan, 0.0, yaw_rad=0.0)
        c.step(5 * HZ)
        assert speed(c) < 0.05
        assert srv.events.counts["setpoint_nonfinite"] == 1


# --- §1.7 signing ------------------------------------------------------------------------


@pytest.mark.parametrize(("autopilot", "radio_taken"), [("ardupilot", True), ("px4", False)])
def test_a_signed_link_takes_unsigned_radio_status_only_on_ardupilot(autopilot, radio_taken):
    """ArduPilot ``GCS_MAVLink/GCS_Signing.cpp`` ``accept_unsigned_callback``: with
    signing on, unsigned RADIO_STATUS and RADIO are accepted (on any channel); everything
    else unsigned is dropped without an answer."""
    cfg = dataclasses.replace(AP, autopilot=autopilot, signing_key=bytes(range(32)))
    with sim_and_client(cfg, signing_key=bytes(range(32))) as (srv, c):
        plain = VehicleClient(f"udpout:127.0.0.1:{srv.link.push_local[1]}")
        try:
            plain.mav.radio_status_send(200, 180, 90, 50, 40, 0, 0)
            plain.mav.command_long_send(
                1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )
            c.step(HZ)
            counts = srv.events.counts
            assert counts["unsigned"] == (1 if radio_taken else 2)
            assert not srv.vehicle.armed
        finally:
            plain.close()


# --- §1.8 PX4 takeoff altitude ----------------------------------------------------------


def test_px4_takeoff_param7_is_amsl_as_given_and_nan_is_current_plus_mis_takeoff_alt():
    """``navigator/takeoff.cpp`` ``Takeoff::set_takeoff_position``: a finite altitude is
    taken as given (AMSL), even below MIS_TAKEOFF_ALT; NaN is the present altitude +
    MIS_TAKEOFF_ALT."""
    with sim_and_client(PX4) as (srv, c):
        assert c.param_get("MIS_TAKEOFF_ALT") == 2.5
        assert c.arm().accepted
        alt = DEFAULT_HOME.alt_m + 1.0
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt).accepted
        c.step(3 * HZ)
        assert srv.vehicle.alt_m == pytest.approx(1.0)
        assert c.latest("HEARTBEAT").custom_mode == Px4Mode.HOLD
        nan = math.nan
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, 0, 0, nan).accepted
        c.step(3 * HZ)
        assert srv.vehicle.alt_m == pytest.approx(3.5)


# --- the ideal model is still Eq. 1 ----------------------------------------------------


def test_the_ideal_model_flies_the_nose_along_the_course():
    """``--vehicle-model ideal``: Eq. 1, the heading is the direction of travel and the
    yaw turns at LIM_YAWRATE_MAX (3 rad/s)."""
    with sim_and_client(dataclasses.replace(AP, vehicle_model="ideal")) as (srv, c):
        ap_take_off(c, 20.0)
        fly(c, 3.0, 5.0, 0.0, yaw=0.0)
        fly(c, 1.0, 0.0, 5.0, yaw=math.pi / 2)
        m = c.latest("GLOBAL_POSITION_INT")
        assert math.atan2(m.vy, m.vx) == pytest.approx(c.latest("ATTITUDE").yaw, abs=1e-3)
        assert srv.summary().vehicle["model"] == "ideal"


# --- the CLI --------------------------------------------------------------------------


def test_the_cli_takes_the_vehicle_model_and_the_rc_throttle_and_says_which_it_flies(capsys):
    """``mavtrack sim --vehicle-model firmware|ideal --rc-throttle PWM`` (the flags
    ``mavtrack fly --sim`` passes its child); bad values exit 2 with a message."""
    import json
    import subprocess
    import sys

    from mavtrack.cli import main

    assert main(["sim", "--rc-throttle", "3000"]) == 2
    assert "--rc-throttle must be a PWM" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse's choices
        main(["sim", "--vehicle-model", "sitl"])
    out = subprocess.run(
        [sys.executable, "-m", "mavtrack", "sim", "--udp", "127.0.0.1:9", "--speedup", "max",
         "--duration", "5", "--json", "-", "--vehicle-model", "ideal", "--rc-throttle", "1500"],
        capture_output=True, text=True, timeout=30, check=True,
    )  # fmt: skip
    assert json.loads(out.stdout)["vehicle"]["model"] == "ideal"
    assert "ideal vehicle model" in out.stderr
    out = subprocess.run(
        [sys.executable, "-m", "mavtrack", "sim", "--udp", "127.0.0.1:9", "--speedup", "max",
         "--duration", "5", "--json", "-"],
        capture_output=True, text=True, timeout=30, check=True,
    )  # fmt: skip
    assert json.loads(out.stdout)["vehicle"]["model"] == "firmware"
    assert "firmware vehicle model, RC throttle 1000 us" in out.stderr
