"""``mavtrack train``: DDPG, TD3 or Meta-TD3 on tracking tasks (a wrapper of
:class:`mavtrack.learn.train.Trainer`).

Its flags are generated from the fields of :class:`~mavtrack.learn.config.TrainConfig`
and :class:`~mavtrack.learn.config.MetaTD3Config` (which extends ``TD3Config``): the
flag name, type, choices and help text come from each field, and the default is the
field's own, so it lives in one place. A flag not given leaves the field at its default
(or, with ``--resume``, at the checkpoint's value).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import typing
from typing import Any, Literal

from mavtrack.cli import CLIError
from mavtrack.extras import require_extra
from mavtrack.learn.config import (
    ALGOS,
    MetaTD3Config,
    TD3Config,
    TrainConfig,
    ddpg_config,
    field_docs,
    field_type,
    parse_overrides,
    value_parser,
)

RUN_FLAGS_SKIPPED = frozenset({"agent", "tasks"})
"""TrainConfig fields without a generated flag: ``agent`` is the agent flags below,
``tasks`` is the repeatable ``--task``."""
META_ONLY = tuple(
    f.name
    for f in dataclasses.fields(MetaTD3Config)
    if f.name not in TD3Config.__dataclass_fields__
)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _help(doc: str, default_text: str) -> str:
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", doc)  # :func:`x` -> x
    text = " ".join(text.replace("``", "").split()).replace("%", "%%")
    return f"{text} (default: {default_text})" if default_text else text


def _default_text(name: str, default: Any, ddpg_default: Any = None) -> str:
    if default is None:
        return "auto" if name == "bf16" else ""
    if default in ("", ()) or isinstance(default, dict):
        return ""
    if ddpg_default is not None and ddpg_default != default:
        return f"{_show(default)}; ddpg: {_show(ddpg_default)}"
    return _show(default)


def _show(value: Any) -> str:
    return ",".join(str(x) for x in value) if isinstance(value, tuple) else str(value)


def _add_fields(
    group: argparse._ArgumentGroup, owner: type, names: tuple[str, ...], ddpg: Any = None
) -> None:
    docs = field_docs(owner)
    for f in dataclasses.fields(owner):
        if f.name not in names:
            continue
        t = field_type(owner, f.name)[0]
        default = f.default if f.default is not dataclasses.MISSING else None
        ddpg_default = getattr(ddpg, f.name) if ddpg is not None else None
        kwargs: dict[str, Any] = {
            "dest": f.name,
            "default": None,
            "help": _help(docs.get(f.name, ""), _default_text(f.name, default, ddpg_default)),
        }
        if t is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(t) is Literal:
            kwargs["choices"] = typing.get_args(t)
        elif typing.get_origin(t) is tuple:
            kwargs.update(type=value_parser(t), metavar="N,N")
        else:
            kwargs["type"] = t
        group.add_argument(_flag(f.name), **kwargs)


def agent_overrides(algo: str, pairs: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs as typed overrides of the algorithm's config dataclass."""
    cls = MetaTD3Config if algo == "meta-td3" else TD3Config
    try:
        return parse_overrides(cls, pairs, f"{algo} option")
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def _saved_run(out: str) -> dict[str, Any]:
    """The train and agent configs of the checkpoint in ``out`` (for ``--resume``)."""
    from mavtrack.learn.checkpoint import CHECKPOINT_FORMAT, load_file
    from mavtrack.learn.train import CHECKPOINT_NAME

    obj = load_file(f"{out}/{CHECKPOINT_NAME}", expect=CHECKPOINT_FORMAT)
    return {**obj["train_config"], "agent": dict(obj["agent_config"])}


RESUMED_FIELDS = ("episodes", "seed", "max_steps", "checkpoint_every", "threads", "num_seeds")
"""TrainConfig fields that ``--resume`` takes from the checkpoint when not given."""


def run(args: argparse.Namespace) -> int:
    require_extra("train", "mavtrack train")
    from mavtrack.learn.checkpoint import CheckpointError
    from mavtrack.learn.train import CHECKPOINT_NAME, POLICY_NAME, Trainer

    if args.init and args.resume:
        raise CLIError("--init starts a new run; --resume continues one: pick one")
    if args.resume and not args.out:
        raise CLIError("--resume needs --out, the run folder to continue")
    try:
        # --resume: flags not given come from the checkpoint; given ones must match it.
        saved = _saved_run(args.out) if args.resume else {}
        algo = args.algo or saved.get("algo", TrainConfig.algo)
        if saved and algo != saved["algo"]:
            raise CLIError(f"cannot resume: the run in {args.out} is {saved['algo']}, not {algo}")
        overrides = dict(saved.get("agent", {}))
        overrides.update(agent_overrides(algo, args.set or []))
        for name in MetaTD3Config.__dataclass_fields__:
            value = getattr(args, name)
            if value is None:
                continue
            if name in META_ONLY and algo != "meta-td3":
                raise CLIError(f"{_flag(name)} applies to --algo meta-td3 only")
            overrides[name] = value
        run_fields: dict[str, Any] = {}
        for name in RESUMED_FIELDS:
            value = getattr(args, name)
            if value is None:
                value = saved.get(name)
            if value is not None:
                run_fields[name] = value
        if args.band_mode or saved:
            run_fields["band_mode"] = args.band_mode or saved.get("band_mode", "band")
        config = TrainConfig(
            algo=algo,
            tasks=tuple(args.task or saved.get("tasks", ())),
            out=args.out or "",
            init=args.init,
            agent=overrides,
            **run_fields,
        )
        trainer = Trainer(config, resume=args.resume)
    except (ValueError, CheckpointError) as exc:
        raise CLIError(str(exc)) from None
    if args.resume:
        print(f"resuming {config.out} after episode {trainer.episodes_done}")
    print(f"mavtrack train: {config.algo} on {', '.join(config.tasks)}; {trainer.speed_choices()}")
    trainer.run(progress=not args.no_progress)
    print(f"checkpoint: {trainer.out / CHECKPOINT_NAME}")
    print(f"policy:     {trainer.out / POLICY_NAME}")
    print(f"torch-free: {(trainer.out / POLICY_NAME).with_suffix('.npz')}")
    print(f"metrics:    {trainer.metrics_path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="train DDPG, TD3 or Meta-TD3",
        description=(
            "Train a policy. Meta-TD3 takes several --task (default train-1..train-5) and "
            "writes a meta-policy checkpoint; TD3 --init CHECKPOINT fine-tunes from it. "
            "bf16 and the torch thread count are chosen for this machine and printed at "
            "start; --bf16/--no-bf16 and --threads override them."
        ),
    )
    run_group = p.add_argument_group("run")
    run_group.add_argument("--algo", choices=ALGOS, help=f"algorithm (default: {TrainConfig.algo})")
    run_group.add_argument(
        "--task",
        action="append",
        metavar="TASK",
        help=_help(field_docs(TrainConfig)["tasks"], "") + " Repeat for Meta-TD3.",
    )
    run_fields = tuple(f.name for f in dataclasses.fields(TrainConfig))
    names = tuple(n for n in run_fields if n not in RUN_FLAGS_SKIPPED and n != "algo")
    _add_fields(run_group, TrainConfig, names)
    run_group.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out; unspecified flags come from its checkpoint",
    )
    run_group.add_argument("--no-progress", action="store_true", help="no progress bar")
    agent = p.add_argument_group("agent (TD3 and DDPG; Meta-TD3's inner TD3)")
    td3_fields = tuple(TD3Config.__dataclass_fields__)
    _add_fields(agent, TD3Config, td3_fields, ddpg=ddpg_config(bf16=False))
    _add_fields(p.add_argument_group("Meta-TD3 (--algo meta-td3)"), MetaTD3Config, META_ONLY)
    agent.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any agent field by name, e.g. --set batch_size=128 --set meta_reduce=mean",
    )
    p.set_defaults(func=run)
