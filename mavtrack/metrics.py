"""Tracking metrics of one episode and their aggregate over episodes.

Definitions (also in ``docs/metrics.md``), for an episode with distances d_1..d_T (metres,
after each step) and rewards r_1..r_T:

- ``return``: sum_t r_t (the paper's "reward" in Table 2 is this, averaged).
- ``min_distance``: min_t d_t (Table 3).
- ``capture_step``: the first t (1-based) with d_t < D, D = 100 m; None if never.
- ``mean_distance``: mean of d_t for t >= capture_step.
- ``fluctuation``: max - min of d_t for t >= capture_step: the range the tracking distance
  moves in once tracking is reached (our reading of Table 4's "fluctuation range").
- ``within_fraction``: fraction of steps t >= capture_step with d_t < D.

The after-capture metrics are None for an episode that never captures. Aggregates average
each metric over the episodes where it is defined and report ``capture_rate``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

METRIC_KEYS: tuple[str, ...] = (
    "return",
    "min_distance",
    "mean_distance",
    "fluctuation",
    "within_fraction",
    "capture_step",
)


def episode_metrics(
    distances: Sequence[float] | np.ndarray,
    rewards: Sequence[float] | np.ndarray,
    capture_radius_m: float = 100.0,
) -> dict[str, Any]:
    """The metrics of one episode (see the module docstring)."""
    d = np.asarray(distances, dtype=np.float64)
    r = np.asarray(rewards, dtype=np.float64)
    if d.ndim != 1 or d.shape != r.shape or d.size == 0:
        raise ValueError("distances and rewards must be equal-length non-empty 1-D sequences")
    inside = np.flatnonzero(d < capture_radius_m)
    out: dict[str, Any] = {
        "return": float(r.sum()),
        "min_distance": float(d.min()),
        "steps": int(d.size),
    }
    if inside.size:
        k = int(inside[0])
        after = d[k:]
        out.update(
            capture_step=k + 1,
            mean_distance=float(after.mean()),
            fluctuation=float(after.max() - after.min()),
            within_fraction=float(np.mean(after < capture_radius_m)),
        )
    else:
        out.update(capture_step=None, mean_distance=None, fluctuation=None, within_fraction=None)
    return out


def batch_episode_metrics(
    distances: np.ndarray, rewards: np.ndarray, capture_radius_m: float = 100.0
) -> list[dict[str, Any]]:
    """:func:`episode_metrics` for each column of ``(T, N)`` arrays."""
    return [
        episode_metrics(distances[:, i], rewards[:, i], capture_radius_m)
        for i in range(distances.shape[1])
    ]


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def summarize(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Aggregate episode metrics: ``mean_<key>`` / ``<key>`` means plus spread and counts.

    Keys: ``episodes``, ``mean_return``, ``std_return``, ``min_distance``,
    ``mean_distance``, ``fluctuation``, ``within_fraction``, ``capture_step``,
    ``capture_rate``. A mean over no defined values is None.
    """
    if not episodes:
        raise ValueError("no episodes to summarize")
    rets = [e["return"] for e in episodes]
    out: dict[str, Any] = {
        "episodes": len(episodes),
        "mean_return": float(np.mean(rets)),
        "std_return": float(np.std(rets)),
    }
    for key in ("min_distance", "mean_distance", "fluctuation", "within_fraction", "capture_step"):
        out[key] = _mean([e[key] for e in episodes if e[key] is not None])
    out["capture_rate"] = float(np.mean([e["capture_step"] is not None for e in episodes]))
    return out


def json_safe(value: Any) -> Any:
    """Replace non-finite floats by None, recursively, so ``json.dumps`` emits valid JSON."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
