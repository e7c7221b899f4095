"""Rerun ``.rrd`` recordings of evaluation rollouts and flights, and reading them back.

- :mod:`.layout`: entity paths, styling, blueprints (one tab per episode + an overview).
- :mod:`.rollouts`: ``record_eval`` / ``record_rollout`` (columnar, for ``mavtrack eval``).
- :mod:`.flight`: :class:`FlightRecorder`, step by step (for ``mavtrack fly``).
- :mod:`.readback`: entities, blueprint views and per-episode metrics read from a file.
- :mod:`.query`: rerun's view-contents query rules.
"""

from __future__ import annotations

from mavtrack.recording.flight import FlightRecorder
from mavtrack.recording.rollouts import record_eval, record_rollout

__all__ = ["FlightRecorder", "record_eval", "record_rollout"]
