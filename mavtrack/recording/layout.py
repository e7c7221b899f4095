"""Entity paths, styling and blueprints shared by eval and flight recordings.

One *episode* (an eval episode or a flight) lives under its own root ``/{ep}``:

| entity | archetype | what |
|---|---|---|
| ``{ep}/world/uav`` | Points2D + Arrows2D | position and heading |
| ``{ep}/world/target`` | Points2D + Arrows2D | position (+ a disc of radius D), heading |
| ``{ep}/world/uav_path``, ``{ep}/world/target_path`` | LineStrips2D | the paths |
| ``{ep}/relative/uav`` | Points2D + Arrows2D | UAV - target, and the UAV's heading |
| ``{ep}/relative/path`` | LineStrips2D | the UAV's path relative to the target |
| ``{ep}/relative/rings``, ``{ep}/relative/target`` | LineStrips2D, Points2D | D, L rings |
| ``{ep}/distance/d``, ``{ep}/distance/D``, ``{ep}/distance/L`` | Scalars | d_t and levels, m |
| ``{ep}/reward`` | Scalars x 4 | r, r_d, r_psi, r_e (Eqs. 6-9), one named series each |
| ``{ep}/action`` | Scalars x 2 | turn, accel: the normalised action |
| ``{ep}/summary`` | TextDocument | the episode's metrics as a markdown table |

Positions are logged as (east, -north) metres, so north is up in Rerun's y-down 2-D view.
Timelines: ``step`` (decision index, sequence) and ``sim_time`` (vehicle time, duration).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

UAV_COLOR = (230, 80, 60)
TARGET_COLOR = (60, 120, 230)
ZONE_COLOR = (60, 120, 230, 45)
D_COLOR = (40, 160, 70)
L_COLOR = (230, 150, 30)
CMD_COLOR = (150, 150, 150)
REWARD_COLORS = {
    "r": (235, 235, 235),
    "r_d": (60, 120, 230),
    "r_psi": (170, 80, 200),
    "r_e": (40, 160, 70),
}
ACTION_COLORS = {"turn": (230, 80, 60), "accel": (60, 120, 230)}
RELATIVE_SPAN_M = 600.0
"""Half-width of the target-centred view: L = 500 m plus a margin."""
DISTANCE_AXIS_M = (0.0, 600.0)
"""y-range of the distance plots: the 0-L band with room above L."""
PATH_RADIUS = rr.Radius.ui_points(1.2)
POINT_RADIUS = rr.Radius.ui_points(6.0)
ARROW_RADIUS = rr.Radius.ui_points(1.5)

EPISODE_PALETTE = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
]


def episode_color(i: int) -> tuple[int, int, int]:
    return EPISODE_PALETTE[i % len(EPISODE_PALETTE)]


def screen_xy(states: np.ndarray) -> np.ndarray:
    """(east, -north) of ``(..., >=2)`` states, for Rerun's y-down 2-D view."""
    states = np.asarray(states, dtype=np.float64)
    return np.stack([states[..., 0], -states[..., 1]], axis=-1)


def heading_vectors(heading: np.ndarray, length: float) -> np.ndarray:
    """Screen-space arrows of ``length`` metres for compass headings (rad, cw from north)."""
    heading = np.asarray(heading, dtype=np.float64)
    return np.stack([np.sin(heading) * length, -np.cos(heading) * length], axis=-1)


def ring(radius: float, n: int = 96) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    return np.stack([radius * np.sin(a), radius * np.cos(a)], axis=-1)


REWARD_SERIES = ("r", "r_d", "r_psi", "r_e")
"""The instances of ``{ep}/reward``, in order."""
ACTION_SERIES = ("turn", "accel")
"""The instances of ``{ep}/action``: a = (omega / omega_max, n / n_max)."""


def log_episode_static(
    rec: rr.RecordingStream,
    ep: str,
    capture_radius_m: float,
    penalty_radius_m: float,
    color: tuple[int, int, int] = UAV_COLOR,
) -> None:
    """Styling, rings and series names of one episode (static, logged once)."""
    radii = (capture_radius_m, penalty_radius_m)
    rec.log(
        f"{ep}/world/uav",
        rr.Points2D.from_fields(colors=[UAV_COLOR], radii=POINT_RADIUS),
        rr.Arrows2D.from_fields(colors=[UAV_COLOR], radii=ARROW_RADIUS),
        static=True,
    )
    rec.log(  # instance 0: the target, instance 1: the disc of radius D around it
        f"{ep}/world/target",
        rr.Points2D.from_fields(
            colors=[TARGET_COLOR, ZONE_COLOR], radii=[float(POINT_RADIUS), capture_radius_m]
        ),
        rr.Arrows2D.from_fields(colors=[TARGET_COLOR], radii=ARROW_RADIUS),
        static=True,
    )
    rec.log(
        f"{ep}/relative/uav",
        rr.Points2D.from_fields(colors=[UAV_COLOR], radii=POINT_RADIUS),
        rr.Arrows2D.from_fields(colors=[UAV_COLOR], radii=ARROW_RADIUS),
        static=True,
    )
    rec.log(
        f"{ep}/relative/rings",
        rr.LineStrips2D(
            [ring(capture_radius_m), ring(penalty_radius_m)],
            colors=[D_COLOR, L_COLOR],
            radii=rr.Radius.ui_points(1.5),
        ),
        rr.Points2D(  # the ring labels, just outside each ring to the north-east
            [[(r + 50) * math.sqrt(0.5), -(r + 50) * math.sqrt(0.5)] for r in radii],
            colors=[D_COLOR, L_COLOR],
            radii=rr.Radius.ui_points(2.0),
            labels=[f"D = {capture_radius_m:g} m", f"L = {penalty_radius_m:g} m"],
            show_labels=True,
        ),
        static=True,
    )
    rec.log(
        f"{ep}/relative/target",
        rr.Points2D([[0.0, 0.0]], colors=[TARGET_COLOR], radii=POINT_RADIUS),
        static=True,
    )
    series = [
        (f"{ep}/distance/d", ["d"], [color], [2.0]),
        (f"{ep}/distance/D", [f"D = {capture_radius_m:g} m"], [D_COLOR], [1.5]),
        (f"{ep}/distance/L", [f"L = {penalty_radius_m:g} m"], [L_COLOR], [1.5]),
        (
            f"{ep}/reward",
            list(REWARD_SERIES),
            [REWARD_COLORS[k] for k in REWARD_SERIES],
            [2.0, 1.2, 1.2, 1.2],
        ),
        (
            f"{ep}/action",
            list(ACTION_SERIES),
            [ACTION_COLORS[k] for k in ACTION_SERIES],
            [1.5, 1.5],
        ),
    ]
    for path, names, colors, widths in series:
        rec.log(path, rr.SeriesLines(colors=colors, names=names, widths=widths), static=True)


def tracking_span(distances: np.ndarray, capture_radius_m: float, penalty_radius_m: float) -> float:
    """Half-width of a target-centred view that frames the tracking band of ``(T, N)`` d.

    The band is d from each episode's first capture (d < D; else from entering L, else the
    last step) on; the span is 1.2 x its 98th percentile, kept within [1.5 D, L + 100 m].
    """
    d = np.asarray(distances, dtype=np.float64).reshape(len(distances), -1)
    band = []
    for col in d.T:
        for radius in (capture_radius_m, penalty_radius_m):
            hit = np.flatnonzero(col < radius)
            if hit.size:
                band.append(col[hit[0] :])
                break
        else:
            band.append(col[-1:])
    p98 = float(np.percentile(np.concatenate(band), 98))
    return float(np.clip(1.2 * p98, 1.5 * capture_radius_m, penalty_radius_m + 100.0))


def _whole_time() -> rrb.TimeAxis:
    """A time axis over the whole recording (a flight's plots otherwise open on a window)."""
    inf = rrb.TimeRangeBoundary.infinite()
    return rrb.TimeAxis(link="Independent", view_range=rrb.TimeRange(start=inf, end=inf))


def _bounds(span: float) -> rrb.VisualBounds2D:
    return rrb.VisualBounds2D(x_range=(-span, span), y_range=(-span, span))


def world_bounds(*states: np.ndarray, margin: float = 0.08) -> rrb.VisualBounds2D:
    """Bounds of the screen-space points of ``states`` (``(..., >=2)`` arrays) plus a margin."""
    xy = np.concatenate([screen_xy(s).reshape(-1, 2) for s in states])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = margin * float(max(hi - lo)) + 50.0
    return rrb.VisualBounds2D(
        x_range=(float(lo[0] - pad), float(hi[0] + pad)),
        y_range=(float(lo[1] - pad), float(hi[1] + pad)),
    )


def episode_tab(
    ep: str,
    title: str,
    span: float = RELATIVE_SPAN_M,
    world: rrb.VisualBounds2D | None = None,
    whole_time: bool = False,
    tab: str | None = None,
) -> rrb.Container:
    """The tab of one episode: the two maps on the left, plots and summary on the right.

    ``whole_time`` fixes each plot's time axis to the whole recording; ``tab`` names the
    tab (default: ``title``, which prefixes the map views' names).
    """
    axis_x = _whole_time() if whole_time else None
    maps = rrb.Vertical(
        rrb.Spatial2DView(
            name=f"{title}: target-centred (UAV - target, north up)",
            origin=f"{ep}/relative",
            visual_bounds=_bounds(span),
        ),
        rrb.Spatial2DView(
            name=f"{title}: world (north up)", origin=f"{ep}/world", visual_bounds=world
        ),
        row_shares=[3, 2],
    )
    plots = rrb.Vertical(
        rrb.TimeSeriesView(
            name="distance d, m",
            origin=f"{ep}/distance",
            axis_x=axis_x,
            axis_y=rrb.ScalarAxis(range=DISTANCE_AXIS_M, zoom_lock=False),
            plot_legend=rrb.PlotLegend(corner="RightTop"),
        ),
        rrb.TimeSeriesView(
            name="reward r = r_d + r_psi + r_e (Eq. 9)",
            origin=f"{ep}/reward",
            axis_x=axis_x,
            plot_legend=rrb.PlotLegend(corner="RightBottom"),
        ),
        rrb.TimeSeriesView(
            name="action (normalised)",
            origin=f"{ep}/action",
            axis_x=axis_x,
            plot_legend=rrb.PlotLegend(corner="RightBottom"),
        ),
        rrb.TextDocumentView(name="summary", origin=f"{ep}/summary"),
        row_shares=[3, 3, 2, 3],
    )
    return rrb.Horizontal(maps, plots, column_shares=[1, 1], name=tab or title)


def _panels(timeline: str) -> list[Any]:
    return [
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=timeline, play_state="following"),
    ]


def eval_blueprint(
    tabs: Sequence[rrb.Container],
    roots: Sequence[str],
    penalty_radius_m: float = 500.0,
    band_span: float = RELATIVE_SPAN_M,
) -> rrb.Blueprint:
    """An "all episodes" overview tab (episode roots ``roots``), then the episode ``tabs``.

    The overview shows every episode target-centred twice: out to L (the approach) and
    zoomed to the tracking band (``band_span``), then all distances and the summary table.
    """
    maps = [f"+ {ep}/relative/path" for ep in roots]
    maps += [f"+ {ep}/relative/uav" for ep in roots]
    maps += [f"+ {roots[0]}/relative/rings", f"+ {roots[0]}/relative/target"]
    overview = rrb.Grid(
        rrb.Spatial2DView(
            name="all episodes: target-centred (UAV - target, north up)",
            origin="/",
            contents=maps,
            visual_bounds=_bounds(penalty_radius_m + 100.0),
        ),
        rrb.Spatial2DView(
            name="all episodes: target-centred, the tracking band",
            origin="/",
            contents=maps,
            visual_bounds=_bounds(band_span),
        ),
        rrb.TimeSeriesView(
            name="distance d, m, all episodes",
            origin="/",
            contents=[f"+ {ep}/distance/d" for ep in roots]
            + [f"+ {roots[0]}/distance/D", f"+ {roots[0]}/distance/L"],
            axis_y=rrb.ScalarAxis(range=DISTANCE_AXIS_M, zoom_lock=False),
            plot_legend=rrb.PlotLegend(visible=False),
        ),
        rrb.TextDocumentView(name="summary", origin="/summary"),
        grid_columns=2,
        row_shares=[3, 2],
        name="all episodes",
    )
    return rrb.Blueprint(rrb.Tabs(overview, *tabs, active_tab=0), *_panels("step"))


def flight_blueprint(ep: str = "/flight", title: str = "flight") -> rrb.Blueprint:
    """The eval episode layout for one flight, plus a tab of vehicle-side series."""
    tracking = episode_tab(ep, title, whole_time=True)
    vehicle = rrb.Horizontal(
        rrb.Vertical(
            rrb.TimeSeriesView(
                name="north velocity vn, m/s", origin=f"{ep}/vn", axis_x=_whole_time()
            ),
            rrb.TimeSeriesView(
                name="east velocity ve, m/s", origin=f"{ep}/ve", axis_x=_whole_time()
            ),
            rrb.TimeSeriesView(
                name="setpoint rate, Hz", origin=f"{ep}/setpoint_rate", axis_x=_whole_time()
            ),
        ),
        rrb.Vertical(
            rrb.TimeSeriesView(
                name="heading, deg (cw from north)", origin=f"{ep}/heading", axis_x=_whole_time()
            ),
            rrb.TimeSeriesView(name="speed, m/s", origin=f"{ep}/speed", axis_x=_whole_time()),
            rrb.TextLogView(name="events", origin=f"{ep}/events"),
        ),
        name="vehicle: commanded vs measured",
    )
    return rrb.Blueprint(rrb.Tabs(tracking, vehicle, active_tab=0), *_panels("sim_time"))


def fmt(value: Any, digits: int = 1) -> str:
    """A table cell: ``-`` for None, floats to ``digits`` places."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return "-"
        return f"{value:.{digits}f}"
    return str(value)


METRIC_ROWS: tuple[tuple[str, str, int], ...] = (
    ("return", "return (sum of r)", 1),
    ("min_distance", "min d, m", 1),
    ("capture_step", "first step with d < D", 0),
    ("mean_distance", "mean d after capture, m", 1),
    ("fluctuation", "fluctuation (max - min d after capture), m", 1),
    ("steady_fluctuation", "fluctuation over the second half, m", 1),
    ("within_fraction", "fraction of steps in D after capture", 3),
)


def episode_markdown(title: str, metrics: dict[str, Any], info: dict[str, Any]) -> str:
    """One episode's metrics (docs/metrics.md) as a two-column markdown table."""
    rows = [(k, v) for k, v in info.items()]
    text = [f"### {title}", "", "| metric | value |", "|---|---:|"]
    text += [f"| {k} | {fmt(v, 2)} |" for k, v in rows]
    text += [f"| {label} | {fmt(metrics.get(key), d)} |" for key, label, d in METRIC_ROWS]
    return "\n".join(text) + "\n"


def eval_markdown(
    header: dict[str, Any], episodes: Sequence[dict[str, Any]], summary: dict[str, Any]
) -> str:
    """The eval summary: a header line, one row per episode and a mean row."""
    head = ", ".join(f"{k} **{fmt(v, 2)}**" for k, v in header.items())
    cols = (
        "episode",
        "seed",
        "return",
        "min d",
        "capture step",
        "mean d",
        "fluct",
        "fluct ss",
        "in D",
    )
    lines = [
        "### evaluation",
        "",
        head,
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "---:|" * len(cols),
    ]

    def row(name: str, seed: Any, m: dict[str, Any], ret: Any) -> str:
        cells = [
            name,
            fmt(seed),
            fmt(ret, 1),
            fmt(m.get("min_distance"), 1),
            fmt(m.get("capture_step"), 1),
            fmt(m.get("mean_distance"), 1),
            fmt(m.get("fluctuation"), 1),
            fmt(m.get("steady_fluctuation"), 1),
            fmt(m.get("within_fraction"), 3),
        ]
        return "| " + " | ".join(cells) + " |"

    for i, m in enumerate(episodes):
        lines.append(row(f"ep {i}", m.get("seed"), m, m.get("return")))
    lines.append(row("**mean**", "", summary, summary.get("mean_return")))
    lines += [
        "",
        f"capture rate **{fmt(summary.get('capture_rate'), 2)}**; distances in m; "
        "mean d, fluct and in D count from the first step with d < D; fluct ss over the "
        "second half of the episode (docs/metrics.md).",
    ]
    return "\n".join(lines) + "\n"
