"""Recording a flight without slowing the loop: the recorder runs in its own process.

A rerun ``log`` call costs 0.1-0.5 ms on the project's loaded 2-core machine, and a
flight at 20x logs a few thousand rows per wall second. Made in the loop, or in a thread
of the loop's process (which then fights it for the GIL), that starves the 400 setpoints
per wall second of the stream and delays COMMAND_ACKs. So the controller only sends each
call down a pipe (tens of microseconds); a child process owns the
:class:`mavtrack.recording.FlightRecorder` (file, ``--spawn``, ``--viewer``) and makes
the calls in order. Calls are batched (one pipe write per ``flush_s`` of wall time) so
the pipe costs a few writes per second. :meth:`close` waits for the file to be finished.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from pathlib import Path
from typing import Any


def _serve(conn: Any, path: str | None, spawn: bool, connect: str | None, meta: dict) -> None:
    from mavtrack.recording import FlightRecorder

    error: str | None = None
    try:
        rec = FlightRecorder(path, spawn=spawn, connect=connect, meta=meta)
    except Exception as exc:
        conn.send(("error", repr(exc)))
        return
    conn.send(("ready", None))
    while True:
        try:
            batch = conn.recv()
        except EOFError:  # the controller died: keep what was recorded
            rec.close(None)
            return
        for name, args in batch[:-1]:
            if error is None:
                try:
                    getattr(rec, name)(*args)
                except Exception as exc:  # keep the flight going; report at close
                    error = repr(exc)
        name, args = batch[-1]
        if name == "close":
            try:
                out = rec.close(*args)
            except Exception as exc:
                error = error or repr(exc)
                out = None
            conn.send(("closed", (None if out is None else str(out), error)))
            return
        if error is None:
            try:
                getattr(rec, name)(*args)
            except Exception as exc:  # keep the flight going; report at close
                error = repr(exc)


class RecorderProcess:
    """The FlightRecorder API; each call is made by a child process, in order."""

    def __init__(
        self,
        path: str | Path | None,
        *,
        spawn: bool = False,
        connect: str | None = None,
        meta: dict | None = None,
        timeout_s: float = 60.0,
        flush_s: float = 0.05,
    ) -> None:
        self.flush_s = flush_s
        self._batch: list[tuple[str, tuple]] = []
        self._next_flush = time.monotonic() + flush_s
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_serve,
            args=(child, None if path is None else str(path), spawn, connect, dict(meta or {})),
            name="mavtrack-fly-recorder",
            daemon=True,
        )
        self._proc.start()
        child.close()
        if not self._conn.poll(timeout_s):
            raise RuntimeError("the recorder process did not start")
        kind, detail = self._conn.recv()
        if kind != "ready":
            self._proc.join(5)
            raise RuntimeError(f"cannot record: {detail}")

    def _call(self, name: str, *args: Any) -> None:
        self._batch.append((name, args))
        now = time.monotonic()
        if now >= self._next_flush or name == "close":
            self._conn.send(self._batch)
            self._batch = []
            self._next_flush = now + self.flush_s

    def log_step(self, *args: Any) -> None:
        self._call("log_step", *args)

    def log_telemetry(self, *args: Any) -> None:
        self._call("log_telemetry", *args)

    def log_target_report(self, *args: Any) -> None:
        self._call("log_target_report", *args)

    def log_event(self, *args: Any) -> None:
        self._call("log_event", *args)

    def close(self, summary: dict | None = None, timeout_s: float = 120.0) -> Path | None:
        """Finish the recording; RuntimeError if any call failed in the child."""
        self._call("close", summary)
        path = error = None
        if self._conn.poll(timeout_s):
            _, (path, error) = self._conn.recv()
        else:
            error = f"the recorder did not finish in {timeout_s:g} s"
        self._proc.join(10)
        self._conn.close()
        if error is not None:
            raise RuntimeError(f"recording failed: {error}")
        return None if path is None else Path(path)
