"""Tables 2, 4 and 5 metric definitions (docs/metrics.md) on hand-worked inputs and a real run."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from mavtrack.metrics import (
    converged_return,
    curve_summary,
    episode_metrics,
    episodes_to_flatten,
    episodes_to_reference,
    moving_average,
    summarize,
)

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_steady_fluctuation_uses_the_second_half_and_beats_the_capture_floor():
    # approach at 35 m/step from 240 m: first capture at 65 m, then steady 20-30 m
    d = np.concatenate([240 - 35 * np.arange(6), np.tile([20.0, 30.0], 47)])
    assert d.size == 100 and d[5] == pytest.approx(65.0)
    m = episode_metrics(d, np.zeros(100))
    assert m["capture_step"] == 6
    assert m["fluctuation"] == pytest.approx(65 - 20)  # old reading: floored by d at capture
    assert m["steady_fluctuation"] == pytest.approx(10.0)  # steps 51-100 only
    # a policy that has not settled by mid-episode shows it in the steady window too
    late = np.concatenate([np.full(60, 500.0), np.full(40, 50.0)])
    assert episode_metrics(late, np.zeros(100))["steady_fluctuation"] == pytest.approx(450.0)
    # defined for an episode that never captures; averaged over all episodes
    never = episode_metrics(np.full(10, 300.0), np.zeros(10))
    assert never["fluctuation"] is None and never["steady_fluctuation"] == 0.0
    assert summarize([m, never])["steady_fluctuation"] == pytest.approx(5.0)


def test_moving_average_is_trailing():
    np.testing.assert_allclose(moving_average([1, 2, 3, 4, 5], 2), [1.5, 2.5, 3.5, 4.5])
    assert moving_average([1, 2], 3).size == 0


def _ramp(n_rise: int, n_flat: int, low: float = -400.0, high: float = 800.0) -> np.ndarray:
    return np.concatenate([np.linspace(low, high, n_rise), np.full(n_flat, high)])


def test_episodes_to_reference_hand_worked():
    r = _ramp(101, 200)  # return of episode e (0-based): -400 + 12 e up to e = 100, then 800
    # the 20-episode MA ending at episode e > 100 mixes ramp and plateau; e = 107: 753.2,
    # e = 108: 760.4 >= 0.95 * 800 = 760, so 109 episodes have been trained
    assert episodes_to_reference(r, 800.0) == 109
    assert episodes_to_reference(r, 900.0) is None  # 855 is never reached
    # a negative reference: the threshold is below it (-105 for -100)
    assert episodes_to_reference(np.full(40, -104.0), -100.0) == 20
    assert episodes_to_reference(np.full(40, -106.0), -100.0) is None


def test_episodes_to_flatten_hand_worked():
    r = _ramp(101, 200)
    # plateau 800; MA span 800 - (-286) = 1086, band 0.05 * 1086 = 54.3: the MA stays within
    # it from episode e = 107 (753.2; e = 106 is 745.4), i.e. after 108 episodes
    assert episodes_to_flatten(r) == 108
    rising = np.linspace(0, 1000, 300)  # still rising at the end: "flat" only in the tail
    assert episodes_to_flatten(rising) > 270 and not curve_summary(rising)["flat_before_tail"]
    assert episodes_to_flatten(np.concatenate([np.zeros(299), [1e4]])) is None  # ends off it
    assert episodes_to_flatten(np.arange(30.0)) is None  # shorter than two windows
    assert episodes_to_flatten(np.full(50, 3.0)) == 20  # flat from the first window
    assert converged_return(r) == 800.0
    assert converged_return(np.arange(100.0)) == pytest.approx(np.arange(80, 100).mean())
    s = curve_summary(r, 800.0)
    assert s["flat_before_tail"] and s["episodes_to_reference"] == 109
    assert s["converged_return"] == 800.0 and s["episodes"] == 301


def test_convergence_tool_reads_a_real_run(tmp_path, capsys):
    from mavtrack.learn.train import TrainConfig, Trainer

    out = tmp_path / "run"
    cfg = TrainConfig(
        algo="td3",
        tasks=("task1",),
        episodes=3,
        max_steps=20,
        seed=0,
        out=str(out),
        num_seeds=2,
        agent=dict(learning_starts=10**6),
    )
    Trainer(cfg).run()
    with (out / "metrics.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6 and rows[0]["steady_fluctuation"] != ""
    tool = _tool("convergence")
    assert tool.main([str(out), "--window", "2", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert [c["member"] for c in res["curves"]] == [0, 1]
    ref = res["curves"][0]["reference"]
    from mavtrack.evaluate import evaluate
    from mavtrack.pursuit import PursuitPolicy

    # auto reference: pursuit on task1's evaluation seeds, at the run's 20-step episodes
    direct = evaluate(PursuitPolicy(), "task1", 20, steps=20).summary["mean_return"]
    assert ref == pytest.approx(direct)
    for c in res["curves"]:
        returns = [float(r["return"]) for r in rows if int(r["member"]) == c["member"]]
        assert c["converged_return"] == pytest.approx(np.mean(returns[-2:]))
        assert c["episodes_to_reference"] == episodes_to_reference(returns, ref, 2)
    assert res["tasks"]["task1"]["curves"] == 2
    assert tool.main([str(out), "--reference=-1e9", "--window", "2"]) == 0
    assert "task1" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        tool.main([str(tmp_path / "missing")])
