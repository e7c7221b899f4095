"""Write evaluation rollouts to Rerun: one episode root ``/ep{i}`` each, sent as columns.

Each episode's arrays are sent with ``send_columns`` (one call per entity), so 20 episodes x
400 steps take milliseconds and the file grows linearly. See :mod:`.layout` for the entities.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from mavtrack.evaluate import EvalResult, Rollout
from mavtrack.metrics import batch_episode_metrics, json_safe, summarize
from mavtrack.recording.layout import (
    PATH_RADIUS,
    REWARD_SERIES,
    TARGET_COLOR,
    UAV_COLOR,
    episode_color,
    episode_markdown,
    episode_tab,
    eval_blueprint,
    eval_markdown,
    heading_vectors,
    log_episode_static,
    screen_xy,
    tracking_span,
    world_bounds,
)
from mavtrack.recording.stream import open_stream
from sim.tracking import RewardParams

WORLD_M = 80.0
"""Heading arrow length in the world view, m."""
REL_M = 40.0
"""Heading arrow length in the target-centred view, m."""


def episode_root(i: int) -> str:
    return f"/ep{i}"


def _send(rec: rr.RecordingStream, path: str, idx: list[rr.TimeColumn], columns: Any) -> None:
    rec.send_columns(path, indexes=idx, columns=columns)


def _multi(values: np.ndarray) -> Any:
    """Scalars columns with ``values.shape[1]`` series (instances) per row."""
    rows, k = values.shape
    return rr.Scalars.columns(scalars=values.reshape(-1)).partition([k] * rows)


def log_episode(
    rec: rr.RecordingStream,
    ep: str,
    ro: Rollout,
    i: int,
    rp: RewardParams,
    metrics: dict[str, Any] | None = None,
    title: str | None = None,
) -> None:
    """Send episode ``i`` of ``ro`` under root ``ep`` (columns; paths as static strips)."""
    steps = ro.rewards.shape[0]
    log_episode_static(rec, ep, rp.capture_radius_m, rp.penalty_radius_m, episode_color(i))
    uav, tgt = ro.uav[:, i], ro.target[:, i]
    uxy, txy = screen_xy(uav), screen_xy(tgt)
    rel = uxy - txy
    k = np.arange(steps + 1)
    all_idx = [
        rr.TimeColumn("step", sequence=k),
        rr.TimeColumn("sim_time", duration=k * ro.dt),
    ]
    after = [
        rr.TimeColumn("step", sequence=k[1:]),
        rr.TimeColumn("sim_time", duration=k[1:] * ro.dt),
    ]
    zone = np.stack([txy, txy], axis=1).reshape(-1, 2)  # the target and its D disc
    pos = rr.Points2D.columns
    arrows = rr.Arrows2D.columns
    _send(
        rec,
        f"{ep}/world/uav",
        all_idx,
        [*pos(positions=uxy), *arrows(origins=uxy, vectors=heading_vectors(uav[:, 2], WORLD_M))],
    )
    _send(
        rec,
        f"{ep}/world/target",
        all_idx,
        [
            *pos(positions=zone).partition([2] * (steps + 1)),
            *arrows(origins=txy, vectors=heading_vectors(tgt[:, 2], WORLD_M)),
        ],
    )
    _send(
        rec,
        f"{ep}/relative/uav",
        all_idx,
        [*pos(positions=rel), *arrows(origins=rel, vectors=heading_vectors(uav[:, 2], REL_M))],
    )
    rec.log(
        f"{ep}/world/uav_path",
        rr.LineStrips2D([uxy], colors=[UAV_COLOR], radii=PATH_RADIUS),
        static=True,
    )
    rec.log(
        f"{ep}/world/target_path",
        rr.LineStrips2D([txy], colors=[TARGET_COLOR], radii=PATH_RADIUS),
        static=True,
    )
    rec.log(
        f"{ep}/relative/path",
        rr.LineStrips2D([rel], colors=[episode_color(i)], radii=PATH_RADIUS),
        static=True,
    )
    _send(rec, f"{ep}/distance/d", after, rr.Scalars.columns(scalars=ro.distances[:, i]))
    ends = [
        rr.TimeColumn("step", sequence=[1, steps]),
        rr.TimeColumn("sim_time", duration=[ro.dt, steps * ro.dt]),
    ]
    for name, level in (("D", rp.capture_radius_m), ("L", rp.penalty_radius_m)):
        _send(rec, f"{ep}/distance/{name}", ends, rr.Scalars.columns(scalars=[level, level]))
    nan = np.full(steps, np.nan)
    rewards = [ro.rewards[:, i]] + [
        ro.reward_terms[k][:, i] if k in ro.reward_terms else nan for k in REWARD_SERIES[1:]
    ]
    _send(rec, f"{ep}/reward", after, _multi(np.stack(rewards, axis=1)))
    _send(rec, f"{ep}/action", after, _multi(ro.actions[:, i].astype(np.float64)))
    if metrics is not None:
        info = {"seed": ro.seeds[i] if i < len(ro.seeds) else None, "steps": steps}
        text = episode_markdown(title or ep.strip("/"), metrics, info)
        rec.log(f"{ep}/summary", rr.TextDocument(text, media_type="text/markdown"), static=True)


def record_rollout(
    path: str | Path | None,
    rollout: Rollout,
    summary: dict[str, Any] | None = None,
    application_id: str = "mavtrack",
    max_episodes: int | None = None,
    *,
    reward_params: RewardParams | None = None,
    spawn: bool = False,
    connect: str | None = None,
) -> Path | None:
    """Write ``rollout`` (``(T, N, ...)`` arrays) to ``path`` and/or a live viewer.

    ``summary`` holds header fields (task, policy, seed, ...) shown above the table of
    episodes; the metrics themselves are computed from the rollout (docs/metrics.md).
    """
    rp = reward_params or RewardParams()
    n = rollout.rewards.shape[1]
    n = n if max_episodes is None else min(n, max_episodes)
    seeds = rollout.seeds or [None] * n
    titles = [f"ep {i} (seed {seeds[i]})" if seeds[i] is not None else f"ep {i}" for i in range(n)]
    roots = [episode_root(i) for i in range(n)]
    D, L = rp.capture_radius_m, rp.penalty_radius_m
    tabs = [
        episode_tab(
            roots[i],
            titles[i],
            tab=f"ep {i}",
            span=tracking_span(rollout.distances[:, i], D, L),
            world=world_bounds(rollout.uav[:, i], rollout.target[:, i]),
        )
        for i in range(n)
    ]
    bp = eval_blueprint(tabs, roots, L, tracking_span(rollout.distances[:, :n], D, L))
    rec, out = open_stream(application_id, bp, path, spawn=spawn, connect=connect)
    per_ep = batch_episode_metrics(
        rollout.distances[:, :n], rollout.rewards[:, :n], rp.capture_radius_m
    )
    for i, m in enumerate(per_ep):
        m["seed"] = seeds[i]
    meta = dict(summary or {})
    meta.update(
        kind="eval",
        episodes=[r.strip("/") for r in roots],
        capture_radius_m=rp.capture_radius_m,
        penalty_radius_m=rp.penalty_radius_m,
        dt=rollout.dt,
    )
    meta_doc = rr.TextDocument(json.dumps(json_safe(meta)), media_type="text/plain")
    rec.log("/meta", meta_doc, static=True)
    for i in range(n):
        log_episode(rec, roots[i], rollout, i, rp, per_ep[i], titles[i])
    header = {k: v for k, v in (summary or {}).items() if not isinstance(v, dict | list)}
    header = {
        k: header[k] for k in ("task", "policy", "seed", "band_mode") if k in header
    } or header
    text = eval_markdown(header, per_ep, summarize(per_ep))
    rec.log("/summary", rr.TextDocument(text, media_type="text/markdown"), static=True)
    rec.flush()
    rec.disconnect()  # closes the file, writing its footer
    return out


def record_eval(
    path: str | Path | None,
    result: EvalResult,
    *,
    reward_params: RewardParams | None = None,
    spawn: bool = False,
    connect: str | None = None,
) -> Path | None:
    """Record an :class:`~mavtrack.evaluate.EvalResult` made with ``keep_rollout=True``."""
    if result.rollout is None:
        raise ValueError("evaluate(..., keep_rollout=True) is needed to record")
    rp = reward_params or RewardParams()
    summary = {
        "task": result.task,
        "policy": result.policy,
        "seed": result.seed,
        "band_mode": rp.band_mode,
    }
    return record_rollout(
        path, result.rollout, summary, reward_params=rp, spawn=spawn, connect=connect
    )
