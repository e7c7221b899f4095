"""The two seed ranges: training draws env seeds below 10^9, evaluation starts at 10^9.

A target's path on the paper's tasks and the open-loop families depends only on the
episode's seed (the UAV does not change it), so an evaluation episode whose seed training
also used replays a training episode. The ranges never overlap:

- training env seeds: ``[0, TRAIN_SEED_END)`` = [0, 10^9) (:func:`train_env_seeds`);
- evaluation seeds: ``EVAL_SEED_START`` = 10^9 and up; every built-in task's default
  evaluation seed is ``EVAL_SEED_START``, so ``mavtrack eval`` runs seeds 10^9 … 10^9+19.

``mavtrack eval`` and ``tools/paper_tables.py`` refuse a seed range that reaches into the
training range (:func:`check_eval_seeds`) unless asked explicitly
(``--allow-training-seeds``), so a table cannot quietly be measured on training episodes.
"""

from __future__ import annotations

TRAIN_SEED_END: int = 10**9
"""Training env seeds lie in ``[0, TRAIN_SEED_END)``."""
EVAL_SEED_START: int = 10**9
"""Evaluation seeds start here; no training run draws them."""


class SeedRangeError(ValueError):
    """An evaluation seed inside the training range."""


def is_eval_seed(seed: int) -> bool:
    """True for a seed in the evaluation range (>= 10^9)."""
    return int(seed) >= EVAL_SEED_START


def train_env_seeds(seed: int, episode: int, n: int) -> list[int]:
    """Env seeds of training episode ``episode`` for ``n`` sub-envs of run ``seed``.

    A pure function of (seed, episode), so a resumed run replays it exactly; always in
    ``[0, TRAIN_SEED_END)``. For seed 0 this is ``n * episode + j``, the seeds runs drew
    before the ranges were split (larger run seeds wrap into the range).
    """
    if seed < 0 or episode < 0 or n < 1:
        raise ValueError("seed >= 0, episode >= 0 and n >= 1 needed")
    base = (int(seed) * 1_000_003 + int(episode)) * int(n)
    return [(base + j) % TRAIN_SEED_END for j in range(n)]


def check_eval_seeds(first: int, count: int, what: str = "evaluation seed") -> None:
    """Raise :class:`SeedRangeError` unless seeds ``first … first+count-1`` are all >= 10^9."""
    if first < EVAL_SEED_START:
        last = first + count - 1
        raise SeedRangeError(
            f"{what} {first}" + (f"-{last}" if count > 1 else "") + " is in the training range "
            f"[0, {TRAIN_SEED_END:_}): training draws its env seeds there, so these episodes "
            f"may replay training episodes; use seeds >= {EVAL_SEED_START:_} (the default), "
            "or pass --allow-training-seeds to measure on them anyway"
        )


__all__ = [
    "EVAL_SEED_START",
    "TRAIN_SEED_END",
    "SeedRangeError",
    "check_eval_seeds",
    "is_eval_seed",
    "train_env_seeds",
]
