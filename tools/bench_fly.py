#!/usr/bin/env python3
"""Timing of ``mavtrack fly``: decision latency, stream jitter, missed stream deadlines.

Each row flies one simulated flight over real loopback UDP: the built-in simulator (the
``mavtrack sim`` server, configured by its own CLI parser exactly as ``mavtrack fly --sim``
starts it) runs as a child process that also logs, on the vehicle's side, when every
setpoint arrives and when every GLOBAL_POSITION_INT left; the controller
(:class:`mavtrack.fly.FlightController`, configured by ``mavtrack fly``'s own parser) runs
in this process with a probe on its setpoint output. No live display runs meanwhile: it
would take the CPU it measures.

Reported per row (wall ms are milliseconds of the host's monotonic clock, which both
processes share):

- **decide**: decision latency, from the decision's due time t_k (the controller's vehicle
  clock reaching it; the vehicle stamps the telemetry of t_k at that moment) to the
  setpoint handed to the socket: wake-up, parsing what came in, observation, policy,
  Eq. 5 -> Eq. 1, send. p50 / p99 / max, wall ms. The issue's goal: p99 <= 2 ms.
- **compute**: ``mavtrack fly --json``'s ``decision_compute_ms``: the part from the loop
  pass that decides to the send (observation, policy, setpoint, send).
- **tel->sp**: on the vehicle's side, from its GLOBAL_POSITION_INT stamped t_k leaving it to
  decision k's setpoint arriving in it (negative when the controller decided, on its
  projection of the previous fix, before the fix of t_k was sent).
- **jitter**: the intervals between consecutive setpoints as the vehicle receives them
  (what the autopilot sees), while tracking: p50 / p99 of |interval - 1/stream_hz|, in
  vehicle ms (the simulator's continuous clock) and in wall ms.
- **missed**: 20 Hz slots without a setpoint at the vehicle, and the controller's own
  count (``missed_stream_slots``, slots it sent a period or more late, so skipped). A
  slot's setpoint may come up to a period late, when the next one is due; so two
  setpoints n + 1 or more periods apart at the vehicle leave n slots provably empty. Also
  counted (JSON): intervals of 1.5 periods or more at the vehicle (a setpoint more than
  half a period late). ``late`` is ``late_decisions`` (a decision half a decision period
  late or more).

    python tools/bench_fly.py                       # 1x (60 s), 10x and 20x (600 s each)
    python tools/bench_fly.py --speedups 10,20 --policies pursuit,residual-pursuit
    python tools/bench_fly.py --quick --json        # a 20 s smoke run, about 10 s wall

The first policy flies at every speedup, the others at the highest one. A flight lasts
``--duration`` vehicle seconds, or ``--max-wall`` wall seconds if that is shorter.

**Flood mode** (``--flood RATE[,RATE...]``): what garbage on the link ``mavtrack fly``
survives (issue 18 §2). Per row, ``mavtrack sim`` pushes to a relay in this process, which
forwards both ways to a ``mavtrack fly --udp ... --takeoff`` process; once fly tracks (its
first setpoint), the relay injects RATE datagrams/s of ``--flood-kinds`` garbage
(:mod:`sim.mavlink.flood`: random bytes, or framed messages from other systems and
bad-CRC frames claiming the vehicle) toward fly *from the address fly talks to*, for
``--flood-duration`` wall seconds; fly then flies on for ``--flood-tail`` wall seconds.
fly *keeps the vehicle* (and tracking) when it completes its steps (exit 0), never enters
its heartbeat-lost failsafe (3 s of vehicle time without a heartbeat: it stops
commanding), and the vehicle never goes :data:`MAX_SETPOINT_GAP_S` (1 s, PX4's
COM_OF_LOSS_T) of vehicle time without a setpoint during the flood. Reported: the rate
achieved, fly's exit and reason, the longest gap between vehicle heartbeats the relay
forwarded during the flood (``hb gap``, wall s: what fly saw can only be worse), the
setpoints the relay forwarded to the vehicle during the flood per vehicle second (20 when
fly streams as usual) and their longest gap in vehicle seconds, fly's failsafe entries
and its own link counts (``--json``'s ``link``: datagrams read, garbage, filtered, bad
CRC).

    python tools/bench_fly.py --flood 1000,3000,10000 --flood-duration 10 --speedup 5
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

MSG_SETPOINT = 84  # SET_POSITION_TARGET_LOCAL_NED
MSG_GPI = 33  # GLOBAL_POSITION_INT
QUICK = {"speedups": "20", "policies": "pursuit", "duration": 20.0, "alt": 10.0}


# --- the vehicle's side (a child process) ------------------------------------------------


def serve_vehicle(argv: list[str]) -> int:
    """``--serve-vehicle OUT.npz SIM_ARGS...``: ``mavtrack sim`` with an arrival log.

    Logs (wall, continuous vehicle time, stamp, vn, ve) of every setpoint datagram as it is
    handled, and (stamp, wall) of every GLOBAL_POSITION_INT as it is sent; writes them and
    the simulator's summary to OUT.npz on SIGTERM.
    """
    from mavtrack.cli import build_parser
    from mavtrack.cli.sim_cmd import build_config
    from sim.mavlink.server import SimServer

    out, sim_args = argv[0], argv[1:]
    config = build_config(build_parser().parse_args(["sim", *sim_args]))

    class LoggingServer(SimServer):
        def __init__(self, *a: Any, **kw: Any) -> None:
            super().__init__(*a, **kw)
            self.arrivals: list[tuple[float, float, float, float, float]] = []
            self.fixes_sent: list[tuple[float, float]] = []
            self.slips: list[tuple[float, float, float]] = []

        def vehicle_now(self) -> float:
            """The simulator's continuous time (its ticks run in 20 ms steps): the time its
            clock lets it reach now, slip included (SlippingClock.sim_time, no side effect)."""
            c = self.clock
            t = c.inner.sim_time(0.0) - c.slipped_s
            return min(t, self.time_s + c.max_lag_s)

        def run_due_ticks(self, max_ticks: int = 100_000) -> int:
            before = self.clock.slipped_s
            n = super().run_due_ticks(max_ticks)
            if self.clock.slipped_s != before:
                self.slips.append((time.monotonic(), self.time_s, self.clock.slipped_s))
            return n

        def handle_datagram(self, data: bytes, sock: str, sender: Any) -> None:
            if len(data) >= 12 and data[0] == 0xFD:
                msgid = data[7] | data[8] << 8 | data[9] << 16
                if msgid == MSG_SETPOINT:
                    wall = time.monotonic()
                    p = data[10 : 10 + data[1]].ljust(53, b"\0")
                    stamp = struct.unpack_from("<I", p)[0] * 1e-3
                    vn, ve = struct.unpack_from("<ff", p, 16)
                    self.arrivals.append((wall, self.vehicle_now(), stamp, vn, ve))
            super().handle_datagram(data, sock, sender)

        def _send_telemetry(self, msg_id: int, snap: Any) -> None:
            super()._send_telemetry(msg_id, snap)
            if msg_id == MSG_GPI:
                self.fixes_sent.append((self.time_s, time.monotonic()))

    server = LoggingServer(config)
    signal.signal(signal.SIGTERM, lambda *_: server.stop("SIGTERM"))
    try:
        summary = server.run()
    finally:
        server.close()
    np.savez(
        out,
        arrivals=np.array(server.arrivals, dtype=np.float64).reshape(-1, 5),
        fixes_sent=np.array(server.fixes_sent, dtype=np.float64).reshape(-1, 2),
        slips=np.array(server.slips, dtype=np.float64).reshape(-1, 3),
        summary=np.array(summary.to_json()),
    )
    return 0


# --- the controller's side (this process) ------------------------------------------------


@dataclass
class Sent:
    """One setpoint as the controller sent it."""

    wall_before: float
    wall_after: float
    stamp_s: float
    vn: float
    ve: float
    decision: bool = False
    tracking: bool = False
    t_k: float | None = None
    """For a decision: its due time (vehicle s)."""


def percentiles(values: Any, qs: tuple[float, ...] = (50, 99)) -> list[float | None]:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return [None] * (len(qs) + 1)
    return [float(np.percentile(v, q)) for q in qs] + [float(v.max())]


def fly_row(policy_name: str, speedup: float, duration_s: float, args: argparse.Namespace) -> dict:
    """Fly one flight with the vehicle-side log; returns the row's figures."""
    from mavtrack.cli import build_parser
    from mavtrack.cli.fly_cmd import build_config
    from mavtrack.fly import FlightController
    from mavtrack.fly.report import flight_dict
    from mavtrack.fly.simchild import _die_with_parent
    from mavtrack.link import CompanionLink, Identity
    from mavtrack.policy import load_policy

    policy = load_policy(policy_name)
    steps = max(1, round(duration_s))
    fly_argv = ["fly", "--sim", "--policy", policy_name, "--speedup", f"{speedup:g}",
                "--steps", str(steps), "--alt", f"{args.alt:g}", "--task", args.task]  # fmt: skip
    fly_args = build_parser().parse_args(fly_argv)
    config = build_config(fly_args, policy)
    period = 1.0 / config.stream_hz
    link = CompanionLink("udpin:127.0.0.1:0", Identity())
    with tempfile.TemporaryDirectory() as tmp:
        log_path = str(Path(tmp) / "vehicle.npz")
        sim_args = ["--udp", f"127.0.0.1:{link.local_port}", "--task", args.task, "--speedup",
                    f"{speedup:g}", "--target-start", "airborne", "--quiet"]  # fmt: skip
        if args.seed is not None:
            sim_args += ["--seed", str(args.seed)]
        child = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), "--serve-vehicle", log_path, *sim_args],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            preexec_fn=_die_with_parent if sys.platform == "linux" else None,
        )
        load_before = os.getloadavg()
        try:
            link.connect(20.0)
            ctl = FlightController(link, config, policy)
            sent: list[Sent] = []
            driver = ctl.autopilot
            send_setpoint = driver.send_setpoint  # every setpoint goes through the driver

            def probed_send(c: Any, sp: Any, time_boot_ms: int) -> None:
                before = time.monotonic()
                send_setpoint(c, sp, time_boot_ms)
                after = time.monotonic()
                sent.append(Sent(before, after, time_boot_ms * 1e-3,
                                 float(np.float32(sp.vn)), float(np.float32(sp.ve)),
                                 tracking=ctl.phase == "tracking"))  # fmt: skip

            driver.send_setpoint = probed_send
            cpu0, wall0 = time.process_time(), time.monotonic()
            child_cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            result = ctl.run()
            cpu_s, wall_s = time.process_time() - cpu0, time.monotonic() - wall0
        finally:
            link.close()
            if child.poll() is None:
                child.send_signal(signal.SIGTERM)
            try:
                _, err = child.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                child.kill()
                _, err = child.communicate()
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        sim_cpu_s = ru.ru_utime + ru.ru_stime - child_cpu0.ru_utime - child_cpu0.ru_stime
        if not Path(log_path).exists():
            raise RuntimeError(f"the simulator wrote no log: {err.strip()}")
        log = np.load(log_path)
        arrivals, fixes_sent, slips = log["arrivals"], log["fixes_sent"], log["slips"]
        sim_summary = json.loads(str(log["summary"]))
    load_after = os.getloadavg()
    # Which sends were decisions: the controller notes (t_k, wall just before the send).
    j = 0
    for t_k, wall_send in result.decision_sends:
        while j < len(sent) and sent[j].wall_before < wall_send:
            j += 1
        if j < len(sent):
            sent[j].decision, sent[j].t_k = True, t_k
    fly = flight_dict(result)
    fly["decide_ms"] = percentiles(result.decision_due_latency_ms)
    fly["compute_ms"] = percentiles(result.decision_latency_ms)
    if args.raw:
        Path(args.raw).mkdir(parents=True, exist_ok=True)
        np.savez(
            Path(args.raw) / f"{policy_name}-{speedup:g}x.npz",
            sent=np.array([[s.wall_before, s.wall_after, s.stamp_s, s.vn, s.ve, s.decision,
                            s.tracking, np.nan if s.t_k is None else s.t_k] for s in sent]),
            arrivals=arrivals, fixes_sent=fixes_sent, slips=slips,
            decide_ms=np.array(result.decision_due_latency_ms),
            compute_ms=np.array(result.decision_latency_ms),
        )  # fmt: skip
    return analyse(
        policy_name, speedup, period, sent, arrivals, fixes_sent, slips, fly, sim_summary,
        {"controller_cpu_s": cpu_s, "controller_wall_s": wall_s, "sim_cpu_s": sim_cpu_s,
         "load_before": load_before, "load_after": load_after},
    )  # fmt: skip


def analyse(
    policy: str,
    speedup: float,
    period: float,
    sent: list[Sent],
    arrivals: np.ndarray,
    fixes_sent: np.ndarray,
    slips: np.ndarray,
    fly: dict,
    sim: dict,
    host: dict,
) -> dict:
    """The row: the controller's probe and the vehicle's log, matched by stamp and value."""
    tracking = [s for s in sent if s.tracking]
    decisions = [s for s in tracking if s.decision]
    # The vehicle's arrivals of the tracking setpoints: the stamps are non-decreasing and
    # each send is one datagram, so match in order on (stamp, vn, ve).
    keys = [(round(s.stamp_s, 3), float(s.vn), float(s.ve)) for s in sent]
    arr_keys = [(round(a[2], 3), float(np.float32(a[3])), float(np.float32(a[4])))
                for a in arrivals]  # fmt: skip
    match: dict[int, int] = {}
    j = 0
    for i, k in enumerate(keys):
        while j < len(arr_keys) and arr_keys[j] != k and arr_keys[j][0] <= k[0]:
            j += 1
        if j < len(arr_keys) and arr_keys[j] == k:
            match[i] = j
            j += 1
    index = {id(s): i for i, s in enumerate(sent)}
    got = [match[index[id(s)]] for s in tracking if index[id(s)] in match]
    lost = len(tracking) - len(got)
    a = arrivals[got] if got else np.zeros((0, 5))
    iv_vehicle = np.diff(a[:, 1]) if len(a) > 1 else np.zeros(0)
    iv_wall = np.diff(a[:, 0]) if len(a) > 1 else np.zeros(0)
    jit_v = np.abs(iv_vehicle - period) * 1e3
    jit_w = np.abs(iv_wall - period / speedup) * 1e3
    # A slot's setpoint may come up to a period late (then the next slot's is due): two
    # setpoints n + 1 or more periods apart leave n slots provably without one.
    missed_vehicle = int(np.sum(np.maximum(0, np.floor(iv_vehicle / period + 1e-9) - 1)))
    halfway_vehicle = int(np.sum(iv_vehicle >= 1.5 * period))
    # tel->sp: the fix stamped t_k left the vehicle -> decision k's setpoint arrived there.
    fix_wall = {round(t, 3): w for t, w in fixes_sent}
    tel_sp = []
    for s in decisions:
        i = index[id(s)]
        w = fix_wall.get(round(s.t_k, 3))
        if i in match and w is not None:
            tel_sp.append((arrivals[match[i], 0] - w) * 1e3)
    # Vehicle time the simulator let slip (host too slow for its speedup) while tracking.
    slipped = 0.0
    if len(a) > 1 and len(slips):
        inside = slips[(slips[:, 0] >= a[0, 0]) & (slips[:, 0] <= a[-1, 0])]
        before = slips[slips[:, 0] < a[0, 0]]
        if len(inside):
            slipped = float(inside[-1, 2] - (before[-1, 2] if len(before) else 0.0))
    c = fly
    return {
        "policy": policy,
        "speedup": speedup,
        "stream_hz": 1.0 / period,
        "vehicle_s": c["vehicle_time_s"],
        "wall_s": c["wall_time_s"],
        "exit_code": c["exit_code"],
        "reason": c["reason"],
        "decisions": c["decisions"],
        "setpoints_tracking": len(tracking),
        "setpoints_unmatched": lost,
        "decide_ms": c["decide_ms"],
        "compute_ms": c["compute_ms"],
        "tel_to_setpoint_ms": percentiles(tel_sp),
        "jitter_vehicle_ms": percentiles(jit_v),
        "jitter_wall_ms": percentiles(jit_w),
        "interval_vehicle_ms": percentiles(iv_vehicle * 1e3, (1, 50, 99)),
        "missed_slots_vehicle": missed_vehicle,
        "gaps_over_1.5_periods_vehicle": halfway_vehicle,
        "missed_slots_controller": c["missed_stream_slots"],
        "late_decisions": c["late_decisions"],
        "max_setpoint_gap_s": c["max_setpoint_gap_s"],
        "failsafe_entries": c["failsafe_entries"],
        "metrics": c["metrics"],
        "sim_slipped_tracking_s": slipped,
        "sim": {k: sim.get(k) for k in ("real_time_factor", "clock_slipped_s", "events")},
        "host": host,
    }  # fmt: skip


# --- the table ----------------------------------------------------------------------------


def fmt(v: Any, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def triple(v: list[float | None]) -> str:
    return " / ".join(fmt(x) for x in v if x is not None) if v[0] is not None else "-"


COLUMNS = ("policy", "speedup", "flown (vehicle / wall s)", "decide ms", "compute ms",
           "tel->sp ms", "jitter vehicle ms", "jitter wall ms",
           "missed slots veh / ctl (gaps >= 1.5 P)", "late", "load")  # fmt: skip


def cells(r: dict) -> list[str]:
    slots = round(r["vehicle_s"] * r["stream_hz"])
    return [
        r["policy"],
        f"{r['speedup']:g}x",
        f"{r['vehicle_s']:.0f} / {r['wall_s']:.1f}",
        triple(r["decide_ms"]),
        triple(r["compute_ms"]),
        triple(r["tel_to_setpoint_ms"]),
        triple([*r["jitter_vehicle_ms"][:2], None]),
        triple([*r["jitter_wall_ms"][:2], None]),
        f"{r['missed_slots_vehicle']} / {r['missed_slots_controller']} of {slots}"
        f" ({r['gaps_over_1.5_periods_vehicle']})",
        str(r["late_decisions"]),
        f"{r['host']['load_before'][0]:.1f}",
    ]


def table(rows: list[dict], title: str):
    from rich.table import Table

    t = Table(title=title, caption="p50 / p99 / max; jitter: p50 / p99 of |interval - 50 ms|")
    for col in COLUMNS:
        t.add_column(col, justify="left" if col == "policy" else "right")
    for r in rows:
        t.add_row(*cells(r))
    return t


def markdown(rows: list[dict]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cells(r)) + " |" for r in rows]
    return "\n".join(lines)


# --- flood mode ---------------------------------------------------------------------------


def flood_row(kind: str, rate: float, args: argparse.Namespace) -> dict:
    """One flight of ``mavtrack fly`` (a process) with ``rate`` datagrams/s of ``kind``
    injected on its link from the vehicle's address once it tracks."""
    import socket

    from sim.mavlink.flood import Relay

    reserve = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    reserve.bind(("127.0.0.1", 0))
    ctl_port = reserve.getsockname()[1]
    relay = Relay(ctl_port)
    relay.start()
    k = args.flood_speedup
    lead_s = 1.0
    steps = int(np.ceil((lead_s + args.flood_duration + args.flood_tail) * k))
    sim = subprocess.Popen(
        [sys.executable, "-m", "mavtrack", "sim", "--udp", f"127.0.0.1:{relay.port}",
         "--speedup", f"{k:g}", "--task", args.task, "--autopilot", args.autopilot,
         "--quiet", *(["--seed", str(args.seed)] if args.seed is not None else [])],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    reserve.close()
    fly = subprocess.Popen(
        [sys.executable, "-m", "mavtrack", "fly", "--udp", f"127.0.0.1:{ctl_port}",
         "--speedup", f"{k:g}", "--takeoff", "--alt", f"{args.alt:g}", "--steps", str(steps),
         "--policy", args.policy_list[0], "--json", "-q"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    stats = None
    load = os.getloadavg()[0]
    try:
        if not relay.tracking.wait(60.0):
            raise RuntimeError(f"fly did not start tracking: {fly.poll()}")
        time.sleep(lead_s)
        flooder = relay.flooder(rate, args.flood_duration, kind, seed=args.flood_seed)
        flooder.start()
        flooder.join()
        stats = flooder.stats
        out, err = fly.communicate(timeout=args.flood_tail + 60 + steps / k)
    finally:
        for proc in (fly, sim):
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
        sim.communicate()
        relay.close()
    doc = json.loads(out) if out.strip() else {}
    flight = (doc.get("flights") or [{}])[0]
    gap = relay.longest_heartbeat_gap(stats.started, stats.ended) if stats else None
    sp_hz = (
        relay.setpoint_count(stats.started, stats.ended) / (stats.duration_s * k)
        if stats and stats.duration_s > 0
        else None
    )
    sp_gap = relay.longest_setpoint_gap(stats.started, stats.ended) * k if stats else None
    entries = flight.get("failsafe_entries") or {}
    completed = fly.returncode == 0 and "completed" in flight.get("reason", "")
    return {
        "kind": kind,
        "rate": rate,
        "rate_achieved": stats.rate if stats else 0.0,
        "sent": stats.sent if stats else 0,
        "flood_s": stats.duration_s if stats else 0.0,
        "speedup": k,
        "exit_code": fly.returncode,
        "reason": flight.get("reason", err.strip()[-200:]),
        "survived": completed
        and "heartbeat-lost" not in entries
        and sp_gap is not None
        and sp_gap < MAX_SETPOINT_GAP_S,
        "max_setpoint_gap_vehicle_s": sp_gap,
        "setpoint_hz_during_flood": sp_hz,
        "steps": flight.get("steps"),
        "steps_asked": steps,
        "heartbeat_gap_s": gap,
        "failsafe_entries": flight.get("failsafe_entries"),
        "late_decisions": flight.get("late_decisions"),
        "max_setpoint_gap_s": flight.get("max_setpoint_gap_s"),
        "decision_latency_ms": flight.get("decision_latency_ms"),
        "link": flight.get("link"),
        "load": load,
    }


MAX_SETPOINT_GAP_S = 1.0
"""Vehicle seconds: the longest gap between setpoints at the vehicle during a flood that
still counts as tracking (PX4's COM_OF_LOSS_T default; ArduPilot's GUID_TIMEOUT is 3 s)."""
FLOOD_COLUMNS = ("kind", "rate asked / achieved (/s)", "sent", "flood s", "kept vehicle",
                 "exit", "reason", "hb gap s", "setpoints Hz / max gap s", "failsafes",
                 "fly link: datagrams / garbage / filtered / bad crc", "load")  # fmt: skip


def flood_cells(r: dict) -> list[str]:
    link = r["link"] or {}
    keys = ("datagrams", "garbage_datagrams", "filtered", "bad_crc")
    counts = " / ".join(str(link.get(k, "-")) for k in keys) if link else "- (no counts)"
    return [
        r["kind"],
        f"{r['rate']:g} / {r['rate_achieved']:.0f}",
        str(r["sent"]),
        f"{r['flood_s']:.1f}",
        "yes" if r["survived"] else "NO",
        str(r["exit_code"]),
        r["reason"],
        fmt(r["heartbeat_gap_s"]),
        f"{fmt(r['setpoint_hz_during_flood'], 1)} / {fmt(r['max_setpoint_gap_vehicle_s'])}",
        str(r["failsafe_entries"] or "none"),
        counts,
        f"{r['load']:.1f}",
    ]


def flood_main(args: argparse.Namespace) -> int:
    rows = []
    plan = [(kind, rate) for kind in args.flood_kind_list for rate in args.flood_rates]
    for i, (kind, rate) in enumerate(plan):
        print(f"bench_fly: flood row {i + 1}/{len(plan)}: {kind} at {rate:g}/s for "
              f"{args.flood_duration:g} s", file=sys.stderr, flush=True)  # fmt: skip
        rows.append(flood_row(kind, rate, args))
    first_loss = {
        kind: next((r["rate"] for r in rows if r["kind"] == kind and not r["survived"]), None)
        for kind in args.flood_kind_list
    }
    doc = {"task": args.task, "cpus": os.cpu_count(), "argv": args.argv, "rows": rows,
           "first_loss_rate": first_loss}  # fmt: skip
    if args.save:
        Path(args.save).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(doc))
        return 0
    if args.markdown:
        lines = ["| " + " | ".join(FLOOD_COLUMNS) + " |", "|" + "---|" * len(FLOOD_COLUMNS)]
        lines += ["| " + " | ".join(flood_cells(r)) + " |" for r in rows]
        print("\n".join(lines))
    else:
        from rich.console import Console
        from rich.table import Table

        t = Table(title=f"mavtrack fly under a flood, {args.task}, {args.autopilot}, "
                  f"{args.flood_speedup:g}x, {os.cpu_count()} CPUs")  # fmt: skip
        for col in FLOOD_COLUMNS:
            t.add_column(col)
        for r in rows:
            t.add_row(*flood_cells(r))
        console = Console()
        console.width = max(console.width, 160)
        console.print(t)
    for kind, rate in first_loss.items():
        tried = ", ".join(f"{r:g}" for r in args.flood_rates)
        what = (
            f"fly first lost the vehicle at {rate:g} datagrams/s"
            if rate is not None
            else f"fly kept the vehicle at every rate tried ({tried}/s)"
        )
        print(f"{kind}: {what}")
    return 0


def _numbers(
    p: argparse.ArgumentParser, flag: str, text: str, high: float, unit: str = ""
) -> list[float]:
    """A comma-separated list of numbers in (0, high], or the parser's error."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        p.error(f"{flag} must be numbers, got {text!r}")
    if not values or not all(0 < v <= high for v in values):
        p.error(f"{flag} must be in (0, {high:g}]{' ' + unit if unit else ''}")
    return values


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description="Decision latency, stream jitter and missed stream deadlines of "
        "`mavtrack fly` against the built-in simulator over loopback UDP (docs/fly.md).",
    )
    p.add_argument("--speedups", default="1,10,20", help="comma list (default %(default)s)")
    p.add_argument(
        "--policies",
        default="pursuit,residual-pursuit",
        help="comma list; the first flies at every speedup, the rest at the highest "
        "(default %(default)s)",
    )
    p.add_argument("--duration", type=float, default=600.0, metavar="S",
                   help="vehicle seconds per flight (default %(default)g: 10 minutes)")  # fmt: skip
    p.add_argument("--max-wall", type=float, default=60.0, metavar="S",
                   help="cap a flight at this many wall seconds (default %(default)g)")  # fmt: skip
    p.add_argument("--alt", type=float, default=20.0, help="tracking altitude, m (default 20)")
    p.add_argument("--task", default="task1")
    p.add_argument("--seed", type=int, help="target seed (default: the task's)")
    p.add_argument("--quick", action="store_true",
                   help="smoke run: 20 s of vehicle time at 20x with pursuit")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the rows as JSON on stdout")
    p.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    p.add_argument("--save", metavar="FILE.json", help="also write the rows as JSON to FILE")
    p.add_argument("--raw", metavar="DIR", help="also save each row's per-setpoint logs (.npz)")
    fl = p.add_argument_group("flood mode (issue 18 §2)")
    fl.add_argument("--flood", metavar="RATE[,RATE...]",
                    help="datagrams/s of garbage to inject on fly's link, one row per rate "
                    "and kind (instead of the timing rows)")  # fmt: skip
    fl.add_argument("--flood-duration", type=float, default=10.0, metavar="S",
                    help="wall seconds of flood per row (default %(default)g)")  # fmt: skip
    fl.add_argument("--flood-kinds", default="random,framed",
                    help="comma list of random, framed, mixed (default %(default)s)")  # fmt: skip
    fl.add_argument("--flood-tail", type=float, default=2.0, metavar="S",
                    help="wall seconds fly flies on after it (default %(default)g)")  # fmt: skip
    fl.add_argument("--flood-speedup", type=float, default=5.0, metavar="K",
                    help="the simulator's speedup in flood rows (default %(default)g)")  # fmt: skip
    fl.add_argument("--flood-seed", type=int, default=0, help="seed of the garbage")
    fl.add_argument("--autopilot", choices=("ardupilot",), default="ardupilot",
                    help="flood rows: the simulator's persona (ArduPilot: tracking starts "
                    "with fly's first setpoint)")  # fmt: skip
    args = p.parse_args(argv)
    args.argv = argv
    if args.flood is not None:
        args.flood_rates = _numbers(p, "--flood", args.flood, 100_000, "datagrams/s")
        args.flood_kind_list = [k.strip() for k in args.flood_kinds.split(",") if k.strip()]
        bad = [k for k in args.flood_kind_list if k not in ("random", "framed", "mixed")]
        if bad or not args.flood_kind_list:
            p.error(f"--flood-kinds: unknown {bad or 'none given'}")
        if not (args.flood_duration > 0 and args.flood_tail >= 0 and args.flood_speedup > 0):
            p.error("--flood-duration and --flood-speedup must be positive")
    if args.quick:
        for k, v in QUICK.items():
            setattr(args, k, v)
    args.speedup_list = _numbers(p, "--speedups", args.speedups, 100)
    args.policy_list = [s.strip() for s in args.policies.split(",") if s.strip()]
    if not args.policy_list:
        p.error("--policies must name at least one policy")
    if not (args.duration >= 1 and args.max_wall > 0):
        p.error("--duration must be >= 1 and --max-wall positive")
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--serve-vehicle"]:
        return serve_vehicle(argv[1:])
    args = parse_args(argv)
    if args.flood is not None:
        return flood_main(args)
    plan = [(args.policy_list[0], k) for k in args.speedup_list]
    plan += [(p, max(args.speedup_list)) for p in args.policy_list[1:]]
    rows = []
    for i, (pol, k) in enumerate(plan):
        duration = min(args.duration, args.max_wall * k)
        wall = duration / k + 5
        print(f"bench_fly: row {i + 1}/{len(plan)}: {pol} at {k:g}x, {duration:g} s of vehicle "
              f"time (about {wall:.0f} s wall)", file=sys.stderr, flush=True)  # fmt: skip
        rows.append(fly_row(pol, k, duration, args))
    doc = {"task": args.task, "cpus": os.cpu_count(), "argv": argv, "rows": rows}
    if args.save:
        Path(args.save).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(doc))
        return 0
    if args.markdown:
        print(markdown(rows))
    else:
        from rich.console import Console

        console = Console()
        console.width = max(console.width, 160)  # the table is wide; a pipe gets 80 columns
        console.print(table(rows, f"mavtrack fly timing, {args.task}, {os.cpu_count()} CPUs"))
    for r in rows:
        print(f"{r['policy']} {r['speedup']:g}x: {r['reason']}; {r['decisions']} decisions, "
              f"{r['setpoints_tracking']} setpoints ({r['setpoints_unmatched']} not seen by the "
              f"vehicle); failsafes {r['failsafe_entries'] or 'none'}; the simulator's clock "
              f"slipped {r['sim_slipped_tracking_s']:.2f} s while tracking; CPU: controller "
              f"{r['host']['controller_cpu_s']:.1f} s, simulator {r['host']['sim_cpu_s']:.1f} s, "
              f"in {r['host']['controller_wall_s']:.1f} s wall")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
