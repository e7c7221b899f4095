#!/usr/bin/env python3
"""Drive MAVProxy (from PyPI) headless against ``mavtrack sim`` and print the transcript.

MAVProxy connects with ``--master=udpin:127.0.0.1:PORT``; the simulator pushes to that
port, as ArduPilot SITL pushes to a GCS. Commands are typed into MAVProxy's stdin only
after it has seen the vehicle (``--cmd`` would run before the first heartbeat and be
lost): GUIDED, arm, takeoff 50 m, ``param set GUID_TIMEOUT``, a body-frame ``velocity``,
and ``status`` to show mode and position. End of input ends MAVProxy.

    python tools/mavproxy_session.py [--speedup 10] [--task task1]

``tests/test_sim_mavproxy.py`` runs :func:`run_session` and checks the transcript.
"""

from __future__ import annotations

import argparse
import queue
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Session:
    transcript: list[str] = field(default_factory=list)
    sim_log: str = ""
    ok: bool = False
    relative_alt_mm: int | None = None
    north_moved_m: float | None = None


class _Lines:
    """A process's stdout as a queue of lines, read by a thread."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.q: queue.Queue[str] = queue.Queue()
        self.lines: list[str] = []
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc: subprocess.Popen) -> None:
        for line in proc.stdout:  # type: ignore[union-attr]
            self.q.put(line.rstrip("\n"))

    def wait_for(self, pattern: str, timeout_s: float) -> re.Match | None:
        deadline = time.monotonic() + timeout_s
        rx = re.compile(pattern)
        while time.monotonic() < deadline:
            try:
                line = self.q.get(timeout=0.1)
            except queue.Empty:
                continue
            self.lines.append(line)
            m = rx.search(line)
            if m:
                return m
        return None


def run_session(speedup: float = 10.0, task: str = "task1", timeout_s: float = 60.0) -> Session:
    """Run the simulator and MAVProxy, type the commands, return the transcript."""
    port = free_udp_port()
    out = Session()
    with tempfile.TemporaryDirectory() as tmp:
        sim = subprocess.Popen(
            [sys.executable, "-m", "mavtrack", "sim", "--udp", f"127.0.0.1:{port}",
             "--speedup", str(speedup), "--task", task],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tmp,
        )  # fmt: skip
        mp = subprocess.Popen(
            [sys.executable, "-u", "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
             "--nowait", "--no-state", "--default-modules=mode,arm,cmdlong,param,wp,link"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, cwd=tmp, bufsize=1,
        )  # fmt: skip
        lines = _Lines(mp)
        end = time.monotonic() + timeout_s

        def left() -> float:
            return max(0.1, end - time.monotonic())

        def send(cmd: str) -> None:
            lines.lines.append(f">>> {cmd}")
            mp.stdin.write(cmd + "\n")  # type: ignore[union-attr]
            mp.stdin.flush()  # type: ignore[union-attr]

        def status_value(field_name: str) -> float | None:
            m = lines.wait_for(rf"{field_name} : (-?[0-9.]+)", min(5.0, left()))
            return float(m.group(1)) if m else None

        try:
            if lines.wait_for(r"online system 1", left()) is None:
                return out
            send("mode GUIDED")
            if lines.wait_for(r"Mode GUIDED", left()) is None:
                return out
            send("arm throttle")
            if lines.wait_for(r"ARMED", left()) is None:
                return out
            send("takeoff 50")
            if lines.wait_for(r"NAV_TAKEOFF: ACCEPTED", left()) is None:
                return out
            while time.monotonic() < end:  # 20 s of climb in simulated time
                time.sleep(0.5)
                send("status GLOBAL_POSITION_INT")
                alt = status_value("relative_alt")
                if alt is not None and alt >= 49_990:
                    out.relative_alt_mm = int(alt)
                    break
            send("param set GUID_TIMEOUT 10")
            time.sleep(0.5)
            send("param show GUID_TIMEOUT")
            lines.wait_for(r"GUID_TIMEOUT\s+10", min(5.0, left()))
            send("status LOCAL_POSITION_NED")
            x0 = status_value("x")
            send("velocity 5 0 0")
            time.sleep(min(4.0, 40.0 / speedup))
            send("status LOCAL_POSITION_NED")
            x1 = status_value("x")
            if x0 is not None and x1 is not None:
                out.north_moved_m = x1 - x0
            send("status HEARTBEAT")
            lines.wait_for(r"HEARTBEAT", left())
            out.ok = out.relative_alt_mm is not None and (out.north_moved_m or 0.0) > 5.0
        finally:
            mp.stdin.close()  # type: ignore[union-attr]  # EOF ends MAVProxy's input loop
            try:
                mp.wait(timeout=5)
            except subprocess.TimeoutExpired:
                mp.kill()
            sim.terminate()  # SIGTERM: the simulator logs its summary and exits
            try:
                _, out.sim_log = sim.communicate(timeout=5)
            except subprocess.TimeoutExpired:
                sim.kill()
            lines.wait_for(r"$^", 0.3)  # collect what is left
            out.transcript = lines.lines
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speedup", type=float, default=10.0)
    parser.add_argument("--task", default="task1")
    args = parser.parse_args()
    s = run_session(args.speedup, args.task)
    print("--- MAVProxy transcript ---")
    print("\n".join(s.transcript))
    print("--- mavtrack sim log ---")
    print(s.sim_log.rstrip())
    print("--- result ---")
    print(
        f"ok={s.ok} relative_alt_mm={s.relative_alt_mm} "
        f"north_moved_m={s.north_moved_m if s.north_moved_m is None else round(s.north_moved_m, 2)}"
    )
    return 0 if s.ok else 1


if __name__ == "__main__":
    sys.exit(main())
