"""Fault injection in ``mavtrack sim`` over real loopback UDP (lockstep): each fault takes
effect at its simulated time and does only what it says."""

from __future__ import annotations

import argparse

import pytest

from mavtrack.cli import CLIError
from mavtrack.cli.sim_cmd import build_config, register
from sim.mavlink.client import VehicleClient
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.geo import DEFAULT_HOME
from sim.mavlink.protocol.modes import CopterMode, Px4Mode
from sim.mavlink.server import SimConfig, SimServer
from sim.mavlink.testing import sim_and_client

pytestmark = pytest.mark.timeout(60)

TICKS_PER_S = 50
KINEMATIC = {"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "VFR_HUD"}


def lockstep(autopilot: str = "ardupilot", **faults) -> SimConfig:
    # The ideal (Eq. 1) vehicle: these tests check exact kinematics after each fault.
    return SimConfig(
        task="task1", lockstep=True, autopilot=autopilot, vehicle_model="ideal", **faults
    )


def by_source(msgs, sysid: int) -> list[str]:
    return [m.get_type() for m in msgs if m.get_srcSystem() == sysid]


def take_off(c: VehicleClient, autopilot: str, alt_m: float = 20.0) -> None:
    if autopilot == "ardupilot":
        assert c.set_mode(CopterMode.GUIDED).accepted and c.arm().accepted
        assert c.takeoff(alt_m).accepted
        c.step(round(alt_m / 2.5 * TICKS_PER_S) + TICKS_PER_S)
    else:
        assert c.arm().accepted
        p7 = DEFAULT_HOME.alt_m + alt_m
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, p7).accepted
        c.step(round(alt_m / 1.5 * TICKS_PER_S) + TICKS_PER_S)


def test_drop_target_after_stops_the_targets_broadcast_only():
    with sim_and_client(lockstep(drop_target_after_s=3.0, target_start="boot")) as (server, c):
        _, before = c.step_messages(3 * TICKS_PER_S - 1)
        # The first tick, then 4 Hz up to 2.98 s.
        assert by_source(before, 2).count("GLOBAL_POSITION_INT") == 12
        assert "FOLLOW_TARGET" in by_source(before, 2) and "HEARTBEAT" in by_source(before, 2)
        _, after = c.step_messages(5 * TICKS_PER_S)
        assert by_source(after, 2) == []
        assert by_source(after, 1).count("HEARTBEAT") == 5
        assert by_source(after, 1).count("GLOBAL_POSITION_INT") == 20
        assert server.fault_log == [(3.0, "target dropped")]
        assert server.target.step_index > 0  # the target still moves; it is only unheard


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_freeze_telemetry_after_stops_kinematics_but_not_heartbeats(autopilot):
    config = lockstep(autopilot, freeze_telemetry_after_s=30.0)
    with sim_and_client(config) as (server, c):
        take_off(c, autopilot)
        _, before = c.step_messages(round((30.0 - server.time_s) * TICKS_PER_S) - 1)
        assert set(by_source(before, 1)) >= KINEMATIC
        _, after = c.step_messages(4 * TICKS_PER_S)
        kinds = by_source(after, 1)
        assert not KINEMATIC & set(kinds)
        assert kinds.count("HEARTBEAT") == 4 and "SYS_STATUS" in kinds
        assert "EXTENDED_SYS_STATE" in kinds and "GLOBAL_POSITION_INT" in by_source(after, 2)
        # Asked for explicitly, a frozen message is ACKed but not sent.
        assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 33).accepted
        c.step(5)
        assert server.vehicle.flying  # the vehicle itself flies on


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_silence_after_stops_everything_the_vehicle_sends_but_it_still_obeys(autopilot):
    with sim_and_client(lockstep(autopilot, silence_after_s=2.0)) as (server, c):
        _, before = c.step_messages(2 * TICKS_PER_S - 1)
        assert "HEARTBEAT" in by_source(before, 1)
        ack, after = c.step_messages(5 * TICKS_PER_S)  # STEP ACKs still come
        assert ack.accepted and by_source(after, 1) == []
        assert "HEARTBEAT" in by_source(after, 2)  # the target is another system
        c.send_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        _, msgs = c.step_messages(5)
        assert server.vehicle.armed and by_source(msgs, 1) == []
        assert server.vehicle_writer.dropped > 0
        assert server.fault_log == [(2.0, "vehicle silenced")]


@pytest.mark.parametrize(
    ("autopilot", "result"),
    [("ardupilot", mavlink.MAV_RESULT_FAILED), ("px4", mavlink.MAV_RESULT_TEMPORARILY_REJECTED)],
)
def test_refuse_arm_answers_as_the_autopilot_does(autopilot, result):
    with sim_and_client(lockstep(autopilot, refuse_arm=True)) as (server, c):
        if autopilot == "ardupilot":
            assert c.set_mode(CopterMode.GUIDED).accepted
        assert c.arm().result == result
        assert not server.vehicle.armed
        c.step(TICKS_PER_S)
        assert not c.latest("HEARTBEAT").base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.parametrize(
    ("autopilot", "mode", "expected"),
    [("ardupilot", "LOITER", CopterMode.LOITER), ("px4", "POSCTL", Px4Mode.POSCTL)],
)
def test_mode_change_after_is_a_pilot_taking_over(autopilot, mode, expected):
    config = lockstep(autopilot, mode_change_after=(40.0, mode))
    with sim_and_client(config) as (server, c):
        take_off(c, autopilot)
        if autopilot == "px4":  # a stream first, then OFFBOARD
            for _ in range(5):
                c.send_velocity(5.0, 0.0, yaw_rad=0.0)
                c.step(5)
            offboard = Px4Mode.OFFBOARD
        else:
            offboard = CopterMode.GUIDED
        assert c.set_mode(offboard).accepted
        while server.time_s < 39.9 - 1e-9:
            c.send_velocity(5.0, 0.0, yaw_rad=0.0)
            c.step(5)
        assert c.latest("HEARTBEAT").custom_mode == offboard
        assert c.latest("LOCAL_POSITION_NED").vx == pytest.approx(5.0, abs=1e-3)
        for _ in range(20):  # the setpoints go on, but are no longer flown
            c.send_velocity(5.0, 0.0, yaw_rad=0.0)
            c.step(10)
        t, changed_to, reason = server.vehicle.mode_changes[-1]
        assert (t, changed_to, reason) == (pytest.approx(40.0), expected, "pilot")
        assert c.latest("HEARTBEAT").custom_mode == expected
        assert c.latest("LOCAL_POSITION_NED").vx == pytest.approx(0.0, abs=1e-6)


def parse(*argv: str) -> SimConfig:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    return build_config(parser.parse_args(["sim", *argv]))


def test_cli_flags_map_to_config_fields():
    c = parse(
        "--autopilot", "px4", "--sysid", "42", "--drop-target-after", "5",
        "--freeze-telemetry-after", "6.5", "--silence-after", "7", "--refuse-arm",
        "--mode-change-after", "8", "posctl",
    )  # fmt: skip
    assert (c.autopilot, c.sysid, c.refuse_arm) == ("px4", 42, True)
    assert (c.drop_target_after_s, c.freeze_telemetry_after_s, c.silence_after_s) == (5, 6.5, 7)
    assert c.mode_change_after == (8.0, "posctl")
    d = parse()
    assert (d.autopilot, d.sysid, d.refuse_arm) == ("ardupilot", 1, False)
    assert d.mode_change_after is None and d.silence_after_s is None


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--sysid", "2"], "--sysid"),
        (["--sysid", "0"], "--sysid"),
        (["--silence-after", "-1"], "--silence-after"),
        (["--drop-target-after", "nan"], "--drop-target-after"),
        (["--mode-change-after", "x", "LOITER"], "S must be a number"),
        (["--mode-change-after", "5", "OFFBORD"], "unknown ardupilot mode"),
        (["--autopilot", "px4", "--mode-change-after", "5", "MISSION"], "not simulated"),
    ],
)
def test_cli_rejects_bad_fault_flags(argv, message):
    with pytest.raises(CLIError, match=message):
        parse(*argv)


def test_param_flag_sets_initial_values_as_param_set_would():
    config = parse("--autopilot", "px4", "--lockstep", "--param", "com_of_loss_t=2.5")
    assert config.params == {"COM_OF_LOSS_T": 2.5}
    with sim_and_client(config) as (server, c):
        assert c.param_get("COM_OF_LOSS_T") == 2.5
        assert server.vehicle.params.offboard_loss_s == 2.5
    for bad, message in (
        ({"GUID_TIMEOUT": 5.0}, "no parameter"),
        ({"COM_OBL_RC_ACT": 9.0}, "refused"),
    ):
        with pytest.raises(ValueError, match=message):
            SimServer(lockstep("px4", params=bad))
    with pytest.raises(CLIError, match="NAME=VALUE"):
        parse("--param", "GUID_TIMEOUT")
