"""Built-in tasks, target motion models and TOML task files."""

import dataclasses
import math
import textwrap

import numpy as np
import pytest

from mavtrack.learn.train import episode_seeds
from sim.dynamics import TARGET_LIMITS, kinematics_step
from sim.motion_stats import (
    SAME_MOTION_TOL,
    closed_form_persistence,
    motion_distance,
    motion_signature,
    paper_turn_persistence,
    same_motion,
)
from sim.seeds import (
    EVAL_SEED_START,
    TEST_SEED_END,
    TEST_SEED_START,
    TRAIN_SEED_END,
    VALIDATION_SEED_END,
    SeedRangeError,
    block_of,
    check_eval_seeds,
    check_validation_seeds,
    is_eval_seed,
    sealed_seeds,
)
from sim.targets import MOTION_MODELS, PaperRandom, make_motion
from sim.tasks import (
    BUILTIN_TASKS,
    PAPER_TEST_TASKS,
    TEST_TASKS,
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


# --- the protocol: training modes, test motions, seed ranges (issue 8 §1) ------------------


def test_training_modes_follow_the_section_4_2_law():
    """Each mode: §4.2 starts and speeds, n ~ N(0.06, 0.1), zero-mean turn rate, the paper's
    target limits (clip ±0.25, ±3); only the turn sigma differs."""
    assert len(TRAIN_TASKS) == 5
    for name in TRAIN_TASKS:
        t = get_task(name)
        assert (t.uav.x, t.uav.y, t.target.x, t.target.y) == (0, -100, 100, 100)
        assert (t.uav.speed, t.target.speed) == (4.0, 3.0)
        assert isinstance(t.motion, PaperRandom) and not t.motion.sigma_is_variance
        assert (t.motion.accel_mean, t.motion.accel_sigma, t.motion.turn_mean) == (0.06, 0.1, 0)
        assert t.target_limits == TARGET_LIMITS and t.start_jitter_m == 0
        assert 1.0 <= t.motion.turn_sigma <= 10.0  # spread around §4.2's 3 rad/s


def test_heading_persistence_closed_form_matches_simulation():
    # the reading of the old modes: |c| = 0.217 for N(0, 3) clipped at ±3
    assert paper_turn_persistence(0.0, 3.0) == pytest.approx(-0.2165, abs=2e-4)
    assert paper_turn_persistence(0.2, 0.0) == pytest.approx(np.exp(0.2j))
    assert abs(paper_turn_persistence(0.2, 3.0)) == pytest.approx(0.2188, abs=2e-4)
    for name in (*TRAIN_TASKS, *PAPER_TEST_TASKS):
        task = get_task(name)
        sim_c = motion_signature(task).persistence
        assert abs(sim_c - closed_form_persistence(task)) < 0.01, name
        # i.i.d. turn rates: heading autocorrelation at lag k is c^k
        assert abs(motion_signature(task).heading_corr[1] - sim_c**2) < 0.01, name


def test_training_modes_differ_in_heading_persistence():
    c = [closed_form_persistence(get_task(n)) for n in TRAIN_TASKS]
    for i in range(5):
        for j in range(i + 1, 5):
            assert abs(c[i] - c[j]) >= SAME_MOTION_TOL, (TRAIN_TASKS[i], TRAIN_TASKS[j])
            assert not same_motion(get_task(TRAIN_TASKS[i]), get_task(TRAIN_TASKS[j]))


def test_no_training_mode_has_the_motion_of_a_test_task():
    assert set(TEST_TASKS) == {"task1", "task2", "task3", "cv", "circle", "weave"} | {
        "stop-and-go",
        "evasive",
    }
    for train in TRAIN_TASKS:
        for test in TEST_TASKS:
            d = motion_distance(get_task(train), get_task(test))
            assert d >= SAME_MOTION_TOL, (train, test, d)
    # held-out families are never in training, whatever the parameters
    assert {get_task(n).motion.name for n in TRAIN_TASKS} == {"paper"}


def _train_start(motion):
    return dataclasses.replace(get_task("train-1"), name="probe", motion=motion)


@pytest.mark.parametrize(
    ("motion", "test"),
    [
        (PaperRandom(0.06, 0.1, 0.2, 3.0), "task1"),  # the old train-2: task1's parameters
        (PaperRandom(0.06, 0.1, 0.0, 3.0), "task1"),  # §4.2 literally: the bias is drowned
        (PaperRandom(0.06, 0.2, 0.0, 5.0), "task2"),  # the old train-4
        (make_motion("constant_velocity"), "cv"),
    ],
)
def test_same_motion_catches_a_test_motion_from_another_start(motion, test):
    """The rule can fail: these would put a test task's motion into training."""
    probe = _train_start(motion)
    if test == "cv":  # same course and speed as the held-out cv target, another start
        probe = dataclasses.replace(
            probe, target=get_task("cv").target, target_limits=get_task("cv").target_limits
        )
    assert same_motion(probe, get_task(test))


def test_seed_ranges_are_disjoint():
    assert TRAIN_SEED_END <= EVAL_SEED_START
    for name, task in BUILTIN_TASKS.items():
        assert is_eval_seed(task.seed), name
    # for run seed 0 the env seeds are those runs drew before the split: n * episode + j
    assert episode_seeds(0, 7, 5) == [35, 36, 37, 38, 39]
    rng = np.random.default_rng(0)
    for seed, episode in [(0, 0), (10**6, 10**6), (2**40, 3), *rng.integers(0, 2**31, (50, 2))]:
        for s in episode_seeds(int(seed), int(episode), 5):
            assert 0 <= s < TRAIN_SEED_END and not is_eval_seed(s)
    with pytest.raises(SeedRangeError, match="training range"):
        check_eval_seeds(0, 20)
    with pytest.raises(SeedRangeError):
        check_eval_seeds(EVAL_SEED_START - 1, 20)
    check_eval_seeds(EVAL_SEED_START, 20)


def test_three_seed_blocks_are_disjoint_and_the_test_block_is_sealed():
    assert TRAIN_SEED_END <= EVAL_SEED_START < VALIDATION_SEED_END < TEST_SEED_START
    assert TEST_SEED_START - VALIDATION_SEED_END >= 10**9  # far apart, not just disjoint
    assert [block_of(s) for s in (0, 10**9, 2 * 10**9, TEST_SEED_START)] == [
        "training", "validation", "none", "test"
    ]  # fmt: skip
    check_validation_seeds(EVAL_SEED_START, 20)
    with pytest.raises(SeedRangeError, match="sealed test block"):
        check_validation_seeds(TEST_SEED_START - 5, 20)
    with pytest.raises(SeedRangeError, match="numpy"):
        check_validation_seeds(TEST_SEED_END - 1, 2)
    seeds = sealed_seeds(20)
    assert seeds[0] == TEST_SEED_START and all(block_of(s) == "test" for s in seeds)
    np.random.seed(TEST_SEED_END - 1)  # every test-block seed is one numpy accepts
    with pytest.raises(ValueError):
        sealed_seeds(2, offset=TEST_SEED_END - TEST_SEED_START - 1)


def test_eval_reaches_the_test_block_only_with_the_flag_and_says_so(capsys):
    import json

    from mavtrack.cli import main

    base = ["eval", "--task", "task1", "--episodes", "2", "--steps", "5", "--json"]
    assert main([*base, "--seed", str(TEST_SEED_START)]) == 2
    assert "--test-block" in capsys.readouterr().err
    assert main([*base, "--test-block"]) == 0
    out = capsys.readouterr()
    assert "sealed test block" in out.err
    got = json.loads(out.out)
    assert got["seed"] == TEST_SEED_START and got["test_block"] is True
    assert main([*base, "--test-block", "--seed", str(EVAL_SEED_START)]) == 2
    assert "not all in the test block" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["cv", "circle", "weave"])
def test_noise_free_families_give_a_different_episode_per_seed(name):
    """20 seeds are 20 episodes: the UAV's start and heading, and the target's phase."""
    task = get_task(name)
    assert task.motion.noise_dim == 0 and task.varies_start
    seeds = [EVAL_SEED_START + i for i in range(20)]
    world = TrackingWorld([task] * 20, max_steps=60)
    world.reset([np.random.default_rng(s) for s in seeds])
    starts = np.concatenate([world.uav, world.target, world.clock0[:, None]], axis=1)
    assert len({tuple(np.round(r, 6)) for r in starts}) == 20
    assert len(set(world.clock0.tolist())) > 5  # the phases spread, not one or two
    for _ in range(60):
        world.step_normalised(np.zeros((20, 2)))
    after = np.concatenate([world.uav, world.target], axis=1)
    assert len({tuple(np.round(r, 3)) for r in after}) == 20
    # a seed's episode is reproducible, and the single env sees the same start
    again = TrackingWorld([task], max_steps=60)
    again.reset([np.random.default_rng(seeds[3])])
    np.testing.assert_array_equal(again.uav[0], starts[3, :4])


def test_a_phase_roll_on_follows_the_motion_and_its_clock():
    """The target k steps into a weave is where the motion from the nominal start is after
    k steps, and the clock goes on from k (the sinusoid continues, it does not restart)."""
    task = get_task("weave")
    nominal = dataclasses.replace(task, uav_start_jitter_m=0.0, uav_heading_jitter_deg=0.0,
                                  target_phase_steps=0)  # fmt: skip
    long = TrackingWorld([nominal], max_steps=80)
    long.reset([np.random.default_rng(0)])
    track = [long.target[0].copy()]
    for _ in range(50):
        long.step_normalised(np.zeros((1, 2)))
        track.append(long.target[0].copy())
    k = 17
    rolled = task.roll_target(nominal.target.state(), nominal.uav.state(), k)
    np.testing.assert_allclose(rolled, track[k], atol=1e-9)
    w = TrackingWorld([nominal], max_steps=80)
    w.reset([np.random.default_rng(0)])
    w.target[0], w.clock0[0] = rolled, k
    for _ in range(10):
        w.step_normalised(np.zeros((1, 2)))
    np.testing.assert_allclose(w.target[0], track[k + 10], atol=1e-9)
    with pytest.raises(ValueError, match="noise-free"):
        dataclasses.replace(get_task("task1"), target_phase_steps=5)


def test_training_draws_only_training_seeds_and_eval_only_eval_seeds(tmp_path, monkeypatch):
    from mavtrack.evaluate import evaluate
    from mavtrack.learn.train import TrainConfig, Trainer
    from mavtrack.policy import load_policy
    from mavtrack.vector_env import TrackingVectorEnv

    drawn: list[int] = []
    real_reset = TrackingVectorEnv.reset

    def spy(self, *, seed=None, options=None):
        drawn.extend([seed] if isinstance(seed, int) else list(seed or []))
        return real_reset(self, seed=seed, options=options)

    monkeypatch.setattr(TrackingVectorEnv, "reset", spy)
    cfg = TrainConfig(
        algo="meta-td3",
        episodes=2,
        max_steps=5,
        seed=123_456,
        out=str(tmp_path / "run"),
        agent=dict(learning_starts=10**6),
    )
    Trainer(cfg).run()
    assert len(drawn) == 10 and all(0 <= s < TRAIN_SEED_END for s in drawn)
    drawn.clear()
    res = evaluate(load_policy("pursuit"), "task1", episodes=3, steps=5)
    assert drawn == [EVAL_SEED_START + i for i in range(3)] and res.seed == EVAL_SEED_START


def test_eval_refuses_training_seeds_unless_asked(capsys, tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    from mavtrack.cli import main

    base = ["eval", "--task", "task1", "--episodes", "2", "--steps", "5", "--json"]
    assert main([*base, "--seed", "0"]) == 2
    assert "training range" in capsys.readouterr().err
    seven = _write(tmp_path, GOOD)  # a task file whose own seed (7) is a training seed
    assert main(["eval", "--task", str(seven), "--episodes", "1", "--steps", "5"]) == 2
    assert "my-weave's seed 7" in capsys.readouterr().err
    assert main([*base, "--seed", "0", "--allow-training-seeds"]) == 0
    out = capsys.readouterr()
    assert "warning" in out.err and json.loads(out.out)["seed"] == 0
    assert main(base) == 0
    assert json.loads(capsys.readouterr().out)["seed"] == EVAL_SEED_START
    tool = Path(__file__).resolve().parents[1] / "tools" / "paper_tables.py"
    run = subprocess.run(
        [sys.executable, str(tool), "--seed", "5", "--episodes", "1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2 and "training range" in run.stderr


def test_toml_task_default_seed_is_an_eval_seed(tmp_path):
    task = load_task_file(_write(tmp_path, GOOD.replace("seed = 7\n", "")))
    assert task.seed == EVAL_SEED_START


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
