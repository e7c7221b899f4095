"""The PX4 persona of ``mavtrack sim`` over real loopback UDP (lockstep, so timings are
exact in simulated time): heartbeat, DO_SET_MODE with PX4's params, OFFBOARD rules,
offboard loss, takeoff, and a vehicle with a system id other than 1."""

from __future__ import annotations

import math

import pytest

from sim.mavlink.client import VehicleClient
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.geo import DEFAULT_HOME
from sim.mavlink.protocol.modes import Autopilot, CopterMode, Px4Mode, px4_custom_mode
from sim.mavlink.server import SimConfig
from sim.mavlink.testing import sim_and_client

pytestmark = pytest.mark.timeout(60)

PX4 = SimConfig(task="task1", lockstep=True, autopilot="px4", vehicle_model="ideal")
"""The ideal (Eq. 1) vehicle: these tests check exact kinematics."""
TICKS_PER_S = 50
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED


def heartbeat(c: VehicleClient):
    """The vehicle's heartbeat after one more second."""
    c.step(TICKS_PER_S)
    return c.latest("HEARTBEAT")


def do_set_mode(c: VehicleClient, p1: float, p2: float, p3: float = 0.0) -> int:
    return c.command(mavlink.MAV_CMD_DO_SET_MODE, p1, p2, p3).result


def takeoff_amsl(c: VehicleClient, alt_amsl: float) -> int:
    return c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt_amsl).result


def stream(c: VehicleClient, seconds: float, vn: float = 5.0, ve: float = 0.0) -> None:
    """Setpoints at 10 Hz of vehicle time for ``seconds``."""
    for _ in range(round(seconds * 10)):
        c.send_velocity(vn, ve, yaw_rad=math.atan2(ve, vn))
        c.step(TICKS_PER_S // 10)


def airborne_in_hold(c: VehicleClient, alt_m: float = 20.0) -> None:
    assert c.arm().accepted
    assert takeoff_amsl(c, DEFAULT_HOME.alt_m + alt_m) == ACCEPTED
    c.step(math.ceil(alt_m / 1.5 * TICKS_PER_S) + TICKS_PER_S)
    assert c.latest("HEARTBEAT").custom_mode == Px4Mode.HOLD


def test_heartbeat_is_px4s():
    with sim_and_client(PX4) as (_, c):
        hb = heartbeat(c)
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert hb.type == mavlink.MAV_TYPE_QUADROTOR
        assert Autopilot.from_heartbeat(hb.autopilot) is Autopilot.PX4
        # Boots in HOLD (AUTO.LOITER): main 4 << 16 | sub 3 << 24; AUTO | STABILIZE | GUIDED.
        assert hb.custom_mode == (4 << 16) | (3 << 24) == 50593792
        assert hb.base_mode == 1 | 4 | 8 | 16
        assert hb.system_status == mavlink.MAV_STATE_STANDBY
        assert c.arm().accepted
        hb = heartbeat(c)
        # Armed on the ground: PX4's system_status follows arming, not the landed state.
        assert hb.base_mode == 1 | 4 | 8 | 16 | 128
        assert hb.system_status == mavlink.MAV_STATE_ACTIVE
        assert c.set_mode(Px4Mode.POSCTL).accepted
        hb = heartbeat(c)
        assert hb.custom_mode == 3 << 16 and hb.base_mode == 1 | 8 | 16 | 64 | 128
        assert c.set_mode(Px4Mode.STABILIZED).accepted
        assert heartbeat(c).base_mode == 1 | 16 | 64 | 128
        params = c.param_list()
        assert params["MAV_SYS_ID"] == 1 and params["COM_OF_LOSS_T"] == 1.0
        assert params["COM_OBL_RC_ACT"] == 5 and "GUID_TIMEOUT" not in params
        version = c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
        assert version.accepted
        assert c.recv("AUTOPILOT_VERSION").flight_sw_version >> 16 == (1 << 8) | 14


def test_do_set_mode_takes_px4_main_and_sub_modes():
    with sim_and_client(PX4) as (server, c):
        custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        for main, sub, mode in (
            (3, 0, Px4Mode.POSCTL),
            (4, 3, Px4Mode.HOLD),
            (2, 0, Px4Mode.ALTCTL),
            (4, 5, Px4Mode.RTL),
            (4, 6, Px4Mode.LAND),
            (1, 0, Px4Mode.MANUAL),
        ):
            assert do_set_mode(c, custom, main, sub) == ACCEPTED
            assert heartbeat(c).custom_mode == mode == px4_custom_mode(main, sub)
        assert do_set_mode(c, custom, 4, 3) == ACCEPTED
        # AUTO with an unknown sub mode is refused; an unknown main mode is ACCEPTED and
        # changes nothing, as PX4's commander does.
        assert do_set_mode(c, custom, 4, 9) == REJECTED
        assert do_set_mode(c, custom, 42, 0) == ACCEPTED
        assert heartbeat(c).custom_mode == Px4Mode.HOLD
        # ArduPilot's GUIDED request (param2 = 4) means AUTO / MISSION on PX4: no mission.
        assert do_set_mode(c, custom, CopterMode.GUIDED) == REJECTED
        assert do_set_mode(c, 0, 3) == mavlink.MAV_RESULT_ACCEPTED  # no flags: no change
        assert heartbeat(c).custom_mode == Px4Mode.HOLD
        # Without CUSTOM_MODE_ENABLED, base-mode flags choose: MANUAL_INPUT | GUIDED = POSCTL.
        assert do_set_mode(c, 64 | 8, 0) == ACCEPTED
        assert heartbeat(c).custom_mode == Px4Mode.POSCTL
        # SET_MODE (message 11) becomes a DO_SET_MODE, ACKed as command 176.
        c.mav.set_mode_send(1, custom, Px4Mode.HOLD)
        ack = c.recv("COMMAND_ACK")
        assert ack.command == mavlink.MAV_CMD_DO_SET_MODE and ack.result == ACCEPTED
        assert server.vehicle.mode == Px4Mode.HOLD
        assert c.modes().name(heartbeat(c).custom_mode) == "HOLD"


def test_offboard_is_refused_without_a_setpoint_stream_and_accepted_with_one():
    with sim_and_client(PX4) as (_, c):
        airborne_in_hold(c)
        assert c.set_mode(Px4Mode.OFFBOARD).result == REJECTED
        c.send_velocity(5.0, 0.0, yaw_rad=0.0)
        c.step(round(1.1 * TICKS_PER_S))  # the only setpoint is older than COM_OF_LOSS_T
        assert c.set_mode(Px4Mode.OFFBOARD).result == REJECTED
        assert heartbeat(c).custom_mode == Px4Mode.HOLD
        stream(c, 1.0)
        assert c.set_mode(Px4Mode.OFFBOARD).accepted
        hb = heartbeat(c)
        assert hb.custom_mode == Px4Mode.OFFBOARD == 393216


def test_setpoints_are_flown_only_in_offboard():
    with sim_and_client(PX4) as (server, c):
        airborne_in_hold(c)
        n0 = c.latest("LOCAL_POSITION_NED").x
        stream(c, 3.0)  # received (they are the offboard signal) but not flown in HOLD
        lp = c.latest("LOCAL_POSITION_NED")
        assert abs(lp.x - n0) < 1e-6 and math.hypot(lp.vx, lp.vy) < 1e-6
        assert server.events.counts["setpoints_held"] == 30  # routine on PX4, not "ignored"
        assert "setpoint_ignored" not in server.events.counts
        assert c.set_mode(Px4Mode.OFFBOARD).accepted
        stream(c, 3.0)  # 3 s at up to 2 m/s^2 toward 5 m/s
        lp = c.latest("LOCAL_POSITION_NED")
        assert lp.vx == pytest.approx(5.0, abs=1e-3) and lp.x - n0 > 5.0
        assert c.set_mode(Px4Mode.POSCTL).accepted  # a pilot's mode: setpoints not flown
        stream(c, 4.0)
        assert math.hypot(c.latest("LOCAL_POSITION_NED").vx, 0) < 1e-6


def offboard_loss_reaction_s(c: VehicleClient, server) -> tuple[float, int]:
    """Stop the stream in OFFBOARD; seconds of vehicle time to the mode change, and the mode."""
    stream(c, 1.0)
    assert c.set_mode(Px4Mode.OFFBOARD).accepted
    stream(c, 2.0)
    last = server.vehicle.last_setpoint_s
    mode = server.vehicle.mode
    while mode == Px4Mode.OFFBOARD:
        c.step(1)
        mode = server.vehicle.mode
        assert server.time_s - last < 10.0
    t, changed_to, reason = server.vehicle.mode_changes[-1]
    assert reason == "offboard loss" and changed_to == mode
    return t - last, mode


def test_offboard_loss_after_com_of_loss_t_switches_to_hold():
    with sim_and_client(PX4) as (server, c):
        airborne_in_hold(c)
        reaction, mode = offboard_loss_reaction_s(c, server)
        assert mode == Px4Mode.HOLD
        assert reaction == pytest.approx(1.0, abs=1.5 / TICKS_PER_S)  # COM_OF_LOSS_T = 1 s
        assert heartbeat(c).custom_mode == Px4Mode.HOLD
        assert server.events.counts["mode_offboard_loss"] == 1
        # Both parameters are live: 2.5 s, then LAND (COM_OBL_RC_ACT 4).
        assert c.param_set("COM_OF_LOSS_T", 2.5) == 2.5
        assert c.param_set("COM_OBL_RC_ACT", 4) == 4
        assert c.param_set("COM_OBL_RC_ACT", 4.5) == 4  # whole numbers only
        reaction, mode = offboard_loss_reaction_s(c, server)
        assert mode == Px4Mode.LAND
        assert reaction == pytest.approx(2.5, abs=1.5 / TICKS_PER_S)


def test_takeoff_is_auto_takeoff_then_hold_at_an_amsl_altitude():
    with sim_and_client(PX4) as (server, c):
        # Accepted disarmed: the mode becomes AUTO.TAKEOFF and it climbs once armed.
        assert takeoff_amsl(c, DEFAULT_HOME.alt_m + 30.0) == ACCEPTED
        hb = heartbeat(c)
        assert hb.custom_mode == Px4Mode.AUTO_TAKEOFF == (4 << 16) | (2 << 24)
        assert c.latest("GLOBAL_POSITION_INT").relative_alt == 0
        assert c.arm().accepted
        c.step(10 * TICKS_PER_S)  # MPC_TKO_SPEED 1.5 m/s
        assert c.latest("GLOBAL_POSITION_INT").relative_alt == pytest.approx(15_000, abs=60)
        assert c.latest("HEARTBEAT").custom_mode == Px4Mode.AUTO_TAKEOFF
        c.step(11 * TICKS_PER_S)
        assert c.latest("GLOBAL_POSITION_INT").relative_alt == 30_000
        assert c.latest("HEARTBEAT").custom_mode == Px4Mode.HOLD
        t, mode, reason = server.vehicle.mode_changes[-1]
        assert (mode, reason) == (Px4Mode.HOLD, "takeoff done")
        assert t == pytest.approx(30.0 / 1.5 + 1.0, abs=0.05)  # 1 s before arming
        # Altitude is AMSL: a relative 50 is below home, and it never descends
        # ("Already higher than takeoff altitude"); NaN is the present altitude +
        # MIS_TAKEOFF_ALT (navigator/takeoff.cpp set_takeoff_position).
        assert c.param_set("MIS_TAKEOFF_ALT", 6.0) == 6.0
        assert takeoff_amsl(c, 50.0) == ACCEPTED
        c.step(2 * TICKS_PER_S)
        assert server.vehicle.alt_m == pytest.approx(30.0)
        assert server.vehicle.mode == Px4Mode.HOLD
        assert takeoff_amsl(c, float("nan")) == ACCEPTED
        c.step(5 * TICKS_PER_S)
        assert server.vehicle.alt_m == pytest.approx(36.0)
        assert server.vehicle.mode == Px4Mode.HOLD


def test_land_disarms_and_returns_to_hold_and_arming_rules():
    with sim_and_client(PX4) as (server, c):
        assert c.set_mode(Px4Mode.LAND).accepted
        assert c.arm().result == REJECTED  # no arming in LAND or RTL
        assert c.set_mode(Px4Mode.OFFBOARD).result == REJECTED  # no stream
        assert c.set_mode(Px4Mode.HOLD).accepted
        airborne_in_hold(c, 5.0)
        disarm = c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        assert disarm.result == REJECTED  # in the air
        assert c.command(mavlink.MAV_CMD_NAV_LAND).accepted
        c.step(12 * TICKS_PER_S)
        assert not server.vehicle.armed and not server.vehicle.flying
        hb = c.latest("HEARTBEAT")
        assert hb.custom_mode == Px4Mode.HOLD and hb.system_status == mavlink.MAV_STATE_STANDBY


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_vehicle_with_sysid_7(autopilot):
    config = SimConfig(task="task1", lockstep=True, autopilot=autopilot, sysid=7)
    with sim_and_client(config) as (server, c):
        assert c.vehicle_sysid == 7
        assert c.latest("HEARTBEAT", 7).get_srcSystem() == 7
        name = "SYSID_THISMAV" if autopilot == "ardupilot" else "MAV_SYS_ID"
        assert c.param_get(name) == 7
        assert c.param_set(name, 1) == 7  # read-only
        assert c.arm().accepted
        # A command for system 1 is not for this vehicle: no ACK, and counted.
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
        c.step(5)
        assert server.events.counts["not_for_vehicle"] >= 1 and server.vehicle.armed
        hb = heartbeat(c)
        assert hb.get_srcSystem() == 7 and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    with pytest.raises(ValueError, match="sysid"), sim_and_client(config, sysid=2):
        pass


def test_a_starved_simulator_slips_instead_of_timing_out_a_timely_stream():
    """After the host starved the loop for 2 s, the backlog is not run in one batch (that
    would stamp the setpoints that queued meanwhile 2 s late and fire the offboard loss):
    simulated time slips, and the summary says by how much."""
    from sim.mavlink.clock import RealTimeClock
    from sim.mavlink.server import SimServer
    from sim.mavlink.vehicle import VelocityTarget

    now = [0.0]
    wall = lambda: now[0]  # noqa: E731
    server = SimServer(PX4, clock=RealTimeClock(1.0, wall=wall), wall=wall)
    try:
        v = server.vehicle
        assert v.arm(True) == 0 and v.takeoff(DEFAULT_HOME.alt_m + 5.0, DEFAULT_HOME.alt_m) == 0
        setpoint = VelocityTarget(3.0, 0.0, 0.0)

        def serve(wall_s: float, setpoints: bool = True) -> None:
            now[0] += wall_s
            if setpoints:
                server.setpoints.vehicle.set_velocity_target(setpoint)
            server.run_due_ticks(max_ticks=TICKS_PER_S)

        for _ in range(80):  # 8 s: the climb, then HOLD
            serve(0.1, setpoints=False)
        for _ in range(5):
            serve(0.1)
        assert v.set_mode(Px4Mode.OFFBOARD) == 0
        for _ in range(10):
            serve(0.1)
        t0 = server.time_s
        serve(2.0)  # starved 2 s wall; the queued setpoint is read first, then the ticks
        assert server.time_s - t0 == pytest.approx(0.2, abs=0.021)
        for _ in range(10):
            serve(0.1)
        assert v.mode == Px4Mode.OFFBOARD
        assert server.summary().clock_slipped_s == pytest.approx(1.8, abs=0.03)
        assert "clock slipped 1.8" in server.summary().one_line()
    finally:
        server.close()
