"""The configuration dataclasses of training: one source for defaults, docs and flags.

:class:`TD3Config` (TD3 / DDPG, §4.1), :class:`MetaTD3Config` (plus the outer step of
Eq. 14) and :class:`TrainConfig` (one run). ``mavtrack train`` generates its flags from
these fields and their docstrings (:func:`field_docs`), so each default lives here only.
This module imports no torch, so building the CLI stays fast.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import types
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from functools import cache
from typing import Any, Literal

from mavtrack.learn.machine import has_amx_bf16
from sim.tasks import TRAIN_TASKS
from sim.tracking import EPISODE_STEPS, RewardParams

ALGOS: tuple[str, ...] = ("ddpg", "td3", "meta-td3", "mt-td3")
MULTI_TASK_ALGOS: tuple[str, ...] = ("meta-td3", "mt-td3")
"""Algorithms that train on several tasks at once (one sub-env per task)."""


@dataclass
class TD3Config:
    """Hyper-parameters of TD3 / DDPG; defaults are the paper's (§4.1) where it gives them."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of actor and critics (§4.1: 6x256x256x2 and 8x256x256x1)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor (§4.1)."""
    critic_lr: float = 3e-4
    """Adam learning rate of the critics (§4.1)."""
    tau: float = 0.005
    """Soft target update rate (Eq. 13)."""
    gamma: float = 0.99
    """Discount factor (Eq. 11)."""
    exploration_noise: float = 0.2
    """Std of the Gaussian exploration noise on actions in [-1, 1] (§4.1 sigma, line 10)."""
    target_noise: float = 0.2
    """Std of the target-policy smoothing noise (Table 1 line 14); 0 disables it."""
    target_noise_clip: float = 0.5
    """Clip of the target-policy noise (Fujimoto et al.)."""
    policy_delay: int = 2
    """Critic updates per actor and target update (§4.1 "frequency of 2", line 16)."""
    n_critics: int = 2
    """Number of critics; the target uses their minimum (Eq. 11). DDPG: 1."""
    batch_size: int = 256
    """Minibatch size N per task (§4.1)."""
    buffer_size: int = 100_000
    """Replay capacity per task (§4.1)."""
    learning_starts: int = 1000
    """Env steps per task before the first update (warm-up); actions are uniform random,
    or the initial policy plus noise when fine-tuning (``--init``)."""
    bf16: bool | None = None
    """Matmuls and activations in bf16 (each weight cast once per update); master
    weights, gradients handed to Adam, Adam, the critics' output layers (so Q), the TD
    targets and the losses stay fp32. Unset (``None``): on
    where the CPU has AMX-BF16 (:func:`mavtrack.learn.machine.has_amx_bf16`), off elsewhere."""

    compile: bool = False
    """``torch.compile`` the two gradient functions (fuses the elementwise kernels; costs
    ~30 s of compilation at start, see docs/performance.md)."""

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.bf16 is None:
            self.bf16 = has_amx_bf16()
        if self.policy_delay < 1 or self.n_critics < 1 or self.batch_size < 1:
            raise ValueError("policy_delay, n_critics and batch_size must be >= 1")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {self.tau}")


def ddpg_config(**overrides: Any) -> TD3Config:
    """DDPG as TD3 parameters: actor every step, no target smoothing, one critic."""
    base = TD3Config(policy_delay=1, target_noise=0.0, n_critics=1)
    return replace(base, **overrides)


@dataclass
class MetaTD3Config(TD3Config):
    """TD3's hyper-parameters (the inner update) plus the outer meta-learning step."""

    beta: float = 0.2
    """Meta step size beta of Eq. 14 (not given in the paper; see docs/algorithm.md)."""
    meta_update_freq: int = 10
    """Env steps (= inner updates per task) between meta steps (§4.2: every 10 steps)."""
    meta_reduce: Literal["sum", "mean"] = "sum"
    """Eq. 14 as printed (``sum`` over tasks) or Reptile's ``mean`` (sum with beta / n)."""
    meta_source: Literal["target", "online"] = "target"
    """Which task nets enter Eq. 14: the target nets theta_hat (as printed) or the online."""
    reset: Literal["meta_step", "episode"] = "episode"
    """When task nets are reset from the meta nets (lines 26-27): once per episode (the
    reading where line 25 closes the ``for t`` loop; the default, on data: docs/results.md)
    or after every meta step."""
    reset_optimizer: bool = False
    """Zero the task nets' Adam moments at each reset (the paper does not say)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.meta_update_freq < 1:
            raise ValueError("meta_update_freq must be >= 1")
        if self.meta_reduce not in ("sum", "mean") or self.meta_source not in (
            "target",
            "online",
        ):
            raise ValueError("meta_reduce must be sum|mean and meta_source target|online")
        if self.reset not in ("meta_step", "episode"):
            raise ValueError("reset must be meta_step|episode")


ALGO_CONFIGS: dict[str, type[TD3Config]] = {
    "ddpg": TD3Config,
    "td3": TD3Config,
    "meta-td3": MetaTD3Config,
    "mt-td3": TD3Config,
}


@dataclass
class TrainConfig:
    """One training run; ``mavtrack train`` builds it from its flags."""

    algo: Literal["ddpg", "td3", "meta-td3", "mt-td3"] = "td3"
    """``ddpg``, ``td3``, ``meta-td3``, or ``mt-td3`` (multi-task TD3: one TD3 agent on all
    the tasks, Meta-TD3's control arm without the meta step)."""
    tasks: tuple[str, ...] = ()
    """Task names or .toml paths; default ``task1`` (TD3/DDPG), ``train-1..5`` (Meta-TD3,
    multi-task TD3)."""
    episodes: int = 100
    """Episodes to train (Meta-TD3: rounds of one episode on every task; docs/algorithm.md)."""
    seed: int = 0
    """Seeds net init, noise, replay sampling and env episodes."""
    out: str = ""
    """Run folder; default ``runs/ALGO``."""
    max_steps: int = EPISODE_STEPS
    """Steps per episode (§4.1: 400)."""
    checkpoint_every: int = 10
    """Episodes between checkpoints (one is also written at the end)."""
    threads: int = 0
    """torch intra-op threads; 0: chosen at start from the free cores
    (:func:`mavtrack.learn.machine.pick_threads`, docs/performance.md)."""
    band_mode: Literal["band", "eq8"] = "band"
    """The r_e reading, as ``mavtrack eval --band-mode``: ``band`` (§4.1) or ``eq8``."""
    init: str | None = None
    """Checkpoint or policy file to start the nets from (fine-tuning)."""
    agent: dict[str, Any] = field(default_factory=dict)
    """Overrides of the algorithm's config (:class:`TD3Config` / :class:`MetaTD3Config`)."""
    num_seeds: int = 1
    """TD3/DDPG: train this many independent agents (own init, noise, replay and env
    episodes) as one stacked ensemble; ``metrics.csv`` has one row per ``member``."""

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; choose from {', '.join(ALGOS)}")
        self.out = self.out or f"runs/{self.algo}"
        if not self.tasks:
            self.tasks = tuple(TRAIN_TASKS) if self.algo in MULTI_TASK_ALGOS else ("task1",)
        self.tasks = tuple(self.tasks)
        if self.algo not in MULTI_TASK_ALGOS and len(self.tasks) != 1:
            raise ValueError(f"{self.algo} trains on one task, got {len(self.tasks)}")
        if self.num_seeds < 1 or (self.algo in MULTI_TASK_ALGOS and self.num_seeds != 1):
            raise ValueError(f"num_seeds must be >= 1, and 1 for {', '.join(MULTI_TASK_ALGOS)}")
        if self.episodes < 0 or self.max_steps < 1 or self.checkpoint_every < 1:
            raise ValueError("episodes >= 0, max_steps >= 1 and checkpoint_every >= 1 needed")
        if self.threads < 0:
            raise ValueError("threads must be >= 1, or 0 to choose from the free cores")
        RewardParams(band_mode=self.band_mode)  # raises on an unknown reading


def make_agent_config(algo: str, overrides: dict[str, Any]) -> TD3Config:
    """The algorithm's config with ``overrides`` (unknown keys raise ValueError)."""
    cls = MetaTD3Config if algo == "meta-td3" else TD3Config
    known = {f.name for f in dataclasses.fields(cls)}
    bad = sorted(set(overrides) - known)
    if bad:
        raise ValueError(f"unknown {algo} option(s): {', '.join(bad)}")
    if algo == "ddpg":
        return ddpg_config(**overrides)
    return cls(**overrides)


@cache
def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass and its bases (the string under a field)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        body = ast.parse(inspect.getsource(klass)).body[0]
        assert isinstance(body, ast.ClassDef)
        for node, nxt in zip(body.body, body.body[1:]):  # noqa: B905
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = inspect.cleandoc(nxt.value.value)
    return docs


def field_type(cls: type, name: str) -> tuple[Any, bool]:
    """The type of dataclass field ``name`` of ``cls`` without ``| None``, and whether
    ``None`` is allowed."""
    t = typing.get_type_hints(cls)[name]
    if typing.get_origin(t) in (typing.Union, types.UnionType):
        args = typing.get_args(t)
        return next(a for a in args if a is not type(None)), type(None) in args
    return t, False


def parse_bool(raw: str) -> bool:
    if raw.strip().lower() in ("1", "true", "yes", "on"):
        return True
    if raw.strip().lower() in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"expected a boolean, got {raw!r}")


def value_parser(t: Any) -> Callable[[str], Any]:
    """A str -> value parser for a field type: bool words, a ``Literal``'s choices, a
    tuple as ``A,B`` (or ``(A, B)``), else the type itself (int, float, str)."""
    if t is bool:
        return parse_bool
    origin, args = typing.get_origin(t), typing.get_args(t)
    if origin is Literal:

        def choose(raw: str) -> Any:
            if raw not in args:
                raise ValueError(f"choose from {', '.join(map(str, args))}, got {raw!r}")
            return raw

        return choose
    if origin is tuple:
        each = [value_parser(a) for a in args if a is not Ellipsis]
        fixed = Ellipsis not in args

        def parse_tuple(raw: str) -> tuple:
            items = [x.strip() for x in raw.strip().strip("()[]").split(",") if x.strip()]
            if fixed and len(items) != len(each):
                raise ValueError(f"expected {len(each)} comma-separated values, got {raw!r}")
            return tuple((each[i] if fixed else each[0])(x) for i, x in enumerate(items))

        return parse_tuple
    if t in (int, float, str):
        return t
    raise ValueError(f"a {t} cannot be given as KEY=VALUE")


def parse_overrides(cls: type, pairs: Iterable[str], what: str = "option") -> dict[str, Any]:
    """``KEY=VALUE`` pairs (the ``--set`` flags of ``mavtrack train`` and the residual
    trainers) as typed values for the fields of the dataclass ``cls``; ``none`` sets an
    optional field to None. Raises ValueError naming the pair and the reason."""
    fields = [f.name for f in dataclasses.fields(cls)]
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        key = key.strip().replace("-", "_")
        if not sep:
            raise ValueError(f"--set wants KEY=VALUE, got {pair!r}")
        if key not in fields:
            raise ValueError(f"unknown {what} {key!r}; options: {', '.join(fields)}")
        t, optional = field_type(cls, key)
        try:
            out[key] = None if optional and raw.strip().lower() == "none" else value_parser(t)(raw)
        except ValueError as exc:
            raise ValueError(f"--set {key}: {exc}") from None
    return out
