"""``mavtrack eval``: roll out a policy on tasks and print the tracking metrics."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from rich.console import Console
from rich.table import Table

from mavtrack.cli import CLIError
from mavtrack.extras import require_extra
from mavtrack.metrics import json_safe
from mavtrack.policy import AUTO, BUILTIN_POLICIES, Policy, default_policy, load_policy
from sim.seeds import (
    TEST_SEED_START,
    SeedRangeError,
    check_eval_seeds,
    check_validation_seeds,
    is_test_seed,
)
from sim.tasks import TaskFileError, resolve_task
from sim.tracking import EPISODE_STEPS, RewardParams

if TYPE_CHECKING:
    from mavtrack.evaluate import EvalResult

JSON_KEYS = (
    "mean_return",
    "std_return",
    "min_distance",
    "mean_distance",
    "fluctuation",
    "steady_fluctuation",
    "within_fraction",
    "capture_step",
    "capture_rate",
    "episodes",
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval",
        help="evaluate a policy on tasks",
        description="Roll out a policy for several seeded episodes per task and report the "
        "tracking metrics (docs/metrics.md). Episode i uses seed SEED+i; seeds start at "
        "10^9 by default, the validation block, which training never draws and where every "
        "choice is made (sim/seeds.py). The sealed test block (3*10^9 and up) takes "
        "--test-block.",
    )
    p.add_argument(
        "--policy",
        default=AUTO,
        help=f"auto (default: per task, pursuit unless a shipped policy beats it there; "
        f"policies/defaults.toml), a built-in ({', '.join(BUILTIN_POLICIES)}), a shipped "
        "policy's name (e.g. meta), a policy.npz, or a checkpoint / policy.pt; FILE#K is "
        "member K of a --num-seeds run (docs/policies.md)",
    )
    p.add_argument(
        "--task",
        action="append",
        help="built-in task name or a .toml task file; repeat for several (default: task1)",
    )
    p.add_argument("--episodes", type=int, default=20, help="episodes per task (default: 20)")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="first episode seed, >= 10^9 (default: the task's seed, 10^9 for built-ins; "
        "with --test-block, 3*10^9)",
    )
    p.add_argument(
        "--test-block",
        action="store_true",
        help="evaluate on the sealed test block (seeds 3*10^9 and up; sim/seeds.py): for the "
        "once-per-release report, not for choosing (the command says so on stderr)",
    )
    p.add_argument(
        "--allow-training-seeds",
        action="store_true",
        help="allow seeds below 10^9, where training draws its episodes (the rollouts may "
        "replay training episodes; a warning is printed)",
    )
    p.add_argument(
        "--steps", type=int, default=EPISODE_STEPS, help="steps per episode (default: %(default)s)"
    )
    p.add_argument(
        "--band-mode",
        choices=("band", "eq8"),
        default="band",
        help="r_e reading: §4.1 band (default) or Eq. 8 literally",
    )
    p.add_argument(
        "--record",
        metavar="PATH.rrd",
        help="write the rollouts to a Rerun file (docs/recording.md); with several tasks, "
        "one file each, PATH-<task>.rrd",
    )
    p.add_argument("--spawn", action="store_true", help="stream the rollouts to a new Rerun viewer")
    p.add_argument(
        "--connect",
        metavar="ADDR",
        help="stream the rollouts to a running Rerun viewer (HOST:PORT, PORT or a "
        "rerun+http://HOST:PORT/proxy URL)",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def _row(value: object, digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def run(args: argparse.Namespace) -> int:
    require_extra("train", "mavtrack eval", ("gymnasium",))  # the env; torch for .pt files
    if args.record or args.spawn or args.connect:
        flag = "--record" if args.record else "--spawn" if args.spawn else "--connect"
        require_extra("record", f"mavtrack eval {flag}")
    from mavtrack.evaluate import evaluate

    if args.episodes < 1:
        raise CLIError("--episodes must be >= 1")
    if args.steps < 1:
        raise CLIError("--steps must be >= 1")
    try:
        tasks = [resolve_task(t) for t in (args.task or ["task1"])]
    except (TaskFileError, ValueError) as exc:
        raise CLIError(str(exc)) from None
    if args.test_block:
        if args.allow_training_seeds:
            raise CLIError("--test-block and --allow-training-seeds exclude each other")
        if args.seed is None:
            args.seed = TEST_SEED_START
        last = args.seed + args.episodes - 1
        if not (is_test_seed(args.seed) and is_test_seed(last)):
            raise CLIError(
                f"--test-block: seeds {args.seed}-{last} are not all in the test block "
                f"[{TEST_SEED_START}, 2^32)"
            )
        Console(stderr=True).print(
            f"[bold]sealed test block:[/] seeds {args.seed}-{last} (sim/seeds.py); report "
            "these numbers, do not choose on them"
        )
    for task in tasks:
        first = task.seed if args.seed is None else args.seed
        what = "--seed" if args.seed is not None else f"task {task.name}'s seed"
        if not args.test_block:
            try:
                check_validation_seeds(first, args.episodes, what)
            except SeedRangeError as exc:
                raise CLIError(str(exc)) from None
        try:
            check_eval_seeds(first, args.episodes, what)
        except SeedRangeError as exc:
            if not args.allow_training_seeds:
                raise CLIError(str(exc)) from None
            Console(stderr=True).print(
                f"[bold yellow]warning:[/] {task.name}: seeds {first}-{first + args.episodes - 1}"
                " are training-range seeds; these numbers may replay training episodes"
            )
    # One policy per name and UAV limits: pursuit takes the task's (a task file may set
    # its own [uav_limits]); tasks of the same limits share one, as they always did.
    policies: dict[tuple[str, object], Policy] = {}
    try:
        names = {
            t.name: default_policy(t.name) if args.policy == AUTO else args.policy for t in tasks
        }
        for t in tasks:
            key = (names[t.name], t.uav_limits)
            if key not in policies:
                policies[key] = load_policy(names[t.name], seed=args.seed, task=t)
    except (ValueError, OSError) as exc:
        raise CLIError(str(exc)) from None
    if args.record and not args.record.endswith(".rrd"):
        raise CLIError(f"--record wants a .rrd path, got {args.record!r}")
    if args.connect is not None:
        from mavtrack.recording.stream import grpc_url

        try:
            grpc_url(args.connect)
        except ValueError as exc:
            raise CLIError(str(exc)) from None
    live = bool(args.spawn or args.connect)
    rp = RewardParams(band_mode=args.band_mode)
    results: list[EvalResult] = []
    recorded: list[str] = []
    for task in tasks:
        res = evaluate(
            policies[(names[task.name], task.uav_limits)],
            task,
            args.episodes,
            args.seed,
            args.steps,
            rp,
            keep_rollout=bool(args.record) or live,
        )
        results.append(res)
        if args.record or live:
            from mavtrack.recording import record_eval

            path = args.record
            if path and len(tasks) > 1:
                path = path.removesuffix(".rrd") + f"-{res.task}.rrd"
            try:
                out = record_eval(
                    path, res, reward_params=rp, spawn=args.spawn, connect=args.connect
                )
            except (OSError, RuntimeError, ValueError) as exc:
                raise CLIError(f"cannot record: {exc}") from None
            if out is not None:
                recorded.append(str(out))
    if args.json:
        objs = [
            {"task": r.task, "policy": r.policy, "seed": r.seed, "test_block": args.test_block}
            | {k: r.summary[k] for k in JSON_KEYS}
            for r in results
        ]
        out = objs[0] if len(objs) == 1 else {"results": objs}
        print(json.dumps(json_safe(out)))
        return 0
    table = Table(
        title=f"policy {', '.join(dict.fromkeys(names.values()))}, "
        f"{args.episodes} episodes per task",
        caption="d in m; mean d, fluct and in D count from the first capture (d < 100 m); "
        "fluct ss: over the second half of the episode (Table 4); capture: mean step; "
        "rate: episodes that capture (docs/metrics.md)",
    )
    table.add_column("task", no_wrap=True)
    per_task = len(set(names.values())) > 1
    if per_task:
        table.add_column("policy", no_wrap=True)
    for col in ("return", "std", "min d", "mean d", "fluct", "fluct ss", "in D", "capture", "rate"):
        table.add_column(col, justify="right")
    for r in results:
        s = r.summary
        table.add_row(
            r.task,
            *([names[r.task]] if per_task else []),
            _row(s["mean_return"]),
            _row(s["std_return"]),
            _row(s["min_distance"]),
            _row(s["mean_distance"]),
            _row(s["fluctuation"]),
            _row(s["steady_fluctuation"]),
            _row(s["within_fraction"], 3),
            _row(s["capture_step"], 1),
            f"{s['capture_rate']:.0%}",
        )
    Console().print(table)
    if recorded:
        Console(stderr=True).print(f"recorded to {', '.join(recorded)}")
    return 0
