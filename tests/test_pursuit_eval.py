"""The pursuit baseline, the metrics, `mavtrack eval` and its Rerun recording."""

import json
import subprocess
import sys

import numpy as np
import pytest
import rerun as rr

from mavtrack.cli import main
from mavtrack.evaluate import evaluate
from mavtrack.metrics import episode_metrics, summarize
from mavtrack.policy import load_policy
from mavtrack.pursuit import PursuitPolicy


def test_metrics_by_hand():
    d = [500.0, 150.0, 90.0, 120.0, 40.0, 60.0]
    r = [-1.0, 0.0, 3.0, 0.0, 3.0, 3.0]
    m = episode_metrics(d, r)
    assert m["return"] == 8.0
    assert m["min_distance"] == 40.0
    assert m["capture_step"] == 3  # first d < 100, 1-based
    assert m["mean_distance"] == pytest.approx(np.mean([90, 120, 40, 60]))
    assert m["fluctuation"] == pytest.approx(120 - 40)
    assert m["within_fraction"] == pytest.approx(3 / 4)
    never = episode_metrics([200.0, 300.0], [0.0, 0.0])
    assert never["capture_step"] is None and never["fluctuation"] is None
    s = summarize([m, never])
    assert s["capture_rate"] == 0.5 and s["fluctuation"] == pytest.approx(80.0)


def test_pursuit_captures_and_stays_within_d_on_task1():
    res = evaluate(PursuitPolicy(), "task1", episodes=10, seed=0)
    s = res.summary
    assert s["capture_rate"] == 1.0
    assert s["within_fraction"] > 0.98
    assert s["capture_step"] < 100
    hold = evaluate(load_policy("hold"), "task1", episodes=10, seed=0).summary
    assert s["mean_return"] > hold["mean_return"] + 1000


def test_pursuit_beats_random_on_every_builtin_family():
    for task in ("task2", "task3", "cv", "circle", "weave", "stop-and-go", "evasive"):
        p = evaluate(PursuitPolicy(), task, episodes=4, seed=0).summary["mean_return"]
        r = evaluate(load_policy("random", 0), task, episodes=4, seed=0).summary["mean_return"]
        assert p > r + 500, task


def test_eval_json_prints_the_metrics(capsys):
    rc = main(
        [
            "eval",
            "--policy",
            "pursuit",
            "--task",
            "task1",
            "--episodes",
            "3",
            "--seed",
            "1000000000",
            "--json",
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    for key in (
        "mean_return",
        "min_distance",
        "mean_distance",
        "fluctuation",
        "within_fraction",
        "capture_step",
    ):
        assert isinstance(out[key], float), key
    direct = evaluate(PursuitPolicy(), "task1", 3, 10**9).summary
    assert out["mean_return"] == pytest.approx(direct["mean_return"])


def test_eval_bad_input_is_a_clear_error(capsys, tmp_path):
    assert main(["eval", "--task", "nope"]) == 2
    assert "unknown task 'nope'" in capsys.readouterr().err
    assert main(["eval", "--policy", "no-such-policy"]) == 2
    assert "unknown policy" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[uav]\nx = 0\n")
    assert main(["eval", "--task", str(bad)]) == 2
    assert str(bad) in capsys.readouterr().err


def test_eval_records_a_real_rrd(tmp_path):
    from rerun.chunk import RrdReader

    rr.set_strict_mode(True)
    path = tmp_path / "eval.rrd"
    assert (
        main(
            [
                "eval",
                "--task",
                "task2",
                "--episodes",
                "2",
                "--seed",
                "1000000000",
                "--json",
                "--record",
                str(path),
            ]
        )
        == 0
    )
    store = RrdReader(str(path)).stream().collect()
    rows: dict[str, int] = {}
    for chunk in store.stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows["/ep0/world/uav"] >= 401 and rows["/ep1/world/target"] >= 401
    assert rows["/ep1/distance/d"] == 400 + 1  # + its static series style
    assert "/summary" in rows
    rerun_cli = [sys.executable, "-m", "rerun", "rrd", "verify", str(path)]
    done = subprocess.run(rerun_cli, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


SLOW_UAV_TASK = """
name = "slow-uav"
seed = 1000000000
[uav]
x = 500.0
y = 1300.0
speed = 5.0
[target]
x = 1000.0
y = 1000.0
heading_deg = 0
speed = 4.0
[motion]
model = "constant_velocity"
[uav_limits]
speed_max = 10.0
accel_max = 1.0
turn_rate_max = 0.5
"""


def test_pursuit_takes_the_tasks_uav_limits(tmp_path, capsys):
    """A task file with its own [uav_limits]: ``load_policy("pursuit", task=...)`` (and so
    ``mavtrack eval`` and ``fly --sim``) reads the Eq. 4 speed and scales its Eq. 5 action
    with the task's limits. The paper's limits (speed 20, turn 3) there misread the speed
    by 2x and command a sixth of the turn they mean: the UAV never captures (d < 100 m)
    in 200 steps, where with the task's it does by step ~50."""
    from mavtrack.policy import policy_scales
    from sim.tasks import resolve_task
    from sim.tracking import ObservationScales

    path = tmp_path / "slow.toml"
    path.write_text(SLOW_UAV_TASK)
    task = resolve_task(str(path))
    pol = load_policy("pursuit", task=task)
    assert pol.limits == task.uav_limits != PursuitPolicy().limits
    assert policy_scales(pol) == ObservationScales(limits=task.uav_limits)
    assert load_policy("pursuit").limits == PursuitPolicy().limits  # no task: the paper's

    assert main(["eval", "--task", str(path), "--policy", "pursuit", "--episodes", "3",
                 "--steps", "200", "--json"]) == 0  # fmt: skip
    cli = json.loads(capsys.readouterr().out)
    own = evaluate(PursuitPolicy.for_task(task), task, episodes=3, steps=200).summary
    paper = evaluate(PursuitPolicy(), task, episodes=3, steps=200).summary
    assert cli["mean_return"] == own["mean_return"]
    assert own["capture_rate"] == 1.0 and own["capture_step"] < 100
    assert paper["capture_rate"] == 0.0 and own["mean_return"] > paper["mean_return"] + 200
