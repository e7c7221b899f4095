"""Where an episode's points go: the gap to the best possible return, split by Eq. 9's terms.

Every step can earn at most r (= ``r_capture``, +3): inside D, at zero distance, with
no change of psi. So an episode of T steps loses ``r T - return`` points, and that loss
splits exactly into four non-negative parts:

- ``approach``: r - r_e summed over the steps before the first capture (d < D): time
  spent getting there (r + 1 per step beyond L, r per step between D and L);
- ``outside_d``: r - r_e summed over the steps after the first capture: time spent
  outside D again;
- ``psi``: -sum r_psi, the |psi_t - psi_{t-1}| term of Eq. 7 over the whole episode;
- ``distance``: -sum r_d, the distance term of Eq. 6 over the whole episode.

Beside them, ``psi_target`` (not a part of the sum): the share of ``psi`` that the
target's own step would cause with the UAV held where it was, epsilon sum_t
|bearing(uav_t, target_{t+1}) - bearing(uav_t, target_t)|. A policy that does not know
the target's next step cannot steer it away; it can only make it smaller by standing
farther off (the swing of the line of sight goes as 1 / d). ``psi - psi_target`` is
roughly what the UAV's own turning and moving add.

The terms are recomputed from the rollout's states with :func:`sim.tracking.reward_terms`,
the code the env uses, and checked against the rollout's rewards.
"""

from __future__ import annotations

import numpy as np

from mavtrack.evaluate import Rollout
from sim.dynamics import wrap_angle
from sim.tracking import RewardParams, bearing, distance, los_angle, reward_terms

SPLIT_KEYS: tuple[str, ...] = ("approach", "outside_d", "psi", "distance")


def loss_split(ro: Rollout, params: RewardParams | None = None) -> dict[str, np.ndarray]:
    """Per-episode arrays ``(N,)``: the four parts of ``r T - return`` (module docstring),
    plus ``psi_target`` (module docstring), ``return``, ``max_return`` (r T) and
    ``capture_step`` (1-based, T + 1 if never)."""
    rp = params or RewardParams()
    d = distance(ro.uav[1:], ro.target[1:])  # (T, N), after each step
    psi = los_angle(ro.uav, ro.target)  # (T + 1, N); psi[0] is the reset's
    r_d, r_psi, r_e = reward_terms(d, psi[1:], psi[:-1], rp)
    total = r_d + r_psi + r_e
    if not np.allclose(total, ro.rewards, atol=1e-9):
        raise ValueError("the rollout's rewards differ from Eq. 9 recomputed from its states")
    steps = d.shape[0]
    inside = d < rp.capture_radius_m
    first = np.where(inside.any(axis=0), inside.argmax(axis=0), steps)  # 0-based
    before = np.arange(steps)[:, None] < first[None, :]
    short = rp.r_capture - r_e
    swing = wrap_angle(bearing(ro.uav[:-1], ro.target[1:]) - bearing(ro.uav[:-1], ro.target[:-1]))
    return {
        "approach": np.where(before, short, 0.0).sum(axis=0),
        "outside_d": np.where(before, 0.0, short).sum(axis=0),
        "psi": -r_psi.sum(axis=0),
        "distance": -r_d.sum(axis=0),
        "psi_target": rp.epsilon * np.abs(swing).sum(axis=0),
        "return": total.sum(axis=0),
        "max_return": np.full(d.shape[1], rp.r_capture * steps),
        "capture_step": first + 1,
    }
