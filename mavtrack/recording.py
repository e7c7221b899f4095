"""Rerun ``.rrd`` recordings of evaluation rollouts (and, later, flights).

Layout of a recording (timeline ``step``, one row per decision step):

| entity | archetype | what |
|---|---|---|
| ``/world/ep{i}/uav``, ``/world/ep{i}/target`` | Points2D | positions per step |
| ``/world/ep{i}/uav_path``, ``/world/ep{i}/target_path`` | LineStrips2D, static | whole paths |
| ``/metrics/ep{i}/distance`` | Scalars | d_t, m |
| ``/metrics/ep{i}/reward`` | Scalars | r_t (Eq. 9) |
| ``/summary`` | TextDocument, static | task, policy, metrics as JSON |

2-D positions are logged as (east, -north) metres, so north is up in Rerun's 2-D view
(whose y axis points down). Episodes are buffered and sent as columns, so a recording of
20 episodes x 400 steps takes milliseconds.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mavtrack.evaluate import EvalResult, Rollout
from mavtrack.metrics import json_safe

UAV_COLOR = (230, 80, 60)
TARGET_COLOR = (60, 120, 230)


def _screen_xy(states: np.ndarray) -> np.ndarray:
    """(east, -north) for Rerun's y-down 2-D view."""
    return np.stack([states[..., 0], -states[..., 1]], axis=-1)


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="world (north up)", origin="/world"),
            rrb.Vertical(
                rrb.TimeSeriesView(name="distance, m", origin="/metrics", contents="/**/distance"),
                rrb.TimeSeriesView(name="reward", origin="/metrics", contents="/**/reward"),
            ),
        ),
        collapse_panels=True,
    )


def record_rollout(
    path: str | Path,
    rollout: Rollout,
    summary: dict[str, Any] | None = None,
    application_id: str = "mavtrack",
    max_episodes: int | None = None,
) -> Path:
    """Write ``rollout`` (``(T, N, ...)`` arrays) to an ``.rrd`` file and return its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id)
    rec.save(str(path), default_blueprint=blueprint())
    steps, n = rollout.rewards.shape
    n = n if max_episodes is None else min(n, max_episodes)
    step_idx = np.arange(steps + 1)
    for i in range(n):
        uav = _screen_xy(rollout.uav[:, i])
        tgt = _screen_xy(rollout.target[:, i])
        ep = f"ep{i}"
        rec.log(f"/world/{ep}/uav_path", rr.LineStrips2D([uav], colors=[UAV_COLOR]), static=True)
        rec.log(
            f"/world/{ep}/target_path", rr.LineStrips2D([tgt], colors=[TARGET_COLOR]), static=True
        )
        rec.log(
            f"/world/{ep}/uav",
            rr.Points2D.from_fields(colors=[UAV_COLOR], radii=[8.0]),
            static=True,
        )
        rec.log(
            f"/world/{ep}/target",
            rr.Points2D.from_fields(colors=[TARGET_COLOR], radii=[8.0]),
            static=True,
        )
        idx = [rr.TimeColumn("step", sequence=step_idx)]
        rec.send_columns(
            f"/world/{ep}/uav", indexes=idx, columns=rr.Points2D.columns(positions=uav)
        )
        rec.send_columns(
            f"/world/{ep}/target", indexes=idx, columns=rr.Points2D.columns(positions=tgt)
        )
        after = [rr.TimeColumn("step", sequence=step_idx[1:])]
        rec.send_columns(
            f"/metrics/{ep}/distance",
            indexes=after,
            columns=rr.Scalars.columns(scalars=rollout.distances[:, i]),
        )
        rec.send_columns(
            f"/metrics/{ep}/reward",
            indexes=after,
            columns=rr.Scalars.columns(scalars=rollout.rewards[:, i]),
        )
    if summary is not None:
        text = json.dumps(json_safe(summary), indent=2)
        rec.log("/summary", rr.TextDocument(text, media_type="text/markdown"), static=True)
    rec.flush()
    return path


def record_eval(path: str | Path, result: EvalResult) -> Path:
    """Record an :class:`~mavtrack.evaluate.EvalResult` made with ``keep_rollout=True``."""
    if result.rollout is None:
        raise ValueError("evaluate(..., keep_rollout=True) is needed to record")
    summary = {"task": result.task, "policy": result.policy, "seed": result.seed, **result.summary}
    return record_rollout(path, result.rollout, summary)
