"""The hindsight ceiling (mavtrack/hindsight.py) and the loss split (mavtrack/reward_split.py)."""

import numpy as np

from mavtrack.evaluate import rollout
from mavtrack.hindsight import PlannerConfig, plan, replay
from mavtrack.pursuit import PursuitPolicy
from mavtrack.reward_split import SPLIT_KEYS, loss_split
from sim.tasks import resolve_task

SEEDS = [1_000_000_000, 1_000_000_001]
SMALL = PlannerConfig(gain_samples=16, candidates=4, stride=50, iterations=1)


def test_loss_split_adds_up_to_the_gap_from_the_best_return():
    ro = rollout(PursuitPolicy(), resolve_task("task1"), SEEDS)
    s = loss_split(ro)
    total = sum(s[k] for k in SPLIT_KEYS)
    np.testing.assert_allclose(total, 3.0 * 400 - ro.rewards.sum(axis=0), atol=1e-9)
    assert all((s[k] >= 0).all() for k in SPLIT_KEYS)
    assert (s["approach"] > 200).all()  # task1 starts 1.5 km away
    assert (s["capture_step"] < 100).all()
    # Pursuit's |dpsi| term is almost all the target's own step (measured: 32.0 of 33.6).
    assert (s["psi_target"] > 0.85 * s["psi"]).all() and (s["psi_target"] < s["psi"]).all()


def test_ceiling_beats_pursuit_stays_below_the_bound_and_replays_exactly():
    res = plan("task1", SEEDS, SMALL, steps=150)
    assert (res.ceiling >= res.pursuit).all()
    assert (res.ceiling > res.pursuit + 5).all()  # psi held: pursuit pays ~0.1 per step
    assert res.bound is not None and (res.ceiling <= res.bound + 1e-9).all()
    again = replay("task1", SEEDS, res.actions).rewards.sum(axis=0)
    np.testing.assert_allclose(again, res.ceiling, atol=1e-6)


def test_evasive_is_planned_in_closed_loop():
    res = plan("evasive", SEEDS, SMALL, steps=200)
    assert res.bound is None  # the target reacts: no open-loop bound
    assert (res.ceiling >= res.pursuit).all()
    ro = replay("evasive", SEEDS, res.actions)
    s = loss_split(ro)
    p = loss_split(rollout(PursuitPolicy(), resolve_task("evasive"), SEEDS, steps=200))
    assert (s["outside_d"] <= p["outside_d"]).all()
