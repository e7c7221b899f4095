"""``mavtrack tasks``: list the built-in tasks, or print one as a TOML task file."""

from __future__ import annotations

import argparse
import json
import math

from rich.console import Console
from rich.table import Table

from mavtrack.cli import CLIError
from sim.tasks import BUILTIN_TASKS, TaskFileError, resolve_task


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
        print(json.dumps({n: t.to_toml_dict() for n, t in BUILTIN_TASKS.items()}))
        return 0
    table = Table(title="built-in tasks")
    for col in ("name", "UAV start", "target start", "motion", "description"):
        table.add_column(col)
    for t in BUILTIN_TASKS.values():
        table.add_row(
            t.name,
            f"({t.uav.x:g}, {t.uav.y:g}) {t.uav.speed:g} m/s",
            f"({t.target.x:g}, {t.target.y:g}) {t.target.speed:g} m/s "
            f"hdg {math.degrees(t.target.heading):g}",
            t.motion.name,
            t.description,
        )
    Console().print(table)
    return 0
