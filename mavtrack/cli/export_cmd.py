"""``mavtrack export``: write a torch-free ``policy.npz`` from a checkpoint or policy file."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from mavtrack.cli import CLIError
from mavtrack.extras import require_extra

if TYPE_CHECKING:
    from mavtrack.policy import Policy
    from sim.tasks import Task


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="write a torch-free policy.npz from a checkpoint",
        description="Write the actor of a training checkpoint, policy.pt or policy.npz as a "
        "policy.npz with its metadata (docs/policies.md), which `mavtrack eval` and "
        "`mavtrack fly` load without torch. From a Meta-TD3 checkpoint it is the "
        "meta-policy; from a stacked --num-seeds run, member K (CHECKPOINT#K or --member K).",
    )
    p.add_argument("checkpoint", metavar="CHECKPOINT", help="checkpoint.pt, policy.pt or .npz")
    p.add_argument("out", metavar="OUT.npz", help="the policy file to write")
    p.add_argument(
        "--member",
        type=int,
        metavar="K",
        help="member K of a stacked --num-seeds run (default 0); same as CHECKPOINT#K",
    )
    p.add_argument(
        "--eval-task",
        action="append",
        metavar="TASK",
        help="evaluate the exported policy on TASK and store the metrics in the file; "
        "repeat for several",
    )
    p.add_argument(
        "--eval-episodes", type=int, default=20, help="episodes per --eval-task (default: 20)"
    )
    p.add_argument(
        "--eval-seed", type=int, default=None, help="first eval seed (default: the task's seed)"
    )
    p.add_argument("--force", action="store_true", help="overwrite OUT.npz if it exists")
    p.add_argument("--json", action="store_true", help="print the file's metadata as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    require_extra("train", "mavtrack export")
    from mavtrack.learn.export import export_npz
    from mavtrack.metrics import json_safe
    from mavtrack.npz_policy import load_npz_policy
    from mavtrack.policy import split_member
    from sim.tasks import TaskFileError, resolve_task

    out = Path(args.out)
    if out.suffix != ".npz":
        raise CLIError(f"OUT must end in .npz, got {args.out!r}")
    if out.exists() and not args.force:
        raise CLIError(f"{out} exists (use --force to overwrite)")
    if args.eval_episodes < 1:
        raise CLIError("--eval-episodes must be >= 1")
    source, member = split_member(args.checkpoint)
    if args.member is not None:
        if member is not None and member != args.member:
            raise CLIError(f"{args.checkpoint} and --member {args.member} name different members")
        member = args.member
    if member is not None and member < 0:
        raise CLIError("--member must be >= 0")
    try:
        tasks = [resolve_task(t) for t in args.eval_task or []]
    except (TaskFileError, ValueError) as exc:
        raise CLIError(str(exc)) from None
    try:
        path = export_npz(source, out, member=member)
        if tasks:
            metrics = _metrics(load_npz_policy(path), tasks, args.eval_episodes, args.eval_seed)
            path = export_npz(source, out, member=member, metrics=metrics)
        policy = load_npz_policy(path)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    meta = policy.meta
    if args.json:
        print(json.dumps(json_safe({"path": str(path), **meta})))
        return 0
    who = (
        f"{meta['algo']} member {meta['member']}"
        if (meta.get("members") or 1) > 1
        else (f"{meta['algo']}")
    )
    print(
        f"wrote {path} ({path.stat().st_size / 1024:.0f} KB): {who}, hidden {meta['hidden']}, "
        f"{meta['episodes']} episodes on {', '.join(meta['tasks'])}, commit {meta['commit']}"
    )
    return 0


def _metrics(
    policy: Policy, tasks: list[Task], episodes: int, seed: int | None
) -> dict[str, object]:
    """Evaluation summaries of the exported policy per task (what ``mavtrack eval`` prints)."""
    from mavtrack.cli.eval_cmd import JSON_KEYS
    from mavtrack.evaluate import evaluate
    from mavtrack.metrics import json_safe

    results: dict[str, object] = {}
    for task in tasks:
        res = evaluate(policy, task, episodes, seed)
        results[task.name] = json_safe({"seed": res.seed, **{k: res.summary[k] for k in JSON_KEYS}})
    return results
