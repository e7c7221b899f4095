"""``mavtrack train``: DDPG, TD3 or Meta-TD3 on tracking tasks (a wrapper of
:class:`mavtrack.learn.train.Trainer`)."""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from mavtrack.cli import CLIError
from sim.tracking import EPISODE_STEPS


def _parse_value(raw: str, default: Any) -> Any:
    if isinstance(default, bool):
        if raw.lower() in ("1", "true", "yes", "on"):
            return True
        if raw.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"expected a boolean, got {raw!r}")
    if isinstance(default, int):
        return int(raw)
    if isinstance(default, float):
        return float(raw)
    if isinstance(default, tuple):
        return tuple(int(x) for x in raw.split(","))
    return raw


def agent_overrides(algo: str, pairs: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs as typed overrides of the algorithm's config dataclass."""
    from mavtrack.learn.meta_td3 import MetaTD3Config
    from mavtrack.learn.td3 import TD3Config

    cls = MetaTD3Config if algo == "meta-td3" else TD3Config
    defaults = {f.name: getattr(cls(), f.name) for f in dataclasses.fields(cls)}
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        key = key.strip().replace("-", "_")
        if not sep:
            raise CLIError(f"--set wants KEY=VALUE, got {pair!r}")
        if key not in defaults:
            raise CLIError(f"unknown {algo} option {key!r}; options: {', '.join(defaults)}")
        try:
            out[key] = _parse_value(raw, defaults[key])
        except ValueError as exc:
            raise CLIError(f"--set {key}: {exc}") from None
    return out


def _saved_run(out: str) -> dict[str, Any]:
    """The train and agent configs of the checkpoint in ``out`` (for ``--resume``)."""
    from mavtrack.learn.checkpoint import CHECKPOINT_FORMAT, load_file
    from mavtrack.learn.train import CHECKPOINT_NAME

    obj = load_file(f"{out}/{CHECKPOINT_NAME}", expect=CHECKPOINT_FORMAT)
    return {**obj["train_config"], "agent": dict(obj["agent_config"])}


def run(args: argparse.Namespace) -> int:
    from mavtrack.learn.checkpoint import CheckpointError
    from mavtrack.learn.train import CHECKPOINT_NAME, POLICY_NAME, TrainConfig, Trainer

    if args.init and args.resume:
        raise CLIError("--init starts a new run; --resume continues one: pick one")
    if args.resume and not args.out:
        raise CLIError("--resume needs --out, the run folder to continue")
    try:
        # --resume: flags not given come from the checkpoint; given ones must match it.
        saved = _saved_run(args.out) if args.resume else {}
        algo = args.algo or saved.get("algo", "td3")
        if saved and algo != saved["algo"]:
            raise CLIError(f"cannot resume: the run in {args.out} is {saved['algo']}, not {algo}")
        overrides = dict(saved.get("agent", {}))
        overrides.update(agent_overrides(algo, args.set or []))
        if args.bf16:
            overrides["bf16"] = True
        if args.compile:
            overrides["compile"] = True
        if args.beta is not None:
            if algo != "meta-td3":
                raise CLIError("--beta applies to --algo meta-td3 only")
            overrides["beta"] = args.beta

        def pick(name: str, default: Any) -> Any:
            value = getattr(args, name)
            return value if value is not None else saved.get(name, default)

        config = TrainConfig(
            algo=algo,
            tasks=tuple(args.task or saved.get("tasks", ())),
            episodes=pick("episodes", 100),
            seed=pick("seed", 0),
            out=args.out or f"runs/{algo}",
            max_steps=pick("max_steps", EPISODE_STEPS),
            checkpoint_every=pick("checkpoint_every", 10),
            threads=pick("threads", 1),
            num_seeds=pick("num_seeds", 1),
            init=args.init,
            agent=overrides,
        )
        trainer = Trainer(config, resume=args.resume)
    except (ValueError, CheckpointError) as exc:
        raise CLIError(str(exc)) from None
    if args.resume:
        print(f"resuming {config.out} after episode {trainer.episodes_done}")
    trainer.run(progress=not args.no_progress)
    print(f"checkpoint: {trainer.out / CHECKPOINT_NAME}")
    print(f"policy:     {trainer.out / POLICY_NAME}")
    print(f"metrics:    {trainer.metrics_path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="train DDPG, TD3 or Meta-TD3",
        description=(
            "Train a policy. Meta-TD3 takes several --task (default train-1..train-5) and "
            "writes a meta-policy checkpoint; TD3 --init CHECKPOINT fine-tunes from it."
        ),
    )
    p.add_argument("--algo", choices=("ddpg", "td3", "meta-td3"), help="default td3")
    p.add_argument(
        "--task",
        action="append",
        metavar="TASK",
        help="task name or .toml (repeat for Meta-TD3); default task1, or train-1..5",
    )
    p.add_argument("--episodes", type=int, help="episodes, per task for Meta-TD3 (100)")
    p.add_argument("--seed", type=int, help="seed (0)")
    p.add_argument("--out", metavar="DIR", help="run folder (default runs/ALGO)")
    p.add_argument("--init", metavar="CHECKPOINT", help="start from a checkpoint or policy")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out; unspecified flags come from its checkpoint",
    )
    p.add_argument("--max-steps", type=int, help=f"steps per episode ({EPISODE_STEPS})")
    p.add_argument("--checkpoint-every", type=int, metavar="K", help="episodes (10)")
    p.add_argument("--threads", type=int, help="torch threads (1)")
    p.add_argument(
        "--num-seeds",
        type=int,
        metavar="N",
        help="TD3/DDPG: N independent agents trained as one stacked ensemble (1)",
    )
    p.add_argument("--bf16", action="store_true", help="bf16 matmuls (AMX); fp32 weights and Adam")
    p.add_argument(
        "--compile", action="store_true", help="torch.compile the updates (~30 s at start)"
    )
    p.add_argument("--beta", type=float, help="Meta-TD3 meta step size (Eq. 14)")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any config field, e.g. --set batch_size=128 --set meta_reduce=mean",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
