"""Where a trained policy came from: the git commit of the code that trained it."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parent.parent
"""The folder above the ``mavtrack`` package: the checkout in an editable install."""


@functools.cache
def source_commit() -> str | None:
    """``git rev-parse HEAD`` of the checkout mavtrack runs from, with ``-dirty`` appended
    when tracked files differ from it; None outside a git checkout (or without git).

    The checkout must be rooted at :data:`SOURCE_ROOT`, so an installed copy in a venv
    that lies inside some other repository does not report that repository's commit.
    """

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(SOURCE_ROOT), *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()

    try:
        top = git("rev-parse", "--show-toplevel")
        if not top or Path(top).resolve() != SOURCE_ROOT:
            return None
        head = git("rev-parse", "HEAD")
        status = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    if len(head) != 40:
        return None
    return f"{head}-dirty" if status else head
