"""Open a Rerun recording stream to a file, a spawned viewer and/or a running one."""

from __future__ import annotations

from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

DEFAULT_PORT = 9876


def grpc_url(addr: str) -> str:
    """``HOST:PORT``, a bare ``PORT`` or a full ``rerun+http://.../proxy`` URL -> a gRPC URL."""
    addr = addr.strip()
    if not addr:
        raise ValueError("empty viewer address")
    if "://" in addr:
        if not addr.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise ValueError(f"viewer URL must start with rerun+http:// (got {addr!r})")
        return addr
    host, _, port = addr.rpartition(":")
    if not host:
        host, port = "127.0.0.1", addr
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"bad viewer address {addr!r}: want HOST:PORT or a rerun+http:// URL")
    return f"rerun+http://{host}:{port}/proxy"


def open_stream(
    application_id: str,
    blueprint: rrb.Blueprint,
    path: str | Path | None = None,
    *,
    spawn: bool = False,
    connect: str | None = None,
    recording_id: str | None = None,
    batcher: rr.ChunkBatcherConfig | None = None,
) -> tuple[rr.RecordingStream, Path | None]:
    """A stream writing to ``path`` and/or streaming live, with ``blueprint`` as default.

    ``spawn`` starts rerun's own viewer (``rr.spawn``) and streams to it; ``connect``
    streams to a viewer already running at that address (``rr.connect_grpc``).
    """
    if path is None and not spawn and connect is None:
        raise ValueError("give a path, spawn=True or connect=ADDR")
    sinks: list[rr.FileSink | rr.GrpcSink] = []
    out: Path | None = None
    if path is not None:
        out = Path(path)
        if out.suffix != ".rrd":
            raise ValueError(f"recording file must end in .rrd: {out}")
        out.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(out)))
    rec = rr.RecordingStream(application_id, recording_id=recording_id, batcher_config=batcher)
    if spawn:
        rr.spawn(port=DEFAULT_PORT, connect=False, hide_welcome_screen=True, recording=rec)
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy"))
    if connect is not None:
        url = grpc_url(connect)
        if not (spawn and url == f"rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy"):
            sinks.append(rr.GrpcSink(url))
    if len(sinks) == 1 and out is not None:
        rec.save(str(out), default_blueprint=blueprint)
    else:
        rec.set_sinks(*sinks, default_blueprint=blueprint)
    return rec, out


def viewer_executable() -> str:
    """The ``rerun`` viewer binary that ships with rerun-sdk (``rerun_cli``), else PATH's."""
    import shutil
    import sys

    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).with_name(
            "rerun.exe" if sys.platform == "win32" else "rerun"
        )
        if exe.is_file() and sys.platform != "darwin":
            return str(exe)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the rerun viewer is not installed (pip install rerun-sdk)")
    return found


def optimize_file(path: Path) -> bool:
    """Compact ``path``'s chunks in place with ``rerun rrd optimize``; False if that failed.

    Row-by-row logging leaves many small chunks, each with its own schema; merging them
    about halves a flight's file.
    """
    import os
    import subprocess

    tmp = path.with_name(path.name + ".optimized.rrd")
    try:
        done = subprocess.run(
            [viewer_executable(), "rrd", "optimize", str(path), "-o", str(tmp)],
            capture_output=True,
            timeout=300,
            env=dict(os.environ, RERUN_APP_ONLY="true"),
        )
    except (OSError, subprocess.TimeoutExpired):
        tmp.unlink(missing_ok=True)
        return False
    if done.returncode != 0 or not tmp.is_file():
        tmp.unlink(missing_ok=True)
        return False
    os.replace(tmp, path)
    return True
