"""A flight's ``.rrd`` reads back with rerun's own reader, with what only a flight has."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from mavtrack.recording.readback import episode_metrics_from_file, read_entities, read_series

pytestmark = pytest.mark.timeout(120)


def rows(path, entity: str) -> int:
    """Logged rows of an entity (read_series cannot convert ns sim_time durations yet)."""
    from rerun.chunk import RrdReader

    return sum(
        c.to_record_batch().num_rows
        for c in RrdReader(str(path)).stream().collect().stream()
        if c.entity_path == entity and not c.is_static
    )


def test_a_flight_recording_reads_back_with_the_expected_entities(tmp_path):
    path = tmp_path / "flight.rrd"
    out = subprocess.run(
        [sys.executable, "-m", "mavtrack", "fly", "--sim", "--steps", "40", "--alt", "10",
         "--speedup", "10", "--record", str(path), "--json"],
        capture_output=True, text=True, timeout=100,
    )  # fmt: skip
    data = json.loads(out.stdout) if out.stdout.strip() else {"flights": [{}]}
    flight = data["flights"][0]
    assert out.returncode == 0, (out.stderr, flight.get("reason"), flight.get("events"))
    entities = read_entities(path)
    for name in (
        "/flight/world/uav", "/flight/world/target", "/flight/distance/d", "/flight/reward",
        "/flight/action", "/flight/world/target_report",
        "/flight/vn/commanded", "/flight/vn/measured", "/flight/ve/commanded",
        "/flight/ve/measured", "/flight/heading/commanded", "/flight/heading/measured",
        "/flight/speed/commanded", "/flight/speed/measured", "/flight/setpoint_rate/hz",
        "/flight/events",
    ):  # fmt: skip
        assert name in entities, name
    assert "TextLog:text" in entities["/flight/events"]
    # The metrics computed from the file are the flight's own.
    meta, per = episode_metrics_from_file(path)
    assert meta["kind"] == "flight" and meta["task"] == "task1" and meta["autopilot"] == "ardupilot"
    assert per[0]["steps"] == 40 == flight["steps"]
    assert per[0]["return"] == pytest.approx(flight["metrics"]["return"], rel=1e-5)
    # Telemetry between decisions: about 10 measured samples per decision step.
    assert rows(path, "/flight/vn/measured") > 4 * 40  # 5 Hz telemetry + each step
    _, rate = read_series(path, "/flight/setpoint_rate/hz")
    assert rate[5:, 0].mean() > 2.0  # per vehicle second (PX4 needs > 2 Hz)
    rerun = shutil.which("rerun")
    if rerun is not None:  # the rerun CLI ships with rerun-sdk
        verify = subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True,
                                text=True, timeout=60)  # fmt: skip
        assert verify.returncode == 0, verify.stderr
