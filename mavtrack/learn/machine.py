"""What this machine offers the trainer: AMX-BF16 and free cores (docs/performance.md).

``mavtrack train`` turns bf16 on where the CPU has AMX-BF16 (bf16 matmuls there run at
several times the fp32 rate) and picks its torch thread count from the cores that are
free when it starts; it prints both choices.
"""

from __future__ import annotations

import os
from functools import cache


@cache
def has_amx_bf16() -> bool:
    """True if the CPU has AMX-BF16 (Linux: the ``amx_bf16`` flag in /proc/cpuinfo).

    ``torch.backends.cpu.get_cpu_capability()`` names the vector ISA only ("AVX512"),
    not AMX, so the kernel's flag list is read; elsewhere (no /proc) this is False.
    """
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return "amx_bf16" in line.split()
    except OSError:
        pass
    return False


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask, else ``os.cpu_count()``)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def free_cores() -> float:
    """Usable cores minus the 1-minute load average (the other processes' demand)."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        load = 0.0
    return max(0.0, usable_cores() - load)


def pick_threads(members: int, bf16: bool, free: float | None = None) -> int:
    """torch intra-op threads for an update of ``members`` stacked agents.

    One thread for a single bf16 agent (its 256-row bf16 products do not scale to two
    threads, measured in docs/performance.md) and whenever less than a second core is
    free (a second thread then waits on busy cores: 2-thread updates collapsed to a
    tenth of their speed under load). Otherwise every free core, rounded down.
    ``free`` defaults to :func:`free_cores` now.
    """
    if members == 1 and bf16:
        return 1
    free = free_cores() if free is None else free
    return max(1, min(usable_cores(), int(free + 0.25)))
