"""``mavtrack fly --sim``: the simulator as a child process on loopback.

The controller binds its ``udpin`` port first (an ephemeral one on 127.0.0.1), then
starts ``python -m mavtrack sim --udp 127.0.0.1:PORT`` so the simulator pushes to it, as
ArduPilot SITL pushes to a GCS. The child runs in its own session, so a Ctrl-C in the
terminal reaches the controller only: it stops the vehicle well, then stops the child.
"""

from __future__ import annotations

import contextlib
import ctypes
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field


@dataclass
class SimChildConfig:
    task: str = "task1"
    seed: int | None = None
    speedup: float = 20.0
    autopilot: str = "ardupilot"
    extra_args: list[str] = field(default_factory=list)
    vehicle_model: str = "firmware"
    """``firmware`` (ArduCopter/PX4 velocity tracking and limits) or ``ideal`` (Eq. 1)."""
    rc_throttle: int | None = 1000
    """The simulated RC throttle, us (SITL's default 1000: the stick at minimum)."""


PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # pragma: no cover (runs in the child)
    """Linux: the child gets SIGTERM if the controller dies without stopping it."""
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class SimChild:
    """A running ``mavtrack sim`` pushing to ``127.0.0.1:port``."""

    def __init__(self, port: int, config: SimChildConfig) -> None:
        cmd = [
            sys.executable,
            "-m",
            "mavtrack",
            "sim",
            "--udp",
            f"127.0.0.1:{port}",
            "--task",
            config.task,
            "--speedup",
            f"{config.speedup:g}",
            "--target-start",
            "airborne",
            "--quiet",
        ]
        if config.seed is not None:
            cmd += ["--seed", str(config.seed)]
        if config.autopilot != "ardupilot":
            cmd += ["--autopilot", config.autopilot]
        cmd += ["--vehicle-model", config.vehicle_model]
        if config.rc_throttle is not None:
            cmd += ["--rc-throttle", str(config.rc_throttle)]
        cmd += config.extra_args
        self.cmd = cmd
        self._log = tempfile.TemporaryFile(mode="w+t")  # noqa: SIM115 (lives with the child)
        self.proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=self._log,
            start_new_session=True,
            preexec_fn=_die_with_parent if sys.platform == "linux" else None,
        )

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        self._log.flush()
        self._log.seek(0)
        return self._log.read()

    def stop(self, timeout_s: float = 10.0) -> str:
        """SIGTERM, wait, kill if needed; returns the child's stderr (its summary line)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        text = self.output()
        self._log.close()
        return text
