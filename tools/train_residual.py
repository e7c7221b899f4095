"""Train the residual policy (pursuit + scale * pi, mavtrack/residual.py) with TD3.

    python tools/train_residual.py --rounds 60 --out runs/res-a          # mix of train + wide
    python tools/train_residual.py --task task1 --rounds 12 --envs 8 \\
        --init runs/res-a/best.npz --out runs/res-a-ft1                  # fine-tune, 96 episodes

Flags map onto :class:`mavtrack.learn.residual_td3.ResidualConfig` (``--set KEY=VALUE``
for the rest). Writes ``metrics.csv``, ``best.npz`` (best validation gain over pursuit on
training-task episodes) and ``final.npz`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json

from mavtrack.learn.config import parse_overrides
from mavtrack.learn.residual_td3 import ResidualConfig, ResidualTrainer


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", action="append", help="train | wide | mix | a task (default: mix)")
    ap.add_argument("--rounds", type=int, default=30, help="rounds of --envs episodes")
    ap.add_argument("--envs", type=int, default=8)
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
    ap.add_argument(
        "--gate",
        type=float,
        nargs=2,
        metavar=("NEAR", "FAR"),
        help="residual on within NEAR m of the target, off beyond FAR m (default: always on)",
    )
    ap.add_argument("--init", help="residual .npz to start the actor from")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any other ResidualConfig field, e.g. --set hidden=64,64 --set gate_m=none",
    )
    args = ap.parse_args(argv)
    try:
        extra = parse_overrides(ResidualConfig, args.set)
    except ValueError as exc:
        ap.error(str(exc))
    cfg = ResidualConfig(
        tasks=tuple(args.task or ("mix",)),
        rounds=args.rounds,
        envs=args.envs,
        seed=args.seed,
        out=args.out,
        scale=tuple(args.scale),
        feature_set=args.features,
        init=args.init,
        gate_m=None if args.gate is None else tuple(args.gate),
        **extra,
    )
    result = ResidualTrainer(cfg).run(progress=True)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
