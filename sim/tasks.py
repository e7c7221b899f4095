"""Tracking tasks: initial UAV and target states, a target motion model, limits and a seed.

Built-in tasks are looked up by name (:func:`get_task`); any task can also be read from a
TOML file (:func:`load_task_file`, schema in ``docs/tasks.md``). ``resolve_task`` accepts
either.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from sim.dynamics import (
    HEADING,
    TARGET_LIMITS,
    UAV_LIMITS,
    Limits,
    kinematics_step,
    make_state,
    wrap_angle,
)
from sim.seeds import EVAL_SEED_START
from sim.targets import MotionModel, PaperRandom, make_motion


@dataclass(frozen=True)
class BodyStart:
    """Initial state of the UAV or the target."""

    x: float
    """East, m."""
    y: float
    """North, m."""
    heading: float = 0.0
    """Clockwise from north, rad."""
    speed: float = 0.0
    """m/s."""

    def state(self) -> np.ndarray:
        return make_state(self.x, self.y, self.heading, self.speed)


@dataclass(frozen=True)
class Task:
    """One tracking task."""

    name: str
    uav: BodyStart
    target: BodyStart
    motion: MotionModel
    seed: int = EVAL_SEED_START
    """Default first seed of evaluation episodes (``sim/seeds.py``: >= 10^9, a range that
    training never draws)."""
    uav_limits: Limits = UAV_LIMITS
    target_limits: Limits = TARGET_LIMITS
    description: str = ""
    start_jitter_m: float = 0.0
    """If > 0, each reset shifts the target's start by a uniform offset in
    [-jitter, jitter]^2 drawn from the episode's generator."""
    uav_start_jitter_m: float = 0.0
    """If > 0, each reset shifts the UAV's start by a uniform offset in [-j, j]^2."""
    uav_heading_jitter_deg: float = 0.0
    """If > 0, each reset turns the UAV's start heading by a uniform offset in [-h, h]."""
    target_phase_steps: int = 0
    """If > 0, each episode starts the target k ~ U{0, ..., k_max - 1} decision steps into
    its own motion: its state is rolled on from the nominal start for k steps (with the UAV
    at its start) and the motion's clock starts at k dt. For a circle that is the point on
    the circle, for a weave the phase of its sinusoid, for a straight line the point on
    the line. Only for noise-free, non-reactive motion (the roll-on draws no noise)."""

    def __post_init__(self) -> None:
        if self.target_phase_steps and self.motion.noise_dim:
            raise ValueError(
                f"task {self.name!r}: target_phase_steps needs a noise-free motion model, "
                f"{self.motion.name!r} draws noise"
            )
        if self.target_phase_steps < 0 or self.uav_start_jitter_m < 0:
            raise ValueError("target_phase_steps and uav_start_jitter_m must be >= 0")
        if not 0 <= self.uav_heading_jitter_deg <= 180:
            raise ValueError("uav_heading_jitter_deg must be in [0, 180]")

    @property
    def varies_start(self) -> bool:
        """True if the start (not just the target's noise) differs from seed to seed."""
        return bool(
            self.start_jitter_m
            or self.uav_start_jitter_m
            or self.uav_heading_jitter_deg
            or self.target_phase_steps
        )

    def draw_start(
        self, rng: np.random.Generator | None = None
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """(uav_state, target_state, clock0): the episode's start and the step its target's
        motion clock starts at. Draws, in order and only where set: the target's
        offset, the UAV's offset, the UAV's heading, the target's phase; the target's
        noise comes after (``sim.world``)."""
        uav, target = self.uav.state(), self.target.state()
        if self.varies_start and rng is None:
            raise ValueError(f"task {self.name!r} varies its start per seed: it needs a generator")
        if self.start_jitter_m > 0:
            target[:2] += rng.uniform(-self.start_jitter_m, self.start_jitter_m, size=2)
        if self.uav_start_jitter_m > 0:
            uav[:2] += rng.uniform(-self.uav_start_jitter_m, self.uav_start_jitter_m, size=2)
        if self.uav_heading_jitter_deg > 0:
            h = math.radians(self.uav_heading_jitter_deg)
            uav[HEADING] = wrap_angle(uav[HEADING] + rng.uniform(-h, h))
        clock0 = 0
        if self.target_phase_steps > 0:
            clock0 = int(rng.integers(0, self.target_phase_steps))
            target = self.roll_target(target, uav, clock0)
        return uav, target, clock0

    def roll_target(self, target: np.ndarray, uav: np.ndarray, steps: int) -> np.ndarray:
        """The target moved ``steps`` decision steps along its (noise-free) motion."""
        dt = self.target_limits.dt
        x = target.reshape(1, -1).copy()
        u = uav.reshape(1, -1)
        empty = np.zeros((1, 0))
        for k in range(steps):
            omega, n = self.motion.controls(k * dt, x, u, empty, dt)
            x = kinematics_step(x, omega, n, self.target_limits)
        return x[0]

    def initial_states(
        self, rng: np.random.Generator | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(uav_state, target_state), each shape (4,) (:meth:`draw_start` without the clock)."""
        uav, target, _ = self.draw_start(rng)
        return uav, target

    def to_toml_dict(self) -> dict[str, Any]:
        """The task as a TOML-ready dict (the inverse of :func:`task_from_dict`)."""

        def body(b: BodyStart) -> dict[str, float]:
            return {"x": b.x, "y": b.y, "heading_deg": math.degrees(b.heading), "speed": b.speed}

        def lim(v: Limits) -> dict[str, float]:
            return {f.name: getattr(v, f.name) for f in fields(v)}

        return {
            "name": self.name,
            "description": self.description,
            "seed": self.seed,
            "start_jitter_m": self.start_jitter_m,
            "uav_start_jitter_m": self.uav_start_jitter_m,
            "uav_heading_jitter_deg": self.uav_heading_jitter_deg,
            "target_phase_steps": self.target_phase_steps,
            "uav": body(self.uav),
            "target": body(self.target),
            "motion": self.motion.params(),
            "uav_limits": lim(self.uav_limits),
            "target_limits": lim(self.target_limits),
        }


# --- Built-ins -------------------------------------------------------------------------

_TRAIN_UAV = BodyStart(0.0, -100.0, 0.0, 4.0)
_TRAIN_TARGET = BodyStart(100.0, 100.0, 0.0, 3.0)


UAV_START_JITTER_M: float = 100.0
"""Half-width of the UAV's start offset on the noise-free held-out families, m."""

TRAIN_TURN_SIGMAS: tuple[float, ...] = (1.5, 2.0, 2.5, 3.75, 8.0)
"""Turn-rate sigma (rad/s) of the meta-training modes train-1 ... train-5."""


def _builtin_tasks() -> dict[str, Task]:
    tasks: list[Task] = []
    # §4.2 meta-training: "the acceleration of target obeys N(0.06, 0.1) with the value
    # range [-0.25, 0.25], and the angular velocity ... [-3, 3] N(0, 3). Based on this, we
    # generate five different target motion modes." Every mode keeps that law's form and
    # the §4.2 starts, with the turn sigma spread around 3 rad/s. Sigma = 3 itself is left
    # out: after clipping it is Task 1's motion (docs/tasks.md, sim/motion_stats.py).
    for i, sigma in enumerate(TRAIN_TURN_SIGMAS, start=1):
        tasks.append(
            Task(
                f"train-{i}",
                _TRAIN_UAV,
                _TRAIN_TARGET,
                PaperRandom(0.06, 0.1, 0.0, sigma),
                seed=EVAL_SEED_START,
                description=f"Meta-training mode {i} (§4.2 law): n ~ N(0.06, 0.1), "
                f"omega ~ N(0, {sigma:g})",
            )
        )
    # §4.2 test tasks, exactly as printed. Initial headings are not given: both face north.
    tasks += [
        Task(
            "task1",
            BodyStart(0.0, -300.0, 0.0, 4.0),
            BodyStart(1000.0, 800.0, 0.0, 3.0),
            PaperRandom(0.06, 0.1, 0.2, 3.0),
            seed=EVAL_SEED_START,
            description="§4.2 Task 1",
        ),
        Task(
            "task2",
            BodyStart(500.0, 1300.0, 0.0, 4.0),
            BodyStart(1000.0, 1000.0, 0.0, 3.0),
            PaperRandom(0.06, 0.2, 0.2, 5.0),
            seed=EVAL_SEED_START,
            description="§4.2 Task 2",
        ),
        Task(
            "task3",
            BodyStart(-800.0, 1300.0, 0.0, 4.0),
            BodyStart(1000.0, 1000.0, 0.0, 3.0),
            PaperRandom(0.06, 0.2, 0.2, 5.0),
            seed=EVAL_SEED_START,
            description="§4.2 Task 3",
        ),
    ]
    # Held-out families a real target shows (not in the paper).
    uav = BodyStart(0.0, -300.0, 0.0, 4.0)
    tgt = BodyStart(1000.0, 800.0, math.radians(45.0), 6.0)
    fast = Limits(speed_max=15.0, accel_max=1.0, turn_rate_max=1.0)
    # The noise-free families vary their start per seed (docs/tasks.md, "Start
    # variation"): the UAV's position (±UAV_START_JITTER_M) and heading (any), and the
    # target's phase (0 … k_max - 1 steps into its motion), so 20 seeds are 20 episodes.
    vary = {"uav_start_jitter_m": UAV_START_JITTER_M, "uav_heading_jitter_deg": 180.0}
    held_out = [
        (
            "cv",
            make_motion("constant_velocity"),
            "straight line at 6 m/s, course 045",
            {**vary, "target_phase_steps": 60},
        ),
        (
            "circle",
            make_motion("constant_turn", turn_rate=0.05, speed=8.0),
            "constant turn at 0.05 rad/s, 8 m/s",
            {**vary, "target_phase_steps": 126},  # one turn: 2 pi / 0.05 s
        ),
        (
            "weave",
            make_motion("weave", amplitude_rad=0.8, period_s=40.0, speed=8.0),
            "sinusoidal heading, ±0.8 rad over 40 s, 8 m/s",
            {**vary, "target_phase_steps": 40},  # one period
        ),
        (
            "stop-and-go",
            make_motion("stop_and_go", go_s=40.0, stop_s=20.0, cruise_speed=10.0),
            "40 s at 10 m/s, 20 s stopped",
            {},
        ),
        (
            "evasive",
            make_motion("evasive", trigger_radius_m=150.0, flee_speed=12.0),
            "turns away and speeds up to 12 m/s when the UAV is within 150 m",
            {},
        ),
    ]
    for name, motion, what, start in held_out:
        tasks.append(
            Task(
                name,
                uav,
                tgt,
                motion,
                seed=EVAL_SEED_START,
                target_limits=fast,
                description=f"Held-out: {what}"
                + ("; UAV start, heading and target phase vary per seed" if start else ""),
                **start,
            )
        )
    return {t.name: t for t in tasks}


BUILTIN_TASKS: dict[str, Task] = _builtin_tasks()
TRAIN_TASKS: tuple[str, ...] = tuple(f"train-{i}" for i in range(1, 6))
PAPER_TEST_TASKS: tuple[str, ...] = ("task1", "task2", "task3")
HELD_OUT_TASKS: tuple[str, ...] = ("cv", "circle", "weave", "stop-and-go", "evasive")
TEST_TASKS: tuple[str, ...] = PAPER_TEST_TASKS + HELD_OUT_TASKS
"""Tasks whose motion no training mode may have (tests/test_tasks.py enforces it)."""


def get_task(name: str) -> Task:
    """A built-in task by name."""
    try:
        return BUILTIN_TASKS[name]
    except KeyError:
        raise ValueError(
            f"unknown task {name!r}; built-in tasks: {', '.join(BUILTIN_TASKS)} "
            "(or give a path to a .toml task file)"
        ) from None


# --- TOML files ------------------------------------------------------------------------


class TaskFileError(ValueError):
    """A task file that cannot be read; the message names the file and the field."""


def _number(where: str, table: dict[str, Any], key: str, default: float | None = None) -> float:
    if key not in table:
        if default is None:
            raise TaskFileError(f"{where}: missing required field '{key}'")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TaskFileError(f"{where}: field '{key}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise TaskFileError(f"{where}: field '{key}' must be finite, got {value!r}")
    return float(value)


def _table(where: str, data: dict[str, Any], key: str, required: bool = True) -> dict[str, Any]:
    if key not in data:
        if required:
            raise TaskFileError(f"{where}: missing required table [{key}]")
        return {}
    value = data[key]
    if not isinstance(value, dict):
        raise TaskFileError(f"{where}: '{key}' must be a table, got {value!r}")
    return value


def _check_keys(where: str, table: dict[str, Any], allowed: set[str]) -> None:
    for key in table:
        if key not in allowed:
            raise TaskFileError(
                f"{where}: unknown field '{key}' (allowed: {', '.join(sorted(allowed))})"
            )


def _body(src: str, data: dict[str, Any], key: str) -> BodyStart:
    where = f"{src}: [{key}]"
    table = _table(src, data, key)
    _check_keys(where, table, {"x", "y", "heading_deg", "speed"})
    speed = _number(where, table, "speed", 0.0)
    if speed < 0:
        raise TaskFileError(f"{where}: field 'speed' must be >= 0, got {speed}")
    return BodyStart(
        _number(where, table, "x"),
        _number(where, table, "y"),
        math.radians(_number(where, table, "heading_deg", 0.0)),
        speed,
    )


def _limits(src: str, data: dict[str, Any], key: str, default: Limits) -> Limits:
    where = f"{src}: [{key}]"
    table = _table(src, data, key, required=False)
    names = {f.name for f in fields(Limits)}
    _check_keys(where, table, names)
    values = {n: _number(where, table, n, getattr(default, n)) for n in names}
    try:
        return Limits(**values)
    except ValueError as exc:
        raise TaskFileError(f"{where}: {exc}") from None


def task_from_dict(data: dict[str, Any], source: str = "<task>") -> Task:
    """Build a task from a parsed TOML document; errors name ``source`` and the field."""
    _check_keys(
        source,
        data,
        {
            "name",
            "description",
            "seed",
            "start_jitter_m",
            "uav_start_jitter_m",
            "uav_heading_jitter_deg",
            "target_phase_steps",
            "uav",
            "target",
            "motion",
            "uav_limits",
            "target_limits",
        },
    )
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise TaskFileError(f"{source}: field 'name' must be a non-empty string, got {name!r}")
    seed = data.get("seed", EVAL_SEED_START)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise TaskFileError(f"{source}: field 'seed' must be a non-negative integer, got {seed!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise TaskFileError(f"{source}: field 'description' must be a string")
    jitter = _number(source, data, "start_jitter_m", 0.0)
    if jitter < 0:
        raise TaskFileError(f"{source}: field 'start_jitter_m' must be >= 0, got {jitter}")
    uav_jitter = _number(source, data, "uav_start_jitter_m", 0.0)
    heading_jitter = _number(source, data, "uav_heading_jitter_deg", 0.0)
    if uav_jitter < 0 or not 0 <= heading_jitter <= 180:
        raise TaskFileError(
            f"{source}: uav_start_jitter_m must be >= 0 and uav_heading_jitter_deg in [0, 180]"
        )
    phase = data.get("target_phase_steps", 0)
    if isinstance(phase, bool) or not isinstance(phase, int) or phase < 0:
        raise TaskFileError(
            f"{source}: field 'target_phase_steps' must be a non-negative integer, got {phase!r}"
        )
    motion_table = dict(_table(source, data, "motion"))
    model = motion_table.pop("model", None)
    if not isinstance(model, str):
        raise TaskFileError(f"{source}: [motion]: missing required field 'model' (a string)")
    try:
        motion = make_motion(model, **motion_table)
    except (ValueError, TypeError) as exc:
        raise TaskFileError(f"{source}: [motion]: {exc}") from None
    try:
        return Task(
            name=name,
            uav=_body(source, data, "uav"),
            target=_body(source, data, "target"),
            motion=motion,
            seed=seed,
            uav_limits=_limits(source, data, "uav_limits", UAV_LIMITS),
            target_limits=_limits(source, data, "target_limits", TARGET_LIMITS),
            description=description,
            start_jitter_m=jitter,
            uav_start_jitter_m=uav_jitter,
            uav_heading_jitter_deg=heading_jitter,
            target_phase_steps=phase,
        )
    except ValueError as exc:
        if isinstance(exc, TaskFileError):
            raise
        raise TaskFileError(f"{source}: {exc}") from None


def load_task_file(path: str | Path) -> Task:
    """Read a task from a TOML file (schema: ``docs/tasks.md``)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise TaskFileError(f"{path}: cannot read task file: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TaskFileError(f"{path}: not valid TOML: {exc}") from None
    return task_from_dict(data, str(path))


def resolve_task(spec: str | Task) -> Task:
    """A :class:`Task` from a Task, a built-in name, or a path to a ``.toml`` file."""
    if isinstance(spec, Task):
        return spec
    if spec.endswith(".toml") or Path(spec).is_file():
        return load_task_file(spec)
    return get_task(spec)


__all__ = [
    "BUILTIN_TASKS",
    "HELD_OUT_TASKS",
    "PAPER_TEST_TASKS",
    "TEST_TASKS",
    "TRAIN_TASKS",
    "TRAIN_TURN_SIGMAS",
    "BodyStart",
    "Task",
    "TaskFileError",
    "get_task",
    "load_task_file",
    "resolve_task",
    "task_from_dict",
]
