"""The three seed blocks: training, validation (every choice), and a sealed test block.

A target's path on the paper's tasks and the open-loop families depends only on the
episode's seed (the UAV does not change it), so an episode whose seed another use also
drew replays that episode. The blocks never overlap:

- **training** env seeds: ``[0, TRAIN_SEED_END)`` = [0, 10^9) (:func:`train_env_seeds`);
- **validation**: ``[VALIDATION_SEED_START, VALIDATION_SEED_END)`` = [10^9, 2·10^9).
  Every choice is made here: checkpoints, levers, ``--policy auto``'s defaults,
  hyper-parameters. Every built-in task's default seed is ``VALIDATION_SEED_START``, so
  ``mavtrack eval`` runs seeds 10^9 … 10^9+19;
- **test**: ``[TEST_SEED_START, TEST_SEED_END)`` = [3·10^9, 2^32), sealed: reported once
  per release by ``tools/report_test.py``, which writes the README's and
  ``docs/results.md``'s tables; ``mavtrack eval --test-block`` reaches it and says so.
  Nothing is chosen on it. Its end is numpy's legacy seed limit, so a seed of any block
  is accepted everywhere numpy takes one.

[2·10^9, 3·10^9) belongs to no block: an outside review replicated our margins there
(2·10^9 and up), so it is neither fresh nor ours to choose on.

``mavtrack eval`` and ``tools/paper_tables.py`` refuse a seed range that reaches into the
training range (:func:`check_eval_seeds`) unless asked explicitly
(``--allow-training-seeds``), and a range that reaches into the test block unless given
``--test-block`` (:func:`check_validation_seeds`).
"""

from __future__ import annotations

TRAIN_SEED_END: int = 10**9
"""Training env seeds lie in ``[0, TRAIN_SEED_END)``."""
VALIDATION_SEED_START: int = 10**9
"""Validation seeds start here; no training run draws them. Choices are made here."""
VALIDATION_SEED_END: int = 2 * 10**9
"""Validation seeds lie in ``[VALIDATION_SEED_START, VALIDATION_SEED_END)``."""
TEST_SEED_START: int = 3 * 10**9
"""The sealed test block starts here: reported once per release, never chosen on."""
TEST_SEED_END: int = 2**32
"""The test block ends at numpy's legacy seed limit (``np.random.seed`` takes < 2^32)."""
EVAL_SEED_START: int = VALIDATION_SEED_START
"""The default first evaluation seed (validation); kept under its old name."""

SELECTION_SEED: int = VALIDATION_SEED_START + 500_000_000
"""First seed of the training-task validation that picks residual checkpoints
(``tools/validate_residual.py``; task k, episode i uses SELECTION_SEED + 1000 k + i)."""
TRAINER_VALIDATION_SEED: int = VALIDATION_SEED_START + 400_000_000
"""First seed of the residual trainers' own validation (``mavtrack.learn.residual_td3``)."""
DEFAULTS_SEED: int = VALIDATION_SEED_START
"""First seed of the test-task validation that chooses ``policies/defaults.toml``
(``tools/choose_defaults.py``): the validation block's default range."""


class SeedRangeError(ValueError):
    """An evaluation seed outside the block its command may use."""


def block_of(seed: int) -> str:
    """``"training"``, ``"validation"``, ``"test"`` or ``"none"`` (the review's gap)."""
    s = int(seed)
    if s < 0:
        raise ValueError(f"seeds are >= 0, got {s}")
    if s < TRAIN_SEED_END:
        return "training"
    if s < VALIDATION_SEED_END:
        return "validation"
    if TEST_SEED_START <= s < TEST_SEED_END:
        return "test"
    return "none"


def is_eval_seed(seed: int) -> bool:
    """True for a seed outside the training range (>= 10^9)."""
    return int(seed) >= VALIDATION_SEED_START


def is_test_seed(seed: int) -> bool:
    """True for a seed of the sealed test block."""
    return TEST_SEED_START <= int(seed) < TEST_SEED_END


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


def _span(first: int, count: int) -> str:
    last = first + count - 1
    return f"{first}" + (f"-{last}" if count > 1 else "")


def check_eval_seeds(first: int, count: int, what: str = "evaluation seed") -> None:
    """Raise :class:`SeedRangeError` unless seeds ``first … first+count-1`` are all >= 10^9."""
    if first < VALIDATION_SEED_START:
        raise SeedRangeError(
            f"{what} {_span(first, count)} is in the training range "
            f"[0, {TRAIN_SEED_END:_}): training draws its env seeds there, so these episodes "
            f"may replay training episodes; use seeds >= {VALIDATION_SEED_START:_} (the "
            "default), or pass --allow-training-seeds to measure on them anyway"
        )


def check_validation_seeds(first: int, count: int, what: str = "evaluation seed") -> None:
    """Raise :class:`SeedRangeError` if seeds ``first … first+count-1`` touch the test block
    or run past numpy's seed limit."""
    last = first + count - 1
    if last >= TEST_SEED_END:
        raise SeedRangeError(
            f"{what} {_span(first, count)} runs past {TEST_SEED_END - 1}, the largest seed "
            "numpy accepts"
        )
    if last >= TEST_SEED_START:
        raise SeedRangeError(
            f"{what} {_span(first, count)} reaches into the sealed test block "
            f"[{TEST_SEED_START:_}, {TEST_SEED_END:_}); choices are made on validation seeds "
            f"[{VALIDATION_SEED_START:_}, {VALIDATION_SEED_END:_}). Pass --test-block to "
            "report on the test block (once per release: tools/report_test.py)"
        )


def sealed_seeds(count: int, offset: int = 0) -> list[int]:
    """``count`` seeds of the sealed test block, from ``TEST_SEED_START + offset``."""
    first = TEST_SEED_START + int(offset)
    if count < 0 or first + count > TEST_SEED_END:
        raise ValueError(f"the test block holds seeds below {TEST_SEED_END}")
    return [first + i for i in range(count)]


__all__ = [
    "DEFAULTS_SEED",
    "EVAL_SEED_START",
    "SELECTION_SEED",
    "TEST_SEED_END",
    "TEST_SEED_START",
    "TRAINER_VALIDATION_SEED",
    "TRAIN_SEED_END",
    "VALIDATION_SEED_END",
    "VALIDATION_SEED_START",
    "SeedRangeError",
    "block_of",
    "check_eval_seeds",
    "check_validation_seeds",
    "is_eval_seed",
    "is_test_seed",
    "sealed_seeds",
    "train_env_seeds",
]
