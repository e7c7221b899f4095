"""What this machine offers the trainer: AMX-BF16 and free cores (docs/performance.md).

``mavtrack train`` turns bf16 on where the CPU has AMX-BF16 (bf16 matmuls there run at
several times the fp32 rate) and picks its torch thread count from the cores that are
free when it starts; it prints both choices.
"""

from __future__ import annotations

import os
import platform
import sys
from functools import cache

VECTOR_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16")
"""The CPU flags that decide the numerics (printed by ``python -m mavtrack.learn.machine``)."""


@cache
def cpu_info() -> tuple[str, frozenset[str]]:
    """The CPU's model name and its flag set (Linux /proc/cpuinfo; elsewhere the platform's
    processor string and no flags)."""
    model, flags = "", frozenset()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name" and not model:
                    model = value.strip()
                elif key == "flags" and not flags:
                    flags = frozenset(value.split())
                if model and flags:
                    break
    except OSError:
        pass
    return model or platform.processor() or "unknown CPU", flags


def has_amx_bf16() -> bool:
    """True if the CPU has AMX-BF16 (Linux: the ``amx_bf16`` flag in /proc/cpuinfo).

    ``torch.backends.cpu.get_cpu_capability()`` names the vector ISA only ("AVX512"),
    not AMX, so the kernel's flag list is read; elsewhere (no /proc) this is False.
    Without AMX (an AVX2-only AMD, or AVX-512 without AMX) bf16 stays off: there torch
    emulates or widens bf16 and it is no faster than fp32, often many times slower.
    """
    return "amx_bf16" in cpu_info()[1]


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


def pick_threads(members: int, free: float | None = None) -> int:
    """torch intra-op threads for an update of ``members`` stacked agents.

    One thread for a single agent, in bf16 or fp32 (docs/performance.md): its 256-row
    products barely scale to a second thread (AMD EPYC, fp32, idle: 89 updates/s at one
    thread, 100 at two, for 1.6 times the CPU), and a second thread that waits on a busy
    core collapses the run (the same CPU under load: 85 s at one thread, 155 s at two, for
    ``mavtrack train --algo td3 --episodes 20``). Stacked agents take every free core,
    rounded down, and one whenever less than a second core is free. The dtype does not
    enter the rule. ``free`` defaults to :func:`free_cores` now.
    """
    if members == 1:
        return 1
    free = free_cores() if free is None else free
    return max(1, min(usable_cores(), int(free + 0.25)))


def describe() -> dict[str, object]:
    """The machine and the numerics the trainer picks on it (CI prints this first)."""
    model, flags = cpu_info()
    out: dict[str, object] = {
        "cpu": model,
        "flags": [f for f in VECTOR_FLAGS if f in flags],
        "cores": usable_cores(),
        "numerics": "bf16 (AMX-BF16 found)" if has_amx_bf16() else "fp32 (no AMX-BF16)",
        "threads_single_agent": pick_threads(1, float(usable_cores())),
        "threads_five_stacked": pick_threads(5, float(usable_cores())),
    }
    try:
        import numpy as np

        out["numpy_simd"] = list(np.__config__.CONFIG["SIMD Extensions"]["found"])
    except (ImportError, KeyError, TypeError):  # numpy's config layout varies by release
        pass
    try:
        from threadpoolctl import threadpool_info

        out["blas"] = [f"{i['internal_api']} {i.get('architecture') or ''} x{i['num_threads']}"
                       for i in threadpool_info()]
    except ImportError:
        pass
    if "torch" in sys.modules or _importable("torch"):
        import torch

        out["torch"] = f"{torch.__version__}, {torch.backends.cpu.get_cpu_capability()}"
    return out


def _importable(name: str) -> bool:
    from importlib.util import find_spec

    return find_spec(name) is not None


if __name__ == "__main__":
    for key, value in describe().items():
        text = ", ".join(map(str, value)) if isinstance(value, list) else value
        print(f"{key:>22}: {text}")
