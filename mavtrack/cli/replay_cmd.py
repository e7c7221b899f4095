"""``mavtrack replay``: open a recording in the Rerun viewer, or print its metrics."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from mavtrack.cli import CLIError
from mavtrack.extras import require_extra
from mavtrack.metrics import json_safe, summarize


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="open a .rrd recording in the Rerun viewer, or print its metrics",
        description="Open FILE.rrd (from `mavtrack eval --record` or `mavtrack fly --record`) "
        "in Rerun's viewer. With --summary or --json, or when there is no display, print each "
        "episode's tracking metrics (docs/metrics.md), computed from the distances and "
        "rewards stored in the file; no viewer is needed.",
    )
    p.add_argument("file", metavar="FILE.rrd", help="the recording")
    p.add_argument("--summary", action="store_true", help="print the metrics, open no viewer")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.set_defaults(func=run)


def has_display() -> bool:
    """Whether a viewer window can open here (Linux needs an X11 or Wayland display)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_command(path: Path) -> list[str]:
    """Rerun's own viewer on ``path``: the ``rerun`` binary that ships with rerun-sdk."""
    from mavtrack.recording.stream import viewer_executable

    return [viewer_executable(), str(path)]


def _cell(value: Any, digits: int = 1) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _print_table(path: Path, meta: dict[str, Any], episodes: list[dict[str, Any]]) -> None:
    head = ", ".join(
        f"{k} {meta[k]}" for k in ("kind", "task", "policy", "seed") if meta.get(k) is not None
    )
    table = Table(
        title=f"{path.name}: {head}",
        caption="d in m; mean d, fluct and in D count from the first step with d < D; "
        "fluct ss over the second half (docs/metrics.md); computed from the d and r "
        "stored in the file",
    )
    table.add_column("episode", no_wrap=True)
    for col in ("steps", "return", "min d", "capture", "mean d", "fluct", "fluct ss", "in D"):
        table.add_column(col, justify="right")
    for m in episodes:
        table.add_row(
            m["episode"],
            _cell(m.get("steps")),
            _cell(m.get("return")),
            _cell(m.get("min_distance")),
            _cell(m.get("capture_step")),
            _cell(m.get("mean_distance")),
            _cell(m.get("fluctuation")),
            _cell(m.get("steady_fluctuation")),
            _cell(m.get("within_fraction"), 3),
        )
    Console().print(table)


def run(args: argparse.Namespace) -> int:
    require_extra("record", "mavtrack replay")
    from mavtrack.recording.readback import RecordingError, episode_metrics_from_file

    path = Path(args.file)
    if path.suffix != ".rrd":
        raise CLIError(f"want a .rrd file, got {path}")
    if not path.is_file():
        raise CLIError(f"no such file: {path}")
    printing = args.summary or args.json or not has_display()
    if not printing:
        try:
            return subprocess.call(viewer_command(path))
        except OSError as exc:
            raise CLIError(f"cannot start the Rerun viewer: {exc}") from None
    try:
        meta, episodes = episode_metrics_from_file(path)
    except RecordingError as exc:
        raise CLIError(str(exc)) from None
    done = [e for e in episodes if e.get("steps")]
    summary = summarize(done) if done else None
    if args.json:
        out = {"file": str(path), "meta": meta, "episodes": episodes, "summary": summary}
        print(json.dumps(json_safe(out)))
        return 0
    if not (args.summary or has_display()):
        Console(stderr=True).print("no display: printing the metrics instead of opening a viewer")
    _print_table(path, meta, episodes)
    if summary is not None and len(done) > 1:
        Console().print(
            f"mean return {summary['mean_return']:.1f}, capture rate "
            f"{summary['capture_rate']:.0%} over {summary['episodes']} episodes"
        )
    return 0
