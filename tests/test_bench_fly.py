"""``tools/bench_fly.py --quick``: a real 20 s flight at 20x over loopback UDP, measured on
both sides. Only that it measures is checked here (the figures depend on the machine's
load; docs/fly.md has them): every decision's latency, every tracking setpoint found again
at the vehicle, the jitter and missed-slot counts computed."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(90)
TOOL = Path(__file__).resolve().parents[1] / "tools" / "bench_fly.py"


def test_quick_flies_and_reports_a_row():
    out = subprocess.run(
        [sys.executable, str(TOOL), "--quick", "--json"], capture_output=True, text=True, timeout=80
    )
    assert out.returncode == 0, out.stderr
    (row,) = json.loads(out.stdout)["rows"]
    assert (row["policy"], row["speedup"], row["exit_code"]) == ("pursuit", 20.0, 0)
    assert row["decisions"] == 20 and row["vehicle_s"] == pytest.approx(20.0, abs=0.5)
    for key in ("decide_ms", "compute_ms", "tel_to_setpoint_ms", "jitter_vehicle_ms"):
        p50, p99, peak = row[key]
        assert all(math.isfinite(v) for v in (p50, p99, peak)) and p50 <= p99 <= peak, key
    assert 0 < row["decide_ms"][0] < 1000
    # the vehicle's log holds every setpoint the controller sent while tracking
    assert row["setpoints_tracking"] > 2 * row["decisions"] and row["setpoints_unmatched"] == 0
    assert row["missed_slots_vehicle"] >= 0 and row["missed_slots_controller"] >= 0
