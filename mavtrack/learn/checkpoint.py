"""Training checkpoints and exported policies on disk: atomic writes, validated loads.

A file is a ``torch.save`` dict with a ``format`` tag and a ``version``; it is read with
``weights_only=True`` (tensors, numbers, strings and containers only, no pickled code).
Writes go to a temporary file in the same folder, are fsynced, then ``os.replace``d over
the old file, so a kill at any moment leaves either the old or the new file, never half.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch

CHECKPOINT_FORMAT = "mavtrack-checkpoint"
POLICY_FORMAT = "mavtrack-policy"
VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint or policy file that is unreadable, corrupt or does not fit."""


def atomic_save(obj: Any, path: str | Path) -> None:
    """``torch.save(obj)`` to ``path`` atomically (temp file + fsync + ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_file(path: str | Path, expect: str | None = None) -> dict[str, Any]:
    """Read a mavtrack file; ``expect`` (a format tag) rejects the other kind.

    Raises :class:`CheckpointError` with the reason for a missing, truncated, foreign or
    newer-version file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path}: empty file, not a mavtrack checkpoint or policy")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for damaged zips and pickles
        first = (str(exc).strip().splitlines() or ["(no message)"])[0][:200]
        raise CheckpointError(
            f"{path}: not a readable mavtrack checkpoint or policy (corrupt or truncated?): "
            f"{type(exc).__name__}: {first}"
        ) from None
    if not isinstance(obj, dict) or obj.get("format") not in (CHECKPOINT_FORMAT, POLICY_FORMAT):
        raise CheckpointError(f"{path}: not a mavtrack checkpoint or policy file")
    if int(obj.get("version", -1)) != VERSION:
        raise CheckpointError(
            f"{path}: file version {obj.get('version')} is not supported (this mavtrack "
            f"reads version {VERSION})"
        )
    if expect is not None and obj["format"] != expect:
        raise CheckpointError(f"{path}: a {obj['format']} file, expected a {expect} file")
    return obj
