"""``mavtrack experiment``: run the paper's protocol from a spec, then report it."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mavtrack.cli import CLIError
from mavtrack.extras import require_extra


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "experiment",
        help="run the paper's protocol (meta-train, fine-tune, baselines, trials) and report it",
        description=(
            "Meta-train Meta-TD3 on the training modes, fine-tune TD3 from the meta-policy on "
            "each test task, train TD3 and DDPG from random init with the same "
            "hyper-parameters, and the multi-task TD3 control (the meta-training's tasks, "
            "episodes and updates without the meta step, fine-tuned the same way), for every "
            "trial; evaluate every final policy, the zero-shot policies and pursuit on the "
            "same seeds (the sealed test block unless the spec says [eval] block = "
            '"validation"). Trials run as Ray tasks '
            "when Ray is installed (pip install 'mavtrack[ray]'), else one after another. "
            "Re-running resumes and skips finished jobs. See docs/results.md."
        ),
    )
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    r = sub.add_parser("run", help="run (or resume) an experiment")
    r.add_argument(
        "spec", help="a spec .toml file, or a built-in spec: paper (full scale), reduced, tiny"
    )
    r.add_argument("--out", required=True, help="experiment folder (one subfolder per job)")
    r.add_argument(
        "--backend",
        choices=("auto", "ray", "sequential"),
        default="auto",
        help="auto (default): Ray when installed, else sequential",
    )
    r.add_argument("--address", help="a Ray cluster to run on (ray.init address); implies ray")
    r.add_argument(
        "--num-seeds",
        dest="stack_seeds",
        action="store_true",
        help="train the trials of each from-scratch baseline (task, algorithm) as one stacked "
        "ensemble instead of separate jobs",
    )
    r.add_argument("--json", action="store_true", help="print the summary as JSON")
    r.set_defaults(func=run)
    rep = sub.add_parser("report", help="Tables 2-5 beside the paper, and the figures")
    rep.add_argument("exp", help="experiment folder")
    rep.add_argument("--figures", metavar="DIR", help="also write the PNG figures and replays")
    rep.add_argument("--json", action="store_true", help="print the summary rows as JSON")
    rep.set_defaults(func=report)


def _spec(arg: str):
    from mavtrack.experiment import SPECS_DIR
    from mavtrack.experiment.spec import SpecError, load_spec

    path = Path(arg)
    if not path.exists() and (SPECS_DIR / f"{arg}.toml").exists():
        path = SPECS_DIR / f"{arg}.toml"
    if not path.exists():
        names = ", ".join(sorted(p.stem for p in SPECS_DIR.glob("*.toml")))
        raise CLIError(f"no spec {arg!r}: not a file, nor a built-in spec ({names})")
    try:
        return load_spec(path)
    except SpecError as exc:
        raise CLIError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    require_extra("train", "mavtrack experiment run")
    from rich.console import Console

    from mavtrack.experiment.runner import plan, ray_available, run_experiment

    spec = _spec(args.spec)
    backend = "ray" if args.address else args.backend
    if backend == "ray" and not ray_available():
        raise CLIError("Ray is not installed: pip install 'mavtrack[ray]', or --backend sequential")
    jobs = plan(spec, args.stack_seeds)
    console = Console(stderr=True)
    chosen = backend if backend != "auto" else ("ray" if ray_available() else "sequential")
    console.print(
        f"mavtrack experiment: {spec.name}, {len(jobs)} jobs, backend {chosen}, out {args.out}"
    )
    done = [0]

    def on_done(job, seconds: float) -> None:
        done[0] += 1
        console.print(f"  [{done[0]}/{len(jobs)}] {job.key} ({seconds:.1f} s)")

    try:
        summary = run_experiment(spec, args.out, chosen, args.address, args.stack_seeds, on_done)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    if args.json:
        print(json.dumps(summary))
    else:
        from mavtrack.experiment.report import report as render

        print(render(summary))
    return 0


def report(args: argparse.Namespace) -> int:
    if args.figures:  # PNGs (matplotlib), replays (rerun) of the checkpoints (torch, gymnasium)
        require_extra("all", "mavtrack experiment report --figures")
    from mavtrack.experiment.report import load_summary
    from mavtrack.experiment.report import report as render

    try:
        summary = load_summary(args.exp)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    if args.json:
        print(json.dumps(summary["rows"]))
    else:
        print(render(summary))
    if args.figures:
        from mavtrack.experiment.figures import make_figures

        for path in make_figures(args.exp, args.figures):
            print(f"wrote {path}", file=sys.stderr)
    return 0
