"""Train the residual policy (pursuit + scale * pi, mavtrack/residual.py) with evolution strategies.

    python tools/train_residual_es.py --generations 150 --out runs/es-a              # from pursuit
    python tools/train_residual_es.py --init policies/residual-pursuit.npz --out runs/es-b
    python tools/train_residual_es.py --out runs/es-a --generations 300 --resume     # go on

Flags map onto :class:`mavtrack.learn.residual_es.ESConfig` (``--set KEY=VALUE`` for the
rest). Writes ``metrics.csv``, ``best.npz`` (best worst-task validation gain over pursuit
on training-task episodes), ``final.npz``, ``gen-NNNN.npz`` and ``state.npz`` into
``--out``. The reward is the paper's Eq. 9; test tasks are never trained on or used to
select.
"""

from __future__ import annotations

import argparse
import json

from mavtrack.learn.config import parse_overrides
from mavtrack.learn.residual_es import ESConfig, ESTrainer


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", action="append", help="train | wide | mix | a task (default: mix)")
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--pairs", type=int, default=16, help="antithetic pairs per generation")
    ap.add_argument("--episodes", type=int, default=16, help="episodes per candidate")
    ap.add_argument("--sigma", type=float, default=0.02)
    ap.add_argument("--lr", type=float, default=0.01)
    ap.add_argument("--fitness", default="zscore", choices=("zscore", "mean"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument(
        "--scale",
        type=float,
        nargs=2,
        default=(0.05, 0.5),
        metavar=("TURN", "ACCEL"),
        help="residual scale on the normalised turn and accel actions (default: 0.05 0.5)",
    )
    ap.add_argument("--features", default="rich", choices=("eq4", "rich"))
    ap.add_argument("--init", help="residual .npz to start from (default: pursuit, pi = 0)")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any other ESConfig field, e.g. --set hidden=64,64 --set gate_m=none",
    )
    args = ap.parse_args(argv)
    try:
        extra = parse_overrides(ESConfig, args.set)
    except ValueError as exc:
        ap.error(str(exc))
    cfg = ESConfig(
        tasks=tuple(args.task or ("mix",)),
        generations=args.generations,
        pairs=args.pairs,
        episodes=args.episodes,
        sigma=args.sigma,
        lr=args.lr,
        fitness=args.fitness,
        seed=args.seed,
        out=args.out,
        scale=tuple(args.scale),
        feature_set=args.features,
        init=args.init,
        **extra,
    )
    try:
        trainer = ESTrainer(cfg, resume=args.resume)
    except ValueError as exc:
        ap.error(str(exc))
    print(json.dumps(trainer.run(progress=True)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
