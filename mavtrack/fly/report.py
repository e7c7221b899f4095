"""What a flight reports: the live status line, the metrics table, the JSON form.

The metrics are :mod:`mavtrack.metrics` on the decision-step distances d_1..d_T and
Eq. 9 rewards r_1..r_T, the same definitions as ``mavtrack eval``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mavtrack.fly.flight import FlightResult, Status
from mavtrack.metrics import episode_metrics, json_safe, summarize


def flight_metrics(result: FlightResult, capture_radius_m: float = 100.0) -> dict[str, Any] | None:
    """:func:`mavtrack.metrics.episode_metrics` of the flight; None before step 1."""
    if not result.distances:
        return None
    return episode_metrics(result.distances, result.rewards, capture_radius_m)


def percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def flight_dict(result: FlightResult, capture_radius_m: float = 100.0) -> dict[str, Any]:
    """One flight as JSON-ready data (``--json``)."""
    c = result.counters
    vt = max(result.vehicle_time_s, 1e-9)
    return json_safe(
        {
            "exit_code": result.exit_code,
            "reason": result.reason,
            "autopilot": result.autopilot,
            "frame": result.frame,
            "metrics": flight_metrics(result, capture_radius_m),
            "steps": len(result.distances),
            "vehicle_time_s": round(result.vehicle_time_s, 3),
            "wall_time_s": round(result.wall_time_s, 3),
            "takeoff_wall_s": result.takeoff_wall_s,
            "decisions": c.decisions,
            "setpoints": c.setpoints,
            "setpoint_rate_hz": round(c.setpoints / vt, 3),
            "decision_rate_hz": round(c.decisions / vt, 3),
            "invalid_actions": c.invalid_actions,
            "fence_holds": c.fence_holds,
            "speed_capped": c.speed_capped,
            "late_decisions": c.late_decisions,
            "missed_stream_slots": c.missed_stream_slots,
            "max_setpoint_gap_s": round(c.max_setpoint_gap_s, 3),
            "failsafe_entries": c.failsafe_entries,
            "exit_mode": result.exit_mode,
            "vehicle_speed_cap_m_s": result.vehicle_speed_cap_m_s,
            "telemetry": result.telemetry,
            "decision_compute_ms": {
                "p50": percentile(result.decision_latency_ms, 50),
                "p99": percentile(result.decision_latency_ms, 99),
            },
            "decision_latency_ms": {
                "p50": percentile(result.decision_due_latency_ms, 50),
                "p99": percentile(result.decision_due_latency_ms, 99),
                "max": percentile(result.decision_due_latency_ms, 100),
            },
            "link": result.link,
            "events": [e.as_dict() for e in result.events],
            "distances": [round(d, 3) for d in result.distances],
            "uav": [[round(v, 4) for v in u] for u in result.uav],  # [x, y, heading, speed]
        }
    )


def summary_dict(flights: list[FlightResult], capture_radius_m: float = 100.0) -> dict[str, Any]:
    """The aggregate of several flights (``summarize`` over those that flew a step)."""
    per = [m for r in flights if (m := flight_metrics(r, capture_radius_m)) is not None]
    return json_safe(summarize(per)) if per else {"episodes": 0}


def status_text(s: Status) -> str:
    """One line: phase, step, time, mode, distance, rates, failsafe."""
    steps = f"/{s.steps}" if s.steps else ""
    d = "-" if s.distance_m is None else f"{s.distance_m:7.1f} m"
    alt = "-" if s.alt_m is None else f"{s.alt_m:5.1f} m"
    return (
        f"{s.phase:<10} step {s.step:>4}{steps}  t {s.t_s:7.1f} s  {s.mode:<8} "
        f"{'armed' if s.armed else 'disarmed':<8} alt {alt}  d {d}  "
        f"decide {s.decision_hz:4.1f} Hz  stream {s.stream_hz:5.1f} Hz  failsafe {s.failsafe}"
    )


def metrics_table(rows: list[tuple[str, dict[str, Any] | None]], title: str):
    """A rich table of tracking metrics, one row per flight (and a mean row)."""
    from rich.table import Table

    table = Table(
        title=title,
        caption="d in m; mean d, fluct and in D count from the first capture (d < 100 m); "
        "docs/metrics.md",
    )
    table.add_column("flight", no_wrap=True)
    for col in ("return", "min d", "mean d", "fluct", "in D", "capture", "steps"):
        table.add_column(col, justify="right")

    def fmt(v: Any, digits: int = 2) -> str:
        if v is None:
            return "-"
        return f"{v:.{digits}f}" if isinstance(v, float) else str(v)

    for name, m in rows:
        if m is None:
            table.add_row(name, *(["-"] * 7))
            continue
        table.add_row(
            name,
            fmt(m.get("return", m.get("mean_return"))),
            fmt(m["min_distance"]),
            fmt(m["mean_distance"]),
            fmt(m["fluctuation"]),
            fmt(m["within_fraction"], 3),
            fmt(m["capture_step"], 1),
            fmt(m.get("steps", m.get("episodes"))),
        )
    return table
