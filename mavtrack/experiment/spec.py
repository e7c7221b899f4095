"""An experiment spec: the paper's protocol (§4.2) as a TOML file.

The protocol: meta-train Meta-TD3 on the training modes; fine-tune TD3 from the
meta-policy on each test task; against that, TD3 and DDPG from random init with the same
hyper-parameters, and the control arm, multi-task TD3 (the same training tasks, episodes
and updates as the meta-training with no meta step, then fine-tuned exactly as the
meta-policy is); ``trials`` independent trials of each; evaluate every final policy, the
zero-shot meta-policy and multi-task policy, and the classical baseline on the same
evaluation seeds: the sealed test block by default (``sim/seeds.py``), or the validation
block (``[eval] block = "validation"``) for runs that choose something.

Example (``specs/reduced.toml``)::

    name = "reduced"
    trials = 3
    seed = 0                 # trial i trains with seed + i
    max_steps = 400

    [meta]
    episodes = 60
    tasks = ["train-1", "train-2", "train-3", "train-4", "train-5"]
    control = true           # the multi-task TD3 arm (same tasks, episodes, updates)

    [finetune]
    episodes = 30
    tasks = ["task1", "task2", "task3"]
    baselines = ["td3", "ddpg"]

    [eval]
    episodes = 10
    heldout = ["cv", "circle", "weave", "stop-and-go", "evasive"]
    block = "test"           # or "validation" (sim/seeds.py)

    [heldout]
    finetune = false         # also fine-tune (meta-td3, td3) on the held-out families

    [agent]                  # overrides for every learner (TD3Config fields)
    [meta.agent]             # overrides for Meta-TD3 only (MetaTD3Config fields)
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from sim.seeds import TEST_SEED_START, VALIDATION_SEED_START
from sim.tasks import TRAIN_TASKS, resolve_task

BASELINES: tuple[str, ...] = ("td3", "ddpg")
EVAL_BLOCKS: dict[str, int] = {"test": TEST_SEED_START, "validation": VALIDATION_SEED_START}
"""First evaluation seed of each block an experiment may evaluate on."""


class SpecError(ValueError):
    """A malformed experiment spec; the message names the file and the field."""


@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment; every field has the paper's value unless a spec overrides it."""

    name: str = "paper"
    trials: int = 5
    """Independent trials per (task, arm) (§4.2: 5)."""
    seed: int = 0
    """Trial ``i`` trains with seed ``seed + i``."""
    max_steps: int = 400
    meta_episodes: int = 1250
    meta_tasks: tuple[str, ...] = tuple(TRAIN_TASKS)
    finetune_episodes: int = 1000
    test_tasks: tuple[str, ...] = ("task1", "task2", "task3")
    baselines: tuple[str, ...] = BASELINES
    heldout_tasks: tuple[str, ...] = ("cv", "circle", "weave", "stop-and-go", "evasive")
    """Motion families no training task has: the meta-policy and pursuit are evaluated
    on them zero-shot."""
    finetune_heldout: bool = False
    """Also fine-tune the meta-policy, and train TD3 from scratch, on each held-out family."""
    eval_episodes: int = 20
    eval_block: str = "test"
    """``test`` (the sealed block, 3·10^9 and up: a report) or ``validation`` (10^9 up)."""
    multitask_control: bool = True
    """Run the multi-task TD3 control arm (``mt-td3``) beside Meta-TD3."""
    agent: dict[str, Any] = field(default_factory=dict)
    meta_agent: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.trials < 1 or self.max_steps < 1 or self.eval_episodes < 1:
            raise SpecError("trials, max_steps and eval.episodes must be >= 1")
        if self.meta_episodes < 0 or self.finetune_episodes < 0:
            raise SpecError("episode counts must be >= 0")
        if self.eval_block not in EVAL_BLOCKS:
            raise SpecError(f"eval.block: {self.eval_block!r}; choose from {list(EVAL_BLOCKS)}")
        unknown = sorted(set(self.baselines) - set(BASELINES))
        if unknown:
            raise SpecError(f"finetune.baselines: unknown {unknown}; choose from {BASELINES}")
        for name in (*self.meta_tasks, *self.test_tasks, *self.heldout_tasks):
            try:
                resolve_task(name)
            except ValueError as exc:
                raise SpecError(f"task {name!r}: {exc}") from None
        overlap = sorted(set(self.meta_tasks) & set(self.test_tasks + self.heldout_tasks))
        if overlap:
            raise SpecError(f"tasks {overlap} are both meta-training and test tasks")

    def task_updates(self) -> dict[str, int]:
        """Task-updates the protocol makes (one task's minibatch through one net's TD3
        update, the unit of ``loop_updates_per_s``), per kind of job and in all.

        Training makes one update per task per env step after ``learning_starts`` steps
        (``agent``/``meta.agent`` overrides respected); a spec's wall time on a machine is
        this total over the runner's sustained task-updates/s there.
        """
        from mavtrack.learn.config import MetaTD3Config, TD3Config

        def updating(episodes: int, cfg: TD3Config) -> int:
            return max(0, episodes * self.max_steps - cfg.learning_starts)

        td3 = TD3Config(**self.agent, bf16=False)
        meta = MetaTD3Config(**{**self.agent, **self.meta_agent, "bf16": False})
        n_meta = len(self.meta_tasks)
        pre = updating(self.meta_episodes, meta) * n_meta * self.trials
        arms = 1 + int(self.multitask_control) + len(self.baselines)
        fine = updating(self.finetune_episodes, td3) * len(self.test_tasks) * arms * self.trials
        if self.finetune_heldout:
            fine += (
                updating(self.finetune_episodes, td3)
                * len(self.heldout_tasks)
                * (2 + int(self.multitask_control))
                * self.trials
            )
        out = {
            "meta_training": pre,
            "multitask_training": pre if self.multitask_control else 0,
            "fine_tuning_and_baselines": fine,
        }
        out["total"] = sum(out.values())
        return out

    @property
    def eval_seed(self) -> int:
        """The first evaluation seed (of :attr:`eval_block`)."""
        return EVAL_BLOCKS[self.eval_block]

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return d


_LAYOUT: dict[str, dict[str, str]] = {
    "": {"name": "name", "trials": "trials", "seed": "seed", "max_steps": "max_steps"},
    "meta": {
        "episodes": "meta_episodes",
        "tasks": "meta_tasks",
        "agent": "meta_agent",
        "control": "multitask_control",
    },
    "finetune": {"episodes": "finetune_episodes", "tasks": "test_tasks", "baselines": "baselines"},
    "eval": {"episodes": "eval_episodes", "heldout": "heldout_tasks", "block": "eval_block"},
    "heldout": {"finetune": "finetune_heldout"},
}


def spec_from_dict(data: dict[str, Any], source: str = "<spec>") -> ExperimentSpec:
    """Build a spec from parsed TOML; unknown keys are errors naming ``source``."""
    kwargs: dict[str, Any] = {}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    top = {k: v for k, v in data.items() if not isinstance(v, dict)}
    for key in sorted(set(tables) - set(_LAYOUT) - {"agent"}):
        raise SpecError(f"{source}: unknown table [{key}]")
    if "agent" in tables:
        kwargs["agent"] = dict(tables["agent"])
    for table, fields in _LAYOUT.items():
        values = top if table == "" else tables.get(table, {})
        for key, value in values.items():
            if key not in fields:
                where = f"[{table}] " if table else ""
                raise SpecError(f"{source}: unknown key {where}{key!r}")
            kwargs[fields[key]] = tuple(value) if isinstance(value, list) else value
    try:
        return ExperimentSpec(**kwargs)
    except SpecError as exc:
        raise SpecError(f"{source}: {exc}") from None
    except TypeError as exc:
        raise SpecError(f"{source}: {exc}") from None


def load_spec(path: str | Path) -> ExperimentSpec:
    """Read a spec TOML file; :class:`SpecError` names the file on any problem."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SpecError(f"cannot read {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    return spec_from_dict(data, str(path))
