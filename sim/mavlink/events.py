"""Counted, rate-limited event logging: every anomaly is counted and logged, and a flood
of them (a fuzzer, a broken client) cannot flood the log."""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable

log = logging.getLogger("mavtrack.sim")


class EventLog:
    """Counts events by kind and logs each kind at most once per ``interval_s`` of wall time."""

    def __init__(
        self,
        logger: logging.Logger = log,
        interval_s: float = 1.0,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        self.counts: Counter[str] = Counter()
        self.logger = logger
        self.interval_s = interval_s
        self._wall = wall
        self._last_logged: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()

    def note(self, kind: str, detail: str = "", level: int = logging.WARNING) -> None:
        """Count one ``kind`` event and log it unless that kind was logged very recently."""
        self.counts[kind] += 1
        now = self._wall()
        last = self._last_logged.get(kind)
        if last is not None and now - last < self.interval_s:
            self._suppressed[kind] += 1
            return
        self._last_logged[kind] = now
        extra = self._suppressed.pop(kind, 0)
        more = f" (+{extra} more since last report)" if extra else ""
        self.logger.log(level, "%s: %s%s", kind, detail, more)

    def count(self, kind: str, n: int = 1) -> None:
        """Count without logging (routine traffic)."""
        self.counts[kind] += n
