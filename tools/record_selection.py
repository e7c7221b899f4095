"""Write into each shipped policy file's metadata the seeds and the rule that chose it.

    python tools/record_selection.py [--check]

The record (the ``selection`` key of the ``.npz`` metadata) repeats what
``policies/NAME.md`` says: the seeds each step of the choice saw, the peek at test-task
seeds where there was one, and the validation seeds on which ``policies/defaults.toml``
chose where ``--policy auto`` flies it. Only the metadata changes: the weight arrays are
written back byte for byte (``--check`` verifies the files hold the record and exits 1
if one does not).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
from pathlib import Path

import numpy as np

from mavtrack.policy import policies_dir
from sim.seeds import DEFAULTS_SEED, SELECTION_SEED, TEST_SEED_START

AUTO = {
    "what": "where --policy auto flies it (policies/defaults.toml)",
    "tool": "tools/choose_defaults.py --episodes 40",
    "seeds": [DEFAULTS_SEED, DEFAULTS_SEED + 39],
    "block": "validation",
    "rule": "lower end of the 95 % CI of the paired difference from pursuit > 0",
}
SELECTION: dict[str, dict] = {
    "residual-es": {
        "steps": [
            {
                "what": "35 checkpoints of 7 ES runs, best worst-task gain over pursuit",
                "tool": "tools/validate_residual.py --episodes 20",
                "tasks": "train-1..5 and 5 wide draws",
                "seeds": [990_500_000, 990_500_000 + 9 * 1000 + 19],
                "block": "training range, never drawn by a run (before the seed blocks)",
            },
            {
                "what": "peek: D gen. 25 and G gen. 200 scored on the test tasks",
                "tool": "tools/vs_pursuit.py --episodes 20",
                "tasks": "task1-3, cv, circle, weave, stop-and-go, evasive",
                "seeds": [1_000_000_000, 1_000_000_019],
                "block": "then the evaluation range, now validation",
            },
            {
                "what": "added after the peek: the three best, 100 episodes; chose C gen. 400",
                "tool": "tools/validate_residual.py --episodes 100",
                "tasks": "train-1..5 and 5 wide draws",
                "seeds": [990_500_000, 990_500_000 + 9 * 1000 + 99],
                "block": "training range, never drawn by a run (before the seed blocks)",
            },
        ],
        "auto": AUTO,
        "reported_on": {"block": "test", "first_seed": TEST_SEED_START},
        "note": "choices are now made on validation seeds from "
        f"{SELECTION_SEED} (validate_residual.py); see policies/residual-es.md",
    },
    "residual-pursuit": {
        "steps": [
            {
                "what": "run G round 30: best worst-task gain on the trainer's validation",
                "tool": "mavtrack.learn.residual_td3 (3 episodes per task)",
                "tasks": "train-1..5 and 5 wide draws",
                "seeds": [990_000_000, 990_000_000 + 9 * 1000 + 2],
                "block": "training range, never drawn by a run (before the seed blocks)",
            },
            {
                "what": "peek: runs C, E, G scored on the test tasks before G was shipped",
                "tool": "tools/vs_pursuit.py --episodes 10",
                "tasks": "task1-3, cv, circle, weave, stop-and-go, evasive",
                "seeds": [1_000_000_000, 1_000_000_009],
                "block": "then the evaluation range, now validation",
            },
        ],
        "auto": AUTO,
        "reported_on": {"block": "test", "first_seed": TEST_SEED_START},
    },
    "meta-td3": {
        "steps": [
            {
                "what": "trial 1 of 3 of the reduced run: highest meta-training return over "
                "its last 5 rounds (990.6 against 963.6 and 604.1), before any evaluation",
                "tool": "mavtrack experiment run reduced",
                "tasks": "train-1..5 (its own training episodes)",
                "seeds": "training env seeds of run seeds 0, 1, 2",
                "block": "training",
            }
        ],
        "auto": "never flown by --policy auto (not a candidate of tools/choose_defaults.py)",
        "reported_on": {"block": "test", "first_seed": TEST_SEED_START},
    },
}


def _read(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return arrays, json.loads(str(arrays["meta"]))


def stamp(path: Path, record: dict) -> None:
    """Rewrite ``path`` with ``record`` as ``meta["selection"]``, every array unchanged."""
    arrays, meta = _read(path)
    meta["selection"] = record
    arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    tmp = path.with_suffix(".npz.tmp")
    tmp.write_bytes(buf.getvalue())
    os.replace(tmp, path)
    again, meta2 = _read(path)
    assert meta2["selection"] == json.loads(json.dumps(record))
    for k, v in arrays.items():
        if k != "meta":
            assert np.array_equal(again[k], v) and again[k].dtype == v.dtype, k


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only check the records are there")
    args = ap.parse_args(argv)
    bad = 0
    for name, record in SELECTION.items():
        path = policies_dir() / f"{name}.npz"
        if args.check:
            _, meta = _read(path)
            ok = meta.get("selection") == json.loads(json.dumps(record))
            print(f"{path.name}: {'ok' if ok else 'missing or stale'}")
            bad += not ok
        else:
            stamp(path, record)
            print(f"{path.name}: selection recorded")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
