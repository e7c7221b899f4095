"""Stream one flight (``mavtrack fly``) to an ``.rrd`` file and/or a live viewer.

A flight is one episode under ``/flight`` with the eval layout (:mod:`.layout`), plus:

| entity | archetype | what |
|---|---|---|
| ``/flight/vn/{commanded,measured}``, ``/flight/ve/...`` | Scalars | velocity, m/s |
| ``/flight/heading/{commanded,measured}`` | Scalars | deg, clockwise from north |
| ``/flight/speed/{commanded,measured}`` | Scalars | m/s |
| ``/flight/setpoint_rate/hz`` | Scalars | setpoints sent per second |
| ``/flight/world/target_report`` | Points2D | each target fix as MAVLink reported it |
| ``/flight/events`` | TextLog | mode changes, failsafes, ... |

Decision steps are logged on ``step`` and ``sim_time``; telemetry between decisions on
``sim_time`` only. Paths grow in blocks of :data:`BLOCK` points (``.../b{k}``): each step
re-logs only the current block, so the file grows linearly with the flight.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import rerun as rr

from mavtrack.metrics import episode_metrics, json_safe
from mavtrack.recording.layout import (
    CMD_COLOR,
    PATH_RADIUS,
    TARGET_COLOR,
    UAV_COLOR,
    episode_markdown,
    flight_blueprint,
    fmt,
    heading_vectors,
    log_episode_static,
    screen_xy,
)
from mavtrack.recording.stream import open_stream, optimize_file
from sim.tracking import RewardParams

BLOCK = 32
"""Points per path block."""
FLIGHT = "/flight"
REPORT_COLOR = (120, 200, 255)
WORLD_ARROW_M = 80.0
RELATIVE_ARROW_M = 40.0
COMMANDED_KEYS = ("heading", "speed", "vn", "ve")
TERM_KEYS = ("r_d", "r_psi", "r_e")


class _Trail:
    """A growing path logged as fixed-size blocks, each re-logged only while it grows."""

    def __init__(self, rec: rr.RecordingStream, path: str, color: tuple[int, ...]) -> None:
        self.rec, self.path, self.color = rec, path, color
        self.block: list[np.ndarray] = []
        self.k = 0

    def add(self, xy: np.ndarray) -> None:
        if len(self.block) >= BLOCK:
            self.block = self.block[-1:]
            self.k += 1
        self.block.append(np.asarray(xy, dtype=np.float64))
        self.rec.log(
            f"{self.path}/b{self.k}",
            rr.LineStrips2D([np.stack(self.block)], colors=[self.color], radii=PATH_RADIUS),
        )


def _vector(name: str, value: Any, sizes: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64).reshape(-1)
    if a.size not in sizes:
        want = " or ".join(f"({s},)" for s in sizes)
        raise ValueError(f"{name} must have shape {want}, got {np.shape(value)}")
    return a


class FlightRecorder:
    """Streams one flight to an .rrd file and/or a live viewer, step by step.

    ``path``: the ``.rrd`` file to write; ``spawn``: start rerun's viewer and stream to it;
    ``connect``: stream to a running viewer (``HOST:PORT`` or a ``rerun+http://`` URL).
    ``meta`` (task, policy, connection, ...) is stored in ``/meta`` and shown in the
    summary. ``reward_params`` gives the D and L drawn as rings and levels. Data reaches a
    live viewer within 0.2 s. ``optimize``: on close, compact the file's chunks
    (``rerun rrd optimize``), which about halves it.
    """

    def __init__(
        self,
        path: str | Path | None = None,
        *,
        spawn: bool = False,
        connect: str | None = None,
        meta: dict | None = None,
        application_id: str = "mavtrack",
        reward_params: RewardParams | None = None,
        optimize: bool = True,
    ) -> None:
        self.rp = reward_params or RewardParams()
        self.meta = dict(meta or {})
        self.optimize = optimize
        live = spawn or connect is not None
        batcher = rr.ChunkBatcherConfig(flush_tick=0.2 if live else 2.0)
        self.rec, self.path = open_stream(
            application_id,
            flight_blueprint(FLIGHT),
            path,
            spawn=spawn,
            connect=connect,
            batcher=batcher,
        )
        self._closed = False
        self._step: int | None = None
        self._last_time = 0.0
        self._distances: list[float] = []
        self._rewards: list[float] = []
        ep, rec = FLIGHT, self.rec
        log_episode_static(rec, ep, self.rp.capture_radius_m, self.rp.penalty_radius_m)
        rec.log(
            f"{ep}/world/target_report",
            rr.Points2D.from_fields(colors=[REPORT_COLOR], radii=rr.Radius.ui_points(3.0)),
            static=True,
        )
        for name in ("vn", "ve", "heading", "speed"):
            rec.log(
                f"{ep}/{name}/commanded",
                rr.SeriesLines(colors=[CMD_COLOR], names=["commanded"], widths=[2.0]),
                static=True,
            )
            rec.log(
                f"{ep}/{name}/measured",
                rr.SeriesLines(colors=[UAV_COLOR], names=["measured"], widths=[1.5]),
                static=True,
            )
        rec.log(
            f"{ep}/setpoint_rate/hz",
            rr.SeriesLines(colors=[UAV_COLOR], names=["setpoint rate"]),
            static=True,
        )
        stored = json_safe(
            self.meta
            | {
                "kind": "flight",
                "episodes": [ep.strip("/")],
                "capture_radius_m": self.rp.capture_radius_m,
                "penalty_radius_m": self.rp.penalty_radius_m,
            }
        )
        rec.log("/meta", rr.TextDocument(json.dumps(stored), media_type="text/plain"), static=True)
        self._trails = {
            "uav": _Trail(rec, f"{ep}/world/uav_path", UAV_COLOR),
            "target": _Trail(rec, f"{ep}/world/target_path", TARGET_COLOR),
            "relative": _Trail(rec, f"{ep}/relative/path", UAV_COLOR),
            "report": _Trail(rec, f"{ep}/world/target_report_path", REPORT_COLOR),
        }
        self._write_summary(None, final=False)

    # -- timelines -----------------------------------------------------------------------
    def _at_step(self, step: int, sim_time_s: float) -> None:
        self._last_time = float(sim_time_s)
        self.rec.set_time("step", sequence=int(step))
        self.rec.set_time("sim_time", duration=float(sim_time_s))

    def _at_time(self, sim_time_s: float, with_step: bool) -> None:
        self._last_time = float(sim_time_s)
        self.rec.reset_time()
        self.rec.set_time("sim_time", duration=float(sim_time_s))
        if with_step and self._step is not None:
            self.rec.set_time("step", sequence=self._step)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("FlightRecorder is closed")

    # -- the API -------------------------------------------------------------------------
    def log_step(
        self,
        step: int,
        sim_time_s: float,
        uav: np.ndarray,
        target: np.ndarray,
        distance: float,
        reward: float,
        reward_terms: dict[str, float],
        action: np.ndarray,
        commanded: dict[str, float],
        setpoint_rate_hz: float,
    ) -> None:
        """One decision step: measured UAV (x, y, heading, speed), the target estimate
        ((2,) or (4,)), d, r and its terms (Eq. 9), the action and what was commanded."""
        self._check_open()
        u = _vector("uav", uav, (4,))
        t = _vector("target", target, (2, 4))
        a = _vector("action", action, (2,))
        missing = [k for k in TERM_KEYS if k not in reward_terms]
        if missing:
            raise ValueError(f"reward_terms lacks {missing}")
        missing = [k for k in COMMANDED_KEYS if k not in commanded]
        if missing:
            raise ValueError(f"commanded lacks {missing}")
        self._step = int(step)
        self._at_step(step, sim_time_s)
        rec, ep = self.rec, FLIGHT
        uxy, txy = screen_xy(u), screen_xy(t)
        rel = uxy - txy
        rec.log(
            f"{ep}/world/uav",
            rr.Points2D([uxy]),
            rr.Arrows2D(origins=[uxy], vectors=[heading_vectors(u[2], WORLD_ARROW_M)]),
        )
        if t.size == 4:
            heading = rr.Arrows2D(origins=[txy], vectors=[heading_vectors(t[2], WORLD_ARROW_M)])
            rec.log(f"{ep}/world/target", rr.Points2D([txy, txy]), heading)
        else:
            rec.log(f"{ep}/world/target", rr.Points2D([txy, txy]))
        rec.log(
            f"{ep}/relative/uav",
            rr.Points2D([rel]),
            rr.Arrows2D(origins=[rel], vectors=[heading_vectors(u[2], RELATIVE_ARROW_M)]),
        )
        self._trails["uav"].add(uxy)
        self._trails["target"].add(txy)
        self._trails["relative"].add(rel)
        rec.log(f"{ep}/distance/d", rr.Scalars(float(distance)))
        rec.log(f"{ep}/distance/D", rr.Scalars(self.rp.capture_radius_m))
        rec.log(f"{ep}/distance/L", rr.Scalars(self.rp.penalty_radius_m))
        terms = [float(reward)] + [float(reward_terms[k]) for k in TERM_KEYS]
        rec.log(f"{ep}/reward", rr.Scalars(terms))
        rec.log(f"{ep}/action", rr.Scalars(a))
        rec.log(f"{ep}/heading/commanded", rr.Scalars(math.degrees(float(commanded["heading"]))))
        for k in ("speed", "vn", "ve"):
            rec.log(f"{ep}/{k}/commanded", rr.Scalars(float(commanded[k])))
        self._log_measured(u, u[3] * math.cos(u[2]), u[3] * math.sin(u[2]))
        rec.log(f"{ep}/setpoint_rate/hz", rr.Scalars(float(setpoint_rate_hz)))
        self._distances.append(float(distance))
        self._rewards.append(float(reward))

    def _log_measured(self, u: np.ndarray, vn: float, ve: float) -> None:
        rec, ep = self.rec, FLIGHT
        rec.log(f"{ep}/heading/measured", rr.Scalars(math.degrees(float(u[2]))))
        rec.log(f"{ep}/speed/measured", rr.Scalars(float(u[3])))
        rec.log(f"{ep}/vn/measured", rr.Scalars(float(vn)))
        rec.log(f"{ep}/ve/measured", rr.Scalars(float(ve)))

    def log_telemetry(
        self, sim_time_s: float, uav: np.ndarray, measured_vn: float, measured_ve: float
    ) -> None:
        """Raw telemetry between decisions (any rate), on the ``sim_time`` timeline only."""
        self._check_open()
        u = _vector("uav", uav, (4,))
        self._at_time(sim_time_s, with_step=False)
        self._log_measured(u, measured_vn, measured_ve)

    def log_target_report(self, sim_time_s: float, x: float, y: float) -> None:
        """One target fix as MAVLink reported it (x east, y north, m)."""
        self._check_open()
        self._at_time(sim_time_s, with_step=True)
        xy = screen_xy(np.array([float(x), float(y)]))
        self.rec.log(f"{FLIGHT}/world/target_report", rr.Points2D([xy]))
        self._trails["report"].add(xy)

    def log_event(self, sim_time_s: float, kind: str, text: str, level: str = "INFO") -> None:
        """A mode change, failsafe, ... as a text-log line ``kind: text``."""
        self._check_open()
        self._at_time(sim_time_s, with_step=True)
        self.rec.log(f"{FLIGHT}/events", rr.TextLog(f"{kind}: {text}", level=level.upper()))

    def _write_summary(self, summary: dict | None, final: bool) -> dict[str, Any] | None:
        metrics = None
        info: dict[str, Any] = {k: v for k, v in self.meta.items() if not isinstance(v, dict)}
        if self._distances:
            metrics = episode_metrics(self._distances, self._rewards, self.rp.capture_radius_m)
        info["steps"] = len(self._distances)
        title = "flight" if final else "flight (in progress)"
        text = episode_markdown(title, metrics or {}, info)
        if summary:
            text += "\n| flight | value |\n|---|---:|\n"
            text += "".join(f"| {k} | {fmt(v, 2)} |\n" for k, v in summary.items())
        self.rec.log(
            f"{FLIGHT}/summary", rr.TextDocument(text, media_type="text/markdown"), static=True
        )
        return metrics

    def close(self, summary: dict | None = None) -> Path | None:
        """Write the summary view (metrics from the logged d and r, plus ``summary``), flush
        and return the file path (None when only streaming). Closing twice is a no-op."""
        if self._closed:
            return self.path
        self._write_summary(summary, final=True)
        self._closed = True
        self.rec.flush()
        self.rec.disconnect()
        if self.path is not None and self.optimize:
            optimize_file(self.path)
        return self.path

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is not None and not self._closed:
            self.log_event(self._last_time, "error", repr(exc), "ERROR")
        self.close()
