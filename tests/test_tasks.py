"""Built-in tasks, target motion models and TOML task files."""

import math
import textwrap

import numpy as np
import pytest

from sim.dynamics import TARGET_LIMITS, kinematics_step
from sim.targets import MOTION_MODELS, make_motion
from sim.tasks import (
    BUILTIN_TASKS,
    PAPER_TEST_TASKS,
    TRAIN_TASKS,
    TaskFileError,
    get_task,
    load_task_file,
    resolve_task,
)
from sim.world import TrackingWorld

GOOD = """
name = "my-weave"
seed = 7
[uav]
x = 0
y = -300
speed = 4
[target]
x = 1000.0
y = 800.0
heading_deg = 90
speed = 6
[motion]
model = "weave"
amplitude_rad = 0.5
period_s = 30
[target_limits]
accel_max = 1.0
"""


def _write(tmp_path, text, name="t.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_paper_tasks_exactly_as_section_4_2():
    t1, t2, t3 = (get_task(n) for n in PAPER_TEST_TASKS)
    assert (t1.target.x, t1.target.y, t1.uav.x, t1.uav.y) == (1000, 800, 0, -300)
    assert (t2.target.x, t2.target.y, t2.uav.x, t2.uav.y) == (1000, 1000, 500, 1300)
    assert (t3.uav.x, t3.uav.y) == (-800, 1300)
    assert (t1.motion.accel_mean, t1.motion.accel_sigma) == (0.06, 0.1)
    assert (t1.motion.turn_mean, t1.motion.turn_sigma) == (0.2, 3.0)
    assert (t2.motion.accel_sigma, t2.motion.turn_sigma) == (0.2, 5.0)
    for t in (t1, t2, t3):
        assert (t.target.speed, t.uav.speed) == (3.0, 4.0)
        assert t.target_limits == TARGET_LIMITS


def test_five_distinct_training_modes():
    motions = {get_task(n).motion for n in TRAIN_TASKS}
    assert len(motions) == 5
    for n in TRAIN_TASKS:
        t = get_task(n)
        assert (t.uav.x, t.uav.y, t.target.x, t.target.y) == (0, -100, 100, 100)


def test_at_least_five_richer_families_are_builtin():
    families = {t.motion.name for t in BUILTIN_TASKS.values()}
    assert {"constant_velocity", "constant_turn", "weave", "stop_and_go", "evasive"} <= families


def test_motion_models_are_vectorised_and_seeded():
    for name, cls in MOTION_MODELS.items():
        task = next(t for t in BUILTIN_TASKS.values() if t.motion.name == name)
        world = TrackingWorld([task] * 3)
        world.reset([np.random.default_rng(s) for s in (0, 0, 1)])
        for _ in range(50):
            world.step(np.zeros(3), np.zeros(3))
        np.testing.assert_array_equal(world.target[0], world.target[1])
        if cls.noise_dim:
            assert not np.array_equal(world.target[0], world.target[2]), name
        assert np.all(world.target[:, 3] <= task.target_limits.speed_max + 1e-9)


def test_paper_target_clips_accel_and_turn():
    m = make_motion("paper")
    big = np.array([[10.0, -10.0]])  # huge noise: controls beyond the clip
    state = np.array([[0.0, 0.0, 0.0, 5.0]])
    omega, n = m.controls(0.0, state, state, big, 1.0)
    out = kinematics_step(state, omega, n, TARGET_LIMITS)
    assert out[0, 3] == pytest.approx(5.25)  # accel clipped to 0.25
    assert out[0, 2] == pytest.approx(-3.0)  # turn rate clipped to -3


def test_evasive_target_turns_away_when_close():
    m = make_motion("evasive", trigger_radius_m=150.0, turn_gain=1.0)
    uav = np.array([[0.0, -50.0, 0.0, 10.0]])  # just south of the target
    tgt = np.array([[0.0, 0.0, math.pi / 2, 5.0]])  # heading east
    omega, accel = m.controls(0.0, tgt, uav, np.zeros((1, 1)), 1.0)
    assert omega[0] == pytest.approx(-math.pi / 2)  # turn to face north, away from the UAV
    assert accel[0] > 0


def test_toml_task_loads(tmp_path):
    task = load_task_file(_write(tmp_path, GOOD))
    assert task.name == "my-weave" and task.seed == 7
    assert task.target.heading == pytest.approx(math.pi / 2)
    assert task.motion.name == "weave" and task.motion.period_s == 30
    assert task.target_limits.accel_max == 1.0 and task.target_limits.speed_max == 15.0
    assert resolve_task(str(tmp_path / "t.toml")) == task


def test_builtin_task_round_trips_through_toml(tmp_path):
    from mavtrack.cli.tasks_cmd import _toml

    for name in ("task1", "weave", "evasive"):
        t = get_task(name)
        p = _write(tmp_path, _toml(t.to_toml_dict()), f"{name}.toml")
        back = load_task_file(p)
        assert back.motion == t.motion and back.uav == t.uav
        assert back.target.heading == pytest.approx(t.target.heading)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda s: s.replace('model = "weave"', 'model = "warp"'), r"\[motion\].*unknown motion"),
        (lambda s: s.replace("period_s = 30", 'period_s = "slow"'), "period_s.*number"),
        (lambda s: s.replace("period_s = 30", "periodd = 30"), "no parameter 'periodd'"),
        (lambda s: s.replace("y = -300\n", ""), r"\[uav\].*missing required field 'y'"),
        (lambda s: s.replace("speed = 4", "speed = -4"), "'speed' must be >= 0"),
        (lambda s: s.replace("[target]", "[targett]"), "unknown field 'targett'"),
        (lambda s: s.replace("accel_max = 1.0", "accel_max = -1.0"), r"\[target_limits\]"),
        (lambda s: s.replace("seed = 7", "seed = 1.5"), "'seed'"),
        (lambda s: s + "\nthis is not toml", "not valid TOML"),
        (lambda s: s.replace("x = 1000.0", "x = nan"), "'x' must be finite"),
    ],
)
def test_bad_toml_names_file_and_field(tmp_path, edit, message):
    p = _write(tmp_path, edit(textwrap.dedent(GOOD)))
    with pytest.raises(TaskFileError, match=message) as exc:
        load_task_file(p)
    assert str(p) in str(exc.value)


def test_missing_file_and_unknown_name():
    with pytest.raises(TaskFileError, match="cannot read"):
        load_task_file("no/such/task.toml")
    with pytest.raises(ValueError, match="unknown task"):
        resolve_task("task9")
