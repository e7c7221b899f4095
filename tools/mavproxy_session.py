#!/usr/bin/env python3
"""Drive MAVProxy (from PyPI) headless against ``mavtrack sim`` and print the transcript.

MAVProxy listens with ``--master=udpin:127.0.0.1:0`` (the kernel picks the port, read
from the process: no port is picked, freed and taken by someone else first); the
simulator pushes to that port, as ArduPilot SITL pushes to a GCS. Commands are typed
into MAVProxy's stdin only after it has seen the vehicle (``--cmd`` would run before the
first heartbeat and be lost): GUIDED, arm, takeoff 50 m, ``param set GUID_TIMEOUT 10``,
one body-frame ``velocity 5 0 0``, and ``status`` to show mode and position. End of input
ends MAVProxy.

Every step waits on what MAVProxy prints (an ACK, a parameter, a position and its
``time_boot_ms``), never for a fixed wall time, so the simulated time that passes does
not depend on the machine's load: the climb ends at 50 m, and the one velocity setpoint
flies until GUID_TIMEOUT (10 simulated seconds) stops the vehicle, about 50 m north.

    python tools/mavproxy_session.py [--speedup 10] [--task task1]

``tests/test_sim_mavproxy.py`` runs :func:`run_session` and checks the transcript.
"""

from __future__ import annotations

import argparse
import queue
import re
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field

from sim.mavlink.testing import bound_udp_port

_NUMBER = re.compile(r"-?[0-9.]+(e[-+]?[0-9]+)?")


@dataclass
class Session:
    transcript: list[str] = field(default_factory=list)
    sim_log: str = ""
    ok: bool = False
    relative_alt_mm: int | None = None
    north_moved_m: float | None = None
    """North distance flown on the one ``velocity 5 0 0`` setpoint until it stopped."""
    stopped: bool = False
    """The vehicle came to rest after the setpoint (GUID_TIMEOUT)."""
    sim_wait_s: float | None = None
    """Simulated seconds from the position read before the setpoint to the last one."""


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
    out = Session()
    with tempfile.TemporaryDirectory() as tmp:
        mp = subprocess.Popen(
            [sys.executable, "-u", "-m", "MAVProxy.mavproxy", "--master=udpin:127.0.0.1:0",
             "--nowait", "--no-state", "--default-modules=mode,arm,cmdlong,param,wp,link"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, cwd=tmp, bufsize=1,
        )  # fmt: skip
        lines = _Lines(mp)
        sim: subprocess.Popen | None = None
        end = time.monotonic() + timeout_s

        def left() -> float:
            return max(0.1, end - time.monotonic())

        def send(cmd: str) -> None:
            lines.lines.append(f">>> {cmd}")
            mp.stdin.write(cmd + "\n")  # type: ignore[union-attr]
            mp.stdin.flush()  # type: ignore[union-attr]

        def status(msg: str) -> dict[str, float] | None:
            """MAVProxy's ``status MSG``: the latest MSG's fields (None if it has none)."""
            send(f"status {msg}")
            m = lines.wait_for(rf"\b{msg} \{{(.*)\}}", min(5.0, left()))
            if m is None:
                return None
            fields = (item.split(" : ", 1) for item in m.group(1).split(", "))
            return {k: float(v) for k, v in fields if _NUMBER.fullmatch(v)}

        def pace() -> None:
            """Let the simulator run ~1 simulated second between polls. Only the polling
            rate depends on the wall clock: every wait below ends on a message."""
            time.sleep(min(0.5, 1.0 / speedup))

        try:
            try:  # the port MAVProxy got from the kernel: nothing can take it before the sim
                port = bound_udp_port(mp, timeout_s=left())
            except RuntimeError as exc:
                lines.lines.append(f"--- {exc}")
                return out
            sim = subprocess.Popen(
                [sys.executable, "-m", "mavtrack", "sim", "--udp", f"127.0.0.1:{port}",
                 "--speedup", str(speedup), "--task", task],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tmp,
            )  # fmt: skip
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
            while time.monotonic() < end:  # until the climb at 2.5 m/s reaches 50 m
                pos = status("GLOBAL_POSITION_INT")
                if pos is not None and pos.get("relative_alt", 0.0) >= 49_990:
                    out.relative_alt_mm = int(pos["relative_alt"])
                    break
                pace()
            # Until the vehicle's PARAM_VALUE has come back. MAVProxy drops a set of a
            # parameter it has not fetched yet, so the set is repeated (it is idempotent).
            while time.monotonic() < end:
                send("param set GUID_TIMEOUT 10")
                pace()
                send("param show GUID_TIMEOUT")
                m = lines.wait_for(r"GUID_TIMEOUT\s+(-?[0-9.]+)", min(5.0, left()))
                if m is not None and float(m.group(1)) == 10.0:
                    break
                pace()
            start = status("LOCAL_POSITION_NED")
            if start is None:
                return out
            send("velocity 5 0 0")
            # One setpoint, then GUID_TIMEOUT (10 s simulated) stops the vehicle: wait for
            # it to have moved and stopped, or for 60 simulated seconds.
            while time.monotonic() < end:
                pace()
                now = status("LOCAL_POSITION_NED")
                if now is None:
                    continue
                out.north_moved_m = now["x"] - start["x"]
                out.sim_wait_s = (now["time_boot_ms"] - start["time_boot_ms"]) / 1000.0
                if out.north_moved_m > 5.0 and now["vx"] == 0.0:
                    out.stopped = True
                    break
                if out.sim_wait_s > 60.0:
                    break
            send("status HEARTBEAT")
            lines.wait_for(r"HEARTBEAT", left())
            out.ok = out.relative_alt_mm is not None and out.stopped
        finally:
            mp.stdin.close()  # type: ignore[union-attr]  # EOF ends MAVProxy's input loop
            try:
                mp.wait(timeout=5)
            except subprocess.TimeoutExpired:
                mp.kill()
            if sim is not None:
                sim.terminate()  # SIGTERM: the simulator logs its summary and exits
                try:
                    _, out.sim_log = sim.communicate(timeout=5)
                except subprocess.TimeoutExpired:
                    sim.kill()
                    sim.wait(timeout=5)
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
    moved = s.north_moved_m if s.north_moved_m is None else round(s.north_moved_m, 2)
    print(
        f"ok={s.ok} relative_alt_mm={s.relative_alt_mm} north_moved_m={moved} "
        f"stopped={s.stopped} sim_wait_s={s.sim_wait_s}"
    )
    return 0 if s.ok else 1


if __name__ == "__main__":
    sys.exit(main())
