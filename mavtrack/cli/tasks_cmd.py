"""``mavtrack tasks``: list the built-in tasks, or print one as a TOML task file.

The list shows each target motion's heading persistence c = E[exp(i omega)] and mean
speed (``sim/motion_stats.py``), and for each training mode its distance to the nearest
test task's motion (a training mode closer than 0.1 would have that test task's motion).
"""

from __future__ import annotations

import argparse
import json
import math

from rich.console import Console
from rich.table import Table

from mavtrack.cli import CLIError
from sim.motion_stats import (
    SAME_MOTION_TOL,
    closed_form_persistence,
    format_persistence,
    motion_distance,
    motion_signature,
)
from sim.tasks import BUILTIN_TASKS, TEST_TASKS, TRAIN_TASKS, Task, TaskFileError, resolve_task


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tasks",
        help="list built-in tasks or show one",
        description="List the built-in tasks, or show one task (built-in or .toml) as TOML, "
        "ready to copy into a file and edit (schema: docs/tasks.md).",
    )
    p.add_argument("task", nargs="?", help="a task name or .toml file to show")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def _toml(data: dict, prefix: str = "") -> str:
    lines: list[str] = []
    tables: list[tuple[str, dict]] = []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        elif isinstance(value, bool):
            lines.append(f"{key} = {str(value).lower()}")
        elif isinstance(value, str):
            lines.append(f"{key} = {json.dumps(value, ensure_ascii=False)}")
        else:
            lines.append(f"{key} = {value!r}")
    for key, value in tables:
        lines.append(f"\n[{prefix}{key}]")
        lines.append(_toml(value, f"{prefix}{key}."))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.task:
        try:
            task = resolve_task(args.task)
        except (TaskFileError, ValueError) as exc:
            raise CLIError(str(exc)) from None
        data = task.to_toml_dict()
        print(json.dumps(data, indent=2) if args.json else _toml(data))
        return 0
    if args.json:
        out = {n: t.to_toml_dict() | {"motion_stats": _stats(t)} for n, t in BUILTIN_TASKS.items()}
        print(json.dumps(out))
        return 0
    table = Table(
        title="built-in tasks",
        caption="c = E\\[exp(i omega)]: heading persistence per step (1 straight, 0 forgets its "
        "heading, < 0 reverses; docs/tasks.md); v: mean target speed; nearest test: the "
        f"closest test-task motion and its distance (same motion below {SAME_MOTION_TOL:g})",
    )
    for col in ("name", "UAV start", "target start", "motion", "c", "v m/s", "nearest test"):
        table.add_column(col)
    table.add_column("description")
    for t in BUILTIN_TASKS.values():
        st = _stats(t)
        near = st.get("nearest_test")
        table.add_row(
            t.name,
            f"({t.uav.x:g}, {t.uav.y:g}) {t.uav.speed:g} m/s",
            f"({t.target.x:g}, {t.target.y:g}) {t.target.speed:g} m/s "
            f"hdg {math.degrees(t.target.heading):g}",
            t.motion.name,
            format_persistence(complex(*st["persistence"])),
            f"{st['mean_speed']:.1f}",
            f"{near} ({st['nearest_test_distance']:.2f})" if near else "",
            t.description,
        )
    Console().print(table)
    return 0


def _stats(task: Task) -> dict:
    """The motion statistics of a built-in task: c (closed form for the ``paper`` model,
    simulated otherwise), mean speed, and for a training mode its nearest test motion."""
    sig = motion_signature(task)
    exact = closed_form_persistence(task)
    c = sig.persistence if exact is None else exact
    out: dict = {
        "persistence": [round(c.real, 4), round(c.imag, 4)],
        "mean_speed": round(sig.mean_speed, 3),
        "rms_displacement_m": round(sig.rms_displacement, 1),
    }
    if task.name in TRAIN_TASKS:
        dist, name = min((motion_distance(task, BUILTIN_TASKS[n]), n) for n in TEST_TASKS)
        out["nearest_test"], out["nearest_test_distance"] = name, round(dist, 4)
    return out
