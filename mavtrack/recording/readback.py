"""Read a mavtrack ``.rrd`` back with rerun's own reader: entities, views, episode metrics."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rerun.chunk import RrdReader

from mavtrack.metrics import episode_metrics
from mavtrack.recording.layout import REWARD_SERIES
from mavtrack.recording.query import is_under, matching

VIEW_DATA: dict[str, frozenset[str]] = {
    "2D": frozenset({"Points2D:positions", "LineStrips2D:strips", "Arrows2D:vectors"}),
    "TimeSeries": frozenset({"Scalars:scalars"}),
    "TextDocument": frozenset({"TextDocument:text"}),
    "TextLog": frozenset({"TextLog:text"}),
}
"""The components that give each view class (``ViewBlueprint:class_identifier``) data."""


class RecordingError(ValueError):
    """The file is not a readable mavtrack recording."""


@dataclass(frozen=True)
class View:
    name: str
    kind: str
    origin: str
    query: tuple[str, ...]


def _reader(path: str | Path) -> RrdReader:
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"no such file: {p}")
    try:
        return RrdReader(str(p))
    except Exception as exc:  # rerun raises its own error types
        raise RecordingError(f"{p} is not a readable .rrd file ({exc})") from None


def _first(rb: Any, column: str) -> Any:
    values = rb.column(column).to_pylist()
    return values[0][0] if values and values[0] else None


def read_entities(path: str | Path) -> dict[str, set[str]]:
    """Each logged entity of the (first) recording -> the components it holds data for."""
    reader = _reader(path)
    out: dict[str, set[str]] = {}
    for chunk in reader.stream().collect().stream():
        names = chunk.to_record_batch().schema.names
        comps = {n for n in names if ":" in n}
        out.setdefault(chunk.entity_path, set()).update(comps)
    return out


def read_views(path: str | Path) -> list[View]:
    """The views of the blueprint stored in the file (by ``save(default_blueprint=...)``)."""
    reader = _reader(path)
    blueprints = reader.blueprints()
    if not blueprints:
        raise RecordingError(f"{path} holds no blueprint")
    props: dict[str, dict[str, Any]] = {}
    for chunk in reader.stream(store=blueprints[-1]).collect().stream():
        ep = chunk.entity_path
        if not ep.startswith("/view/"):
            continue
        rb = chunk.to_record_batch()
        view_id = ep.removeprefix("/view/").removesuffix("/ViewContents")
        d = props.setdefault(view_id, {})
        for col in rb.schema.names:
            if col.startswith(("ViewBlueprint:", "ViewContents:")):
                values = rb.column(col).to_pylist()
                if values and values[-1] is not None:
                    d[col] = values[-1]
    views = []
    for d in props.values():
        if "ViewBlueprint:class_identifier" not in d:
            continue
        views.append(
            View(
                name=(d.get("ViewBlueprint:display_name") or [""])[0],
                kind=d["ViewBlueprint:class_identifier"][0],
                origin=(d.get("ViewBlueprint:space_origin") or ["/"])[0],
                query=tuple(d.get("ViewContents:query") or ["$origin/**"]),
            )
        )
    return views


def view_contents(path: str | Path) -> dict[View, list[str]]:
    """Each stored view -> the logged entities its query shows, as rerun evaluates it.

    Only entities holding data that the view's class draws count; spatial views only see
    entities at or below their origin.
    """
    entities = read_entities(path)
    out = {}
    for v in read_views(path):
        wanted = VIEW_DATA.get(v.kind)
        found = []
        for e in matching(v.query, v.origin, entities):
            if wanted is not None and not entities[e] & wanted:
                continue
            if v.kind in ("2D", "3D") and not is_under(e, v.origin):
                continue
            found.append(e)
        out[v] = found
    return out


def read_meta(path: str | Path) -> dict[str, Any]:
    """The ``/meta`` document (task, policy, D, L, episode roots, ...)."""
    for chunk in _reader(path).stream().collect().stream():
        if chunk.entity_path == "/meta":
            text = _first(chunk.to_record_batch(), "TextDocument:text")
            if text:
                return json.loads(text)
    raise RecordingError(f"{path} has no /meta: not a mavtrack recording")


def _timeline_seconds(column: Any) -> list[float | None]:
    """A timeline column as floats: sequence values as they are, durations and timestamps
    in seconds (from the integer ticks, so nanosecond values need no ``timedelta``)."""
    import pyarrow as pa

    if pa.types.is_duration(column.type) or pa.types.is_timestamp(column.type):
        per_s = {"s": 1, "ms": 10**3, "us": 10**6, "ns": 10**9}[column.type.unit]
        ticks = column.cast(pa.int64()).to_pylist()
        return [None if x is None else x / per_s for x in ticks]
    return [None if x is None else float(x) for x in column.to_pylist()]


def read_series(
    path: str | Path, entity: str, timeline: str = "step"
) -> tuple[np.ndarray, np.ndarray]:
    """``(times, values)`` of a Scalars entity on ``timeline``; values ``(rows, instances)``."""
    times: list[float] = []
    rows: list[list[float]] = []
    for chunk in _reader(path).stream().collect().stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        if timeline not in rb.schema.names or "Scalars:scalars" not in rb.schema.names:
            continue
        t = _timeline_seconds(rb.column(timeline))
        v = rb.column("Scalars:scalars").to_pylist()
        for ti, vi in zip(t, v, strict=True):
            if ti is not None and vi is not None:
                times.append(ti)
                rows.append(vi)
    order = np.argsort(times, kind="stable")
    width = max((len(r) for r in rows), default=1)
    vals = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        vals[i, : len(r)] = r
    return np.asarray(times)[order], vals[order]


def episode_metrics_from_file(path: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """``(meta, per-episode metrics)`` computed (docs/metrics.md) from the logged d and r."""
    meta = read_meta(path)
    radius = float(meta.get("capture_radius_m", 100.0))
    out = []
    for name in meta.get("episodes", []):
        _, d = read_series(path, f"/{name}/distance/d")
        _, r = read_series(path, f"/{name}/reward")
        if d.size == 0:
            m: dict[str, Any] = {"episode": name, "steps": 0}
        else:
            m = {"episode": name} | episode_metrics(d[:, 0], r[:, REWARD_SERIES.index("r")], radius)
        out.append(m)
    return meta, out
