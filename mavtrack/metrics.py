"""Tracking metrics of one episode and their aggregate over episodes.

Definitions (also in ``docs/metrics.md``), for an episode with distances d_1..d_T (metres,
after each step) and rewards r_1..r_T:

- ``return``: sum_t r_t (the paper's "reward" in Table 2 is this, averaged).
- ``min_distance``: min_t d_t (Table 3).
- ``capture_step``: the first t (1-based) with d_t < D, D = 100 m; None if never.
- ``mean_distance``: mean of d_t for t >= capture_step.
- ``fluctuation``: max - min of d_t for t >= capture_step (the first reading of Table 4;
  it has a floor: d shrinks by at most 35 m per step, so d at capture is above 65 m).
- ``steady_fluctuation``: max - min of d_t over the steady-state window, the second half
  of the episode (t > T/2; steps 201-400 of a 400-step episode). Table 4 says "at
  convergence" and "when the UAV is close to the target"; this is the reading we compare.
- ``within_fraction``: fraction of steps t >= capture_step with d_t < D.

The after-capture metrics are None for an episode that never captures. Aggregates average
each metric over the episodes where it is defined and report ``capture_rate``.

Training-curve metrics (Tables 2 and 5, ``docs/metrics.md``), on one run's per-episode
training returns: :func:`moving_average`, :func:`converged_return`,
:func:`episodes_to_reference` and :func:`episodes_to_flatten`.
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
    "steady_fluctuation",
)
STEADY_FROM: float = 0.5
"""The steady-state window of ``steady_fluctuation`` is the steps t > STEADY_FROM * T."""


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
    steady = d[int(STEADY_FROM * d.size) :]
    out: dict[str, Any] = {
        "return": float(r.sum()),
        "min_distance": float(d.min()),
        "steady_fluctuation": float(steady.max() - steady.min()),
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
    ``mean_distance``, ``fluctuation``, ``steady_fluctuation``, ``within_fraction``,
    ``capture_step``, ``capture_rate``. A mean over no defined values is None;
    ``std_return`` is the sample std (ddof = 1), None for one episode.
    """
    if not episodes:
        raise ValueError("no episodes to summarize")
    rets = [e["return"] for e in episodes]
    out: dict[str, Any] = {
        "episodes": len(episodes),
        "mean_return": float(np.mean(rets)),
        # the sample std (ddof = 1) over episodes; undefined (None) for a single episode
        "std_return": float(np.std(rets, ddof=1)) if len(rets) > 1 else None,
    }
    for key in (
        "min_distance",
        "mean_distance",
        "fluctuation",
        "steady_fluctuation",
        "within_fraction",
        "capture_step",
    ):
        out[key] = _mean([e[key] for e in episodes if e.get(key) is not None])
    out["capture_rate"] = float(np.mean([e["capture_step"] is not None for e in episodes]))
    return out


# --- training curves (Tables 2 and 5) --------------------------------------------------

CURVE_WINDOW: int = 20
"""Episodes in the trailing moving average of a training curve."""
REFERENCE_FRACTION: float = 0.95
"""Table 5 (ours): the moving average must reach this fraction of the reference return."""
FLAT_BAND: float = 0.05
"""Table 5 (paper's reading): the band around the plateau, as a fraction of the curve's span."""
TAIL_FRACTION: float = 0.1
"""The plateau is the mean return over the last 10 % of episodes (at least one window)."""


def moving_average(returns: Sequence[float] | np.ndarray, window: int = CURVE_WINDOW) -> np.ndarray:
    """Trailing mean: element e is the mean of returns[e - window + 1 .. e], e >= window - 1.

    The result has ``len(returns) - window + 1`` elements (empty if the run is shorter).
    """
    x = np.asarray(returns, dtype=np.float64)
    if window < 1:
        raise ValueError("window must be >= 1")
    if x.size < window:
        return np.empty(0)
    c = np.concatenate([[0.0], np.cumsum(x)])
    return (c[window:] - c[:-window]) / window


def _tail(n: int, window: int) -> int:
    return min(n, max(window, math.ceil(TAIL_FRACTION * n)))


def converged_tail(n: int, window: int = CURVE_WINDOW) -> int:
    """How many trailing episodes :func:`converged_return` averages for a run of ``n``:
    max(``window``, 10 % of ``n``), all of a shorter run."""
    return _tail(n, window)


def converged_return(
    returns: Sequence[float] | np.ndarray, window: int = CURVE_WINDOW
) -> float | None:
    """Table 2, training reading: the mean return of the last max(``window``, 10 %)
    episodes (:func:`converged_tail`; all of a shorter run: the last 20 of a 30-episode
    run). None for an empty run."""
    x = np.asarray(returns, dtype=np.float64)
    if x.size == 0:
        return None
    return float(x[-_tail(x.size, window) :].mean())


def episodes_to_reference(
    returns: Sequence[float] | np.ndarray,
    reference: float,
    window: int = CURVE_WINDOW,
    fraction: float = REFERENCE_FRACTION,
) -> int | None:
    """Table 5, our definition: episodes trained when the ``window``-episode moving average
    of the training return first reaches ``fraction`` of ``reference`` (the classical
    baseline's mean return on the task); None if it never does.

    The threshold is ``reference - (1 - fraction) * |reference|``, so it sits below the
    reference for a negative reference too.
    """
    ma = moving_average(returns, window)
    threshold = reference - (1.0 - fraction) * abs(reference)
    hit = np.flatnonzero(ma >= threshold)
    return int(hit[0]) + window if hit.size else None


def episodes_to_flatten(
    returns: Sequence[float] | np.ndarray,
    window: int = CURVE_WINDOW,
    band: float = FLAT_BAND,
) -> int | None:
    """Table 5, the paper's reading ("reach the end ... and maintain convergence"): episodes
    trained from which the moving average stays for good within ``band`` of the curve's
    span (max - min of the moving average) around the plateau (:func:`converged_return`).

    None for a run shorter than two windows (the definition needs a plateau window and a
    window before it; ``mavtrack experiment report`` prints such a run as "run shorter than
    the window", not as "not reached"), and None if the moving average is still outside the
    band at the end. A value inside the last 10 % of the run means the curve had not
    flattened before the end.
    """
    x = np.asarray(returns, dtype=np.float64)
    if x.size < 2 * window:
        return None
    ma = moving_average(x, window)
    plateau = converged_return(x, window)
    tol = band * float(ma.max() - ma.min())
    outside = np.flatnonzero(np.abs(ma - plateau) > tol)
    if outside.size == 0:
        return window
    if outside[-1] == ma.size - 1:
        return None
    return int(outside[-1]) + 1 + window


def curve_summary(
    returns: Sequence[float] | np.ndarray,
    reference: float | None = None,
    window: int = CURVE_WINDOW,
) -> dict[str, Any]:
    """Tables 2 and 5 from one training curve: ``episodes``, ``converged_return``,
    ``episodes_to_reference`` (None without a reference), ``episodes_to_flatten`` and
    ``flat_before_tail`` (whether it flattened before the last 10 % of the run)."""
    x = np.asarray(returns, dtype=np.float64)
    flat = episodes_to_flatten(x, window)
    return {
        "episodes": int(x.size),
        "converged_return": converged_return(x, window),
        "reference": reference,
        "episodes_to_reference": None
        if reference is None
        else episodes_to_reference(x, reference, window),
        "episodes_to_flatten": flat,
        "flat_before_tail": flat is not None and flat <= x.size - _tail(x.size, window),
    }


def json_safe(value: Any) -> Any:
    """Replace non-finite floats by None, recursively, so ``json.dumps`` emits valid JSON."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
