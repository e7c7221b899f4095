"""``mavtrack sim`` over real loopback UDP with pymavlink clients (lockstep, so fast)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.mavlink.client import ClientTimeout, VehicleClient
from sim.mavlink.link import parse_address
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.geo import to_e7
from sim.mavlink.protocol.ids import is_vehicle_heartbeat
from sim.mavlink.protocol.modes import CopterMode
from sim.mavlink.server import SimConfig, SimServer
from sim.mavlink.services.heartbeat import TARGET_COMPID
from sim.mavlink.testing import SimThread, fly_policy_lockstep, sim_and_client
from sim.tasks import get_task

pytestmark = pytest.mark.timeout(60)

LOCKSTEP = SimConfig(task="task1", lockstep=True, vehicle_model="ideal")
"""The ideal (Eq. 1) vehicle: these tests compare with the env one for one."""
TICKS_PER_S = 50


def take_off(c: VehicleClient, alt_m: float = 50.0) -> None:
    assert c.set_mode(CopterMode.GUIDED).accepted
    assert c.arm().accepted
    assert c.takeoff(alt_m).accepted
    c.step(round(alt_m / 2.5 * TICKS_PER_S))


def lpos(c: VehicleClient):
    return c.latest("LOCAL_POSITION_NED")


def test_seen_as_a_vehicle_and_the_target_is_not():
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
    port = conn.port.getsockname()[1]
    runner = SimThread(SimServer(dataclasses.replace(LOCKSTEP, push=[("127.0.0.1", port)])))
    runner.start()
    try:
        beats = []
        while len({m.get_srcSystem() for m in beats}) < 2:
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
            assert m is not None, "no heartbeats"
            beats.append(m)
        # The target's heartbeat comes first, yet pymavlink locks onto the vehicle.
        assert beats[0].get_srcSystem() == 2
        assert conn.target_system == 1
        tgt, veh = beats[0], next(m for m in beats if m.get_srcSystem() == 1)
        assert tgt.get_srcComponent() == TARGET_COMPID
        assert tgt.autopilot == mavlink.MAV_AUTOPILOT_INVALID
        assert not conn.probably_vehicle_heartbeat(tgt) and not is_vehicle_heartbeat(tgt)
        assert veh.get_srcComponent() == 1
        assert veh.type == mavlink.MAV_TYPE_QUADROTOR
        assert veh.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert veh.base_mode == 1 | 16 | 64 and veh.custom_mode == 0
        assert veh.system_status == mavlink.MAV_STATE_STANDBY
    finally:
        runner.stop()
        conn.close()


def test_heartbeat_reports_mode_armed_and_in_air_at_1_hz():
    with sim_and_client(LOCKSTEP) as (_, c):
        take_off(c)
        _, msgs = c.step_messages(10 * TICKS_PER_S)
        beats = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
        assert len(beats) == 10
        hb = beats[-1]
        assert hb.custom_mode == CopterMode.GUIDED
        assert hb.base_mode == 1 | 16 | 64 | 8 | 128
        assert hb.system_status == mavlink.MAV_STATE_ACTIVE
        assert c.latest("EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
        sys_status = c.latest("SYS_STATUS")
        gps = mavlink.MAV_SYS_STATUS_SENSOR_GPS
        prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        assert sys_status.onboard_control_sensors_present & gps
        assert sys_status.onboard_control_sensors_health & (gps | prearm) == gps | prearm


def test_takeoff_needs_guided_and_armed():
    with sim_and_client(LOCKSTEP) as (_, c):
        assert c.takeoff(50).result == mavlink.MAV_RESULT_FAILED  # STABILIZE, disarmed
        assert c.set_mode(CopterMode.GUIDED).accepted
        assert c.takeoff(50).result == mavlink.MAV_RESULT_FAILED  # disarmed
        assert c.set_mode(CopterMode.LAND).accepted
        assert c.arm().result == mavlink.MAV_RESULT_FAILED  # LAND does not allow arming


def test_arm_guided_takeoff_fly_by_velocity_and_yaw_then_guid_timeout_stops():
    with sim_and_client(LOCKSTEP) as (srv, c):
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE):
            ack = c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 20_000)
            assert ack.accepted  # 50 Hz: the latest sample is the step's last tick
        assert c.set_mode(CopterMode.GUIDED).accepted and c.arm().accepted
        assert c.takeoff(50).accepted
        c.step(10 * TICKS_PER_S)
        assert -lpos(c).z == pytest.approx(25.0, abs=0.01)  # 2.5 m/s climb
        assert lpos(c).vz == pytest.approx(-2.5)
        c.step(10 * TICKS_PER_S)
        assert -lpos(c).z == pytest.approx(50.0, abs=1e-3)
        gpi = c.latest("GLOBAL_POSITION_INT")
        assert gpi.relative_alt == 50_000 and gpi.alt == 584_000 + 50_000
        n0 = lpos(c).x

        # velocity + yaw (2503): 5 m/s north; 2.5 s of 2 m/s^2 ramp then cruise. Eq. 1 at
        # dt = 0.02 s moves by the new speed each tick: sum of min(0.04 k, 5) x 0.02 m.
        for _ in range(10):
            c.send_velocity(5.0, 0.0, yaw_rad=0.0)
            c.step(25)
        p = lpos(c)
        expected = sum(min(0.04 * k, 5.0) for k in range(1, 251)) * 0.02  # 18.80 m
        assert p.x - n0 == pytest.approx(expected, abs=2e-3)
        assert (p.vx, p.vy) == pytest.approx((5.0, 0.0), abs=1e-4)

        # turn east at the 3 rad/s limit: pi/2 takes 0.52 s
        c.send_velocity(0.0, 5.0, yaw_rad=math.pi / 2)
        c.step(10)
        assert c.latest("ATTITUDE").yaw == pytest.approx(0.6, abs=1e-4)
        assert c.latest("ATTITUDE").yawspeed == pytest.approx(3.0)
        c.step(40)
        assert c.latest("ATTITUDE").yaw == pytest.approx(math.pi / 2, abs=1e-4)
        assert lpos(c).vy == pytest.approx(5.0, abs=1e-3)

        # velocity + yaw rate (1479): heading advances at the commanded 0.5 rad/s
        yaw0 = c.latest("ATTITUDE").yaw
        c.send_velocity(0.0, 5.0, yaw_rate_rad_s=0.5)
        c.step(TICKS_PER_S)
        assert c.latest("ATTITUDE").yaw - yaw0 == pytest.approx(0.5, abs=1e-4)

        # velocity only (3527): it turns to the course of the velocity, here south
        for _ in range(4):
            c.send_velocity(-3.0, 0.0)
            c.step(TICKS_PER_S)
        assert abs(c.latest("ATTITUDE").yaw) == pytest.approx(math.pi, abs=1e-3)
        assert (lpos(c).vx, lpos(c).vy) == pytest.approx((-3.0, 0.0), abs=1e-3)

        # BODY_NED: 4 m/s forward and yaw 0 relative keeps the heading
        for _ in range(2):
            c.send_velocity(4.0, 0.0, yaw_rad=0.0, frame=mavlink.MAV_FRAME_BODY_NED)
            c.step(TICKS_PER_S)
        assert (lpos(c).vx, lpos(c).vy) == pytest.approx((-4.0, 0.0), abs=1e-3)

        # no fresh setpoint: GUID_TIMEOUT (3 s after the last one, sent 1 s ago), then a
        # 2 m/s^2 stop (2 s from 4 m/s)
        c.step(2 * TICKS_PER_S - 1)
        assert math.hypot(lpos(c).vx, lpos(c).vy) == pytest.approx(4.0, abs=1e-3)
        c.step(2 * TICKS_PER_S + 2)
        assert math.hypot(lpos(c).vx, lpos(c).vy) == 0.0
        x_stop = lpos(c).x
        c.step(5 * TICKS_PER_S)
        assert lpos(c).x == x_stop and -lpos(c).z == pytest.approx(50.0)
        assert srv.events.counts["setpoints"] == 18


def test_every_command_is_acked_with_the_requesters_ids():
    client = VehicleClient("udpin:127.0.0.1:0", source_system=245, source_component=190)
    runner = SimThread(
        SimServer(dataclasses.replace(LOCKSTEP, push=[("127.0.0.1", client.local_port)]))
    ).start()
    try:
        client.wait_vehicle()
        cases = [
            (mavlink.MAV_CMD_DO_SET_MODE, (1, 4), mavlink.MAV_RESULT_ACCEPTED),
            (mavlink.MAV_CMD_DO_SET_MODE, (1, 3), mavlink.MAV_RESULT_FAILED),  # AUTO
            (mavlink.MAV_CMD_DO_SET_MODE, (0, 4), mavlink.MAV_RESULT_DENIED),  # no custom flag
            (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (float("nan"),), mavlink.MAV_RESULT_DENIED),
            (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), mavlink.MAV_RESULT_ACCEPTED),
            (
                mavlink.MAV_CMD_NAV_TAKEOFF,
                (0, 0, 0, 0, 0, 0, float("inf")),
                mavlink.MAV_RESULT_DENIED,
            ),
            (mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 20), mavlink.MAV_RESULT_ACCEPTED),
            (mavlink.MAV_CMD_REQUEST_MESSAGE, (9999,), mavlink.MAV_RESULT_UNSUPPORTED),
            (mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, (33,), mavlink.MAV_RESULT_ACCEPTED),
            (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (77777, 1000), mavlink.MAV_RESULT_DENIED),
            (mavlink.MAV_CMD_CONDITION_YAW, (90,), mavlink.MAV_RESULT_UNSUPPORTED),
            (mavlink.MAV_CMD_DO_SET_SERVO, (1, 1500), mavlink.MAV_RESULT_UNSUPPORTED),
            (mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, (), mavlink.MAV_RESULT_UNSUPPORTED),
            (mavlink.MAV_CMD_DO_START_MAG_CAL, (), mavlink.MAV_RESULT_UNSUPPORTED),
            (50123, (), mavlink.MAV_RESULT_UNSUPPORTED),
            (mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, (), mavlink.MAV_RESULT_ACCEPTED),
            (mavlink.MAV_CMD_NAV_LAND, (), mavlink.MAV_RESULT_ACCEPTED),
            (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0,), mavlink.MAV_RESULT_FAILED),  # flying
        ]
        for use_int in (False, True):
            for cmd, params, expected in cases:
                if use_int and cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
                    continue  # already flying after the COMMAND_LONG pass
                client.drain()
                if use_int:
                    p = list(params) + [0.0] * (7 - len(params))
                    if not all(math.isfinite(v) for v in p[4:6]):
                        continue
                    client.mav.command_int_send(
                        1, 1, 0, cmd, 0, 0, p[0], p[1], p[2], p[3], int(p[4]), int(p[5]), p[6]
                    )
                else:
                    client.mav.command_long_send(1, 1, cmd, 0, *params, *[0.0] * (7 - len(params)))
                ack = client.recv("COMMAND_ACK", 2.0, condition=lambda m, c=cmd: m.command == c)
                assert ack.result == expected, (cmd, params, use_int)
                assert (ack.target_system, ack.target_component) == (245, 190)
            client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4)
        # the SET_MODE message (MAVProxy, older GCSs) is ACKed with command = 11
        client.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.LOITER)
        ack = client.recv("COMMAND_ACK", 2.0, condition=lambda m: m.command == 11)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert client.recv("HEARTBEAT").custom_mode == CopterMode.LOITER
        # REQUEST_MESSAGE answers with the message itself
        assert client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148).accepted
        av = client.recv("AUTOPILOT_VERSION", 2.0)
        assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 242).accepted
        home = client.recv("HOME_POSITION", 2.0)
        cfg = LOCKSTEP.home
        assert (home.latitude, home.longitude) == (to_e7(cfg.lat_deg), to_e7(cfg.lon_deg))
        assert client.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 32).accepted
        assert client.latest("MESSAGE_INTERVAL").interval_us == 250_000  # sent before the ACK
    finally:
        runner.stop()
        client.close()


def count(msgs, name, sysid=1):
    return sum(1 for m in msgs if m.get_type() == name and m.get_srcSystem() == sysid)


def test_stream_rates_follow_set_message_interval_and_request_data_stream():
    with sim_and_client(LOCKSTEP) as (_, c):
        lpn = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
        ten_s = 10 * TICKS_PER_S
        c.step(1)  # past t = 0, when every stream sends its first message
        _, msgs = c.step_messages(ten_s)
        assert count(msgs, "LOCAL_POSITION_NED") == 40  # SR0_POSITION default 4 Hz
        assert count(msgs, "GLOBAL_POSITION_INT", sysid=2) == 40  # target, 4 Hz
        assert count(msgs, "FOLLOW_TARGET", sysid=2) == 40
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 100_000).accepted
        assert count(c.step_messages(ten_s)[1], "LOCAL_POSITION_NED") == 100
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, -1).accepted
        assert count(c.step_messages(ten_s)[1], "LOCAL_POSITION_NED") == 0
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 0).accepted
        c.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 2, 1)
        assert c.param_get("SR0_POSITION") == 2.0
        msgs = c.step_messages(ten_s)[1]
        assert count(msgs, "LOCAL_POSITION_NED") == 20
        assert count(msgs, "GLOBAL_POSITION_INT") == 20
        c.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 0, 0)
        msgs = c.step_messages(ten_s)[1]
        assert count(msgs, "ATTITUDE") == 0 and count(msgs, "SYS_STATUS") == 0
        assert count(msgs, "HEARTBEAT") == 10  # heartbeats are not a stream


def test_parameter_protocol_round_trips():
    with sim_and_client(LOCKSTEP) as (srv, c):
        params = c.param_list()
        assert params["GUID_TIMEOUT"] == 3.0
        assert params["LIM_SPEED_MAX"] == 20.0 and params["LIM_ACCEL_MAX"] == 2.0
        assert params["LIM_YAWRATE_MAX"] == 3.0 and params["SR0_POSITION"] == 4.0
        assert len(params) == len(srv.params)
        c.mav.param_request_read_send(1, 1, b"", 0)
        first = c.recv("PARAM_VALUE")
        assert first.param_index == 0 and first.param_count == len(params)
        assert c.param_set("GUID_TIMEOUT", 1.5) == 1.5
        assert c.param_get("GUID_TIMEOUT") == 1.5
        assert c.param_set("GUID_TIMEOUT", 1e6) == 1.5  # out of range: unchanged
        assert c.param_set("GUID_TIMEOUT", float("nan")) == 1.5
        assert c.param_set("SYSID_THISMAV", 7) == 1.0  # read-only
        c.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
        with pytest.raises(ClientTimeout):
            c.recv("PARAM_VALUE", 0.3)
        assert srv.events.counts["param_unknown"] == 1
        assert srv.events.counts["param_rejected"] == 3
        # the new GUID_TIMEOUT and speed limit are flown
        assert c.param_set("LIM_SPEED_MAX", 6.0) == 6.0
        take_off(c)
        c.send_velocity(10.0, 0.0, yaw_rad=0.0)
        c.step(75)  # 1.5 s: fresh, accelerating
        assert lpos(c).vx == pytest.approx(3.0, abs=1e-3)
        c.step(100)  # timed out after 1.5 s: braking at 2 m/s^2 to 0
        assert lpos(c).vx == pytest.approx(0.0, abs=1e-3)
        for _ in range(6):
            c.send_velocity(10.0, 0.0, yaw_rad=0.0)
            c.step(TICKS_PER_S)
        assert lpos(c).vx == pytest.approx(6.0, abs=1e-3)  # LIM_SPEED_MAX


def test_mission_list_is_empty():
    with sim_and_client(LOCKSTEP) as (_, c):
        c.mav.mission_request_list_send(1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
        assert c.recv("MISSION_COUNT").count == 0


def test_setpoints_outside_guided_nan_and_unknown_frames_are_not_flown():
    with sim_and_client(LOCKSTEP) as (srv, c):
        take_off(c)
        assert c.set_mode(CopterMode.LOITER).accepted
        c.send_velocity(5.0, 0.0, yaw_rad=0.0)
        c.step(TICKS_PER_S)
        assert lpos(c).vx == 0.0  # ignored outside GUIDED
        assert srv.events.counts["setpoint_ignored"] == 1
        assert c.set_mode(CopterMode.GUIDED).accepted
        c.send_velocity(5.0, 0.0, yaw_rad=0.0)
        c.step(TICKS_PER_S)
        c.send_velocity(float("nan"), 0.0, yaw_rad=0.0)  # ArduCopter stops (mode_guided.init)
        c.send_velocity(1.0, 0.0, yaw_rad=float("inf"))  # dropped
        c.step(TICKS_PER_S)
        assert lpos(c).vx == pytest.approx(0.0, abs=1e-3)  # 2 m/s - 2 m/s^2 x 1 s
        assert srv.events.counts["setpoint_nonfinite"] == 2
        c.send_velocity(100.0, 0.0, yaw_rad=0.0)  # out of range: clipped to 20 m/s
        c.step(TICKS_PER_S)
        assert srv.events.counts["setpoint_clipped"] == 1
        assert lpos(c).vx == pytest.approx(2.0, abs=1e-3)
        # an acceleration target is not simulated: counted, ignored
        c.mav.set_position_target_local_ned_send(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0C3F, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0
        )
        # an unknown frame brakes, as in ArduPilot
        c.mav.set_position_target_local_ned_send(
            0, 1, 1, mavlink.MAV_FRAME_GLOBAL, 0x09C7, 0, 0, 0, 5, 0, 0, 0, 0, 0, 0, 0
        )
        c.step(TICKS_PER_S)
        assert lpos(c).vx == pytest.approx(0.0, abs=1e-3)  # 2 m/s - 2 m/s^2 x 1 s
        assert srv.events.counts["setpoint_unsupported_mask"] == 1
        assert srv.events.counts["setpoint_unknown_frame"] == 1


def test_listen_accepts_clients_that_speak_first():
    server = SimServer(dataclasses.replace(LOCKSTEP, push=[], listen=parse_address("127.0.0.1:0")))
    host, port = server.link.listen_local
    runner = SimThread(server).start()
    client = VehicleClient(f"udpout:{host}:{port}")
    try:
        client.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert client.set_mode(CopterMode.GUIDED).accepted  # answered on the listen socket
        client.wait_vehicle(timeout_s=3.0)  # and heartbeats follow (1 Hz wall in lockstep)
    finally:
        runner.stop()
        client.close()


@pytest.mark.parametrize("name", ["task1", "task2"])
def test_a_policy_flies_the_same_here_as_in_the_env(name):
    """Pursuit closed-loop, 300 decision steps: env vs MAVLink sim (docs/sim.md figures)."""
    from mavtrack.env import TrackingEnv, scale_action
    from mavtrack.pursuit import PursuitPolicy

    steps = 300
    task = get_task(name)
    task = dataclasses.replace(task, uav=dataclasses.replace(task.uav, speed=0.0))
    env = TrackingEnv(task)
    obs, _ = env.reset(seed=task.seed)
    policy = PursuitPolicy()
    policy.reset(1)
    uav, tgt = [env.world.uav[0].copy()], [env.world.target[0, :2].copy()]
    for _ in range(steps):
        obs, *_ = env.step(policy.act(obs)[0])
        uav.append(env.world.uav[0].copy())
        tgt.append(env.world.target[0, :2].copy())
    uav, tgt = np.array(uav), np.array(tgt)

    policy.reset(1)

    def controls(o):
        omega, n = scale_action(policy.act(o)[0], task)
        return float(omega), float(n)

    with sim_and_client(dataclasses.replace(LOCKSTEP, task=task)) as (srv, c):
        ep = fly_policy_lockstep(c, controls, task, steps, srv.config.home)
    uav_dev = np.hypot(*(ep.uav[:, :2] - uav[:, :2]).T)
    tgt_dev = np.hypot(*(ep.target - tgt).T)
    d_env = np.hypot(*(uav[:, :2] - tgt).T)
    d_sim = np.hypot(*(ep.uav[:, :2] - ep.target).T)
    assert tgt_dev.max() < 0.02  # the same target, to the 1e-7 degree of lat/lon
    assert uav_dev.max() < 15.0
    assert abs(d_sim.mean() - d_env.mean()) < 5.0
    assert abs((d_sim < 100).mean() - (d_env < 100).mean()) < 0.02
