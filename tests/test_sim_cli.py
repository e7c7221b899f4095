"""``mavtrack sim`` as a process: status line, real pushing to a GCS port, clean exit."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from mavtrack.cli import main
from sim.mavlink.client import VehicleClient
from sim.mavlink.protocol.modes import CopterMode
from sim.mavlink.testing import bound_udp_port

pytestmark = pytest.mark.timeout(60)


def sim_process(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "mavtrack", "sim", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_pushes_to_a_listening_gcs_and_exits_cleanly_on_sigterm(tmp_path):
    client = VehicleClient("udpin:127.0.0.1:0")
    summary = tmp_path / "summary.json"
    proc = sim_process(
        "--udp", f"127.0.0.1:{client.local_port}", "--speedup", "10", "--json", str(summary)
    )
    try:
        hb = client.wait_vehicle(timeout_s=20)  # the process pushes: no client packet needed
        assert hb.custom_mode == CopterMode.STABILIZE
        assert client.set_mode(CopterMode.GUIDED).accepted
        assert client.arm().accepted
        assert client.takeoff(50).accepted
        client.recv(
            "GLOBAL_POSITION_INT", 10, condition=lambda m: m.relative_alt > 10_000
        )  # climbing at 2.5 m/s x 10
        assert client.target_position().get_srcSystem() == 2
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        stop(proc)
        client.close()
    assert proc.returncode == 0, err
    assert "mavtrack sim: vehicle 1/1 + target 2/25 (task1" in err
    assert "10x real time" in err
    assert "stopped (SIGTERM)" in err
    data = json.loads(summary.read_text())
    assert data["reason"] == "SIGTERM" and data["vehicle"]["armed"]
    assert data["vehicle"]["mode"] == "GUIDED" and data["vehicle"]["alt_m"] > 10.0


def test_duration_ends_the_run_and_json_goes_to_stdout():
    proc = sim_process(
        "--udp", "127.0.0.1:9", "--speedup", "max", "--duration", "30", "--json", "-"
    )
    try:
        out, err = proc.communicate(timeout=30)
    finally:
        stop(proc)
    assert proc.returncode == 0, err
    data = json.loads(out)
    assert data["reason"] == "duration reached" and data["sim_time_s"] == 30.0
    assert data["ticks"] == 1500 and data["real_time_factor"] > 10


@pytest.mark.parametrize(
    "args, message",
    [
        (["--signing-key", "abcd"], "32 bytes"),
        (["--udp", "10.1.2.3:14550"], "--bind 0.0.0.0"),
        (["--task", "no-such-task"], "unknown task"),
        (["--speedup", "-3"], "--speedup must be a positive number"),
        (["--speedup", "fastest"], "--speedup must be a number or 'max', got 'fastest'"),
        (["--rate", "SR0_BOGUS=3"], "--rate"),
    ],
)
def test_user_errors_exit_2_with_a_message(args, message, capsys):
    assert main(["sim", *args]) == 2
    assert message in capsys.readouterr().err


def test_speedup_words_and_numbers_pick_the_clock():
    from sim.mavlink.clock import (
        SPEEDUP_MAX_WORDS,
        FastClock,
        LockstepClock,
        RealTimeClock,
        make_clock,
    )

    for word in (*SPEEDUP_MAX_WORDS, " MAX ", float("inf")):
        assert isinstance(make_clock(word), FastClock), word
    clock = make_clock("2.5")
    assert isinstance(clock, RealTimeClock) and clock.speedup == 2.5
    assert isinstance(make_clock(10.0, lockstep=True), LockstepClock)
    for bad in ("0", "-1", "nan", "1e400", "x2", -2.0, float("nan")):
        with pytest.raises(ValueError, match="--speedup"):
            make_clock(bad)


def stop(*procs: subprocess.Popen) -> None:
    """Kill whatever a failed or timed-out test left running, and reap it."""
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def test_a_plain_pymavlink_script_arms_flies_and_reads_the_target():
    """The script listens on a port the kernel picks (``udpin:127.0.0.1:0``), read from
    the process itself, so no other process can take it between pick and bind."""
    script = Path(__file__).resolve().parents[1] / "tools" / "sim_pymavlink_example.py"
    example = subprocess.Popen(
        [sys.executable, str(script), "--connect", "udpin:127.0.0.1:0", "--fly-s", "5"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    procs = [example]
    try:
        port = bound_udp_port(example)
        proc = sim_process("--udp", f"127.0.0.1:{port}", "--speedup", "20", "--task", "cv")
        procs.append(proc)
        out, _ = example.communicate(timeout=40)
        proc.send_signal(signal.SIGINT)  # Ctrl-C: a clean summary too
        _, err = proc.communicate(timeout=30)  # a loaded machine is slow to stop
    finally:
        stop(*procs)
    assert example.returncode == 0, out
    assert "MAV_CMD_NAV_TAKEOFF: MAV_RESULT_ACCEPTED" in out
    assert "at 50.0 m" in out and "target (system 2)" in out and "8.0 m/s" in out
    assert proc.returncode == 0 and "stopped (interrupted)" in err


def test_task_file_target_start_boot_and_physics_rate(tmp_path):
    task = tmp_path / "straight.toml"
    task.write_text(
        'name = "straight"\nseed = 3\n[uav]\nx = 0.0\ny = 0.0\n'
        "[target]\nx = 100.0\ny = 200.0\nheading_deg = 90.0\nspeed = 5.0\n"
        '[motion]\nmodel = "constant_velocity"\n'
    )
    out = tmp_path / "summary.json"
    args = ["sim", "--task", str(task), "--target-start", "boot", "--physics-hz", "100"]
    args += ["--udp", "127.0.0.1:9", "--speedup", "max", "--duration", "10", "--json", str(out)]
    assert main(args) == 0
    data = json.loads(out.read_text())
    assert data["ticks"] == 1000 and data["target"]["steps"] == 10
    assert data["target"]["east_m"] == pytest.approx(150.0)  # 10 s east at 5 m/s
    assert data["target"]["north_m"] == pytest.approx(200.0)


def test_bound_udp_port_reads_the_childs_own_port_or_says_it_has_none():
    child = subprocess.Popen(
        [sys.executable, "-c", "import socket, sys; s = socket.socket(socket.AF_INET, "
         "socket.SOCK_DGRAM); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1], flush=True);"
         " sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert bound_udp_port(child) == int(child.stdout.readline())
    finally:
        child.stdin.close()
        child.wait(timeout=10)
    quiet = subprocess.Popen([sys.executable, "-c", "pass"])
    with pytest.raises(RuntimeError, match="exited"):
        bound_udp_port(quiet)
