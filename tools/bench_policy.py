#!/usr/bin/env python
"""Decision cost of a policy file: numpy ``.npz`` actor vs the torch actor, one observation
per call (what a flight controller does), interleaved rounds, medians.

    python tools/bench_policy.py RUN_DIR          # RUN_DIR holds policy.npz and policy.pt
    python tools/bench_policy.py RUN_DIR --rounds 5 --calls 2000
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a run folder with policy.npz and policy.pt")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()

    from mavtrack.npz_policy import load_npz_policy

    t0 = time.perf_counter()
    npz = load_npz_policy(args.run / "policy.npz")
    load_ms = (time.perf_counter() - t0) * 1e3
    import torch

    torch.set_num_threads(1)
    from mavtrack.learn.export import policy_from_file

    pt = policy_from_file(args.run / "policy.pt")
    obs = np.random.default_rng(0).uniform(-1, 1, (1, 6)).astype(np.float32)
    times: dict[str, list[float]] = {"numpy": [], "torch": []}
    for _ in range(args.rounds):
        for name, pol in (("numpy", npz), ("torch", pt)):
            t = time.perf_counter()
            for _ in range(args.calls):
                pol.act(obs)
            times[name].append((time.perf_counter() - t) / args.calls * 1e6)
    size_kb = (args.run / "policy.npz").stat().st_size / 1024
    print(f"actor hidden {npz.meta['hidden']}, policy.npz {size_kb:.0f} KB, load {load_ms:.1f} ms")
    for name, v in times.items():
        rounds = ", ".join(f"{x:.1f}" for x in v)
        print(f"{name:5s}: median {statistics.median(v):7.1f} us/act (rounds: {rounds})")
    ratio = statistics.median(times["torch"]) / statistics.median(times["numpy"])
    print(f"torch / numpy: {ratio:.2f}x")


if __name__ == "__main__":
    main()
