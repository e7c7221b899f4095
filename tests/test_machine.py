"""What the trainer picks on the CPU it finds (mavtrack.learn.machine, docs/performance.md)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from mavtrack.learn import config as config_mod
from mavtrack.learn import machine

AVX2_ONLY = ("AMD EPYC 7B13", frozenset({"avx2", "fma"}))
AVX512_NO_AMX = ("AMD EPYC", frozenset({"avx2", "avx512f", "avx512_bf16"}))
AMX = ("Intel Xeon", frozenset({"avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16"}))


@pytest.mark.parametrize(("cpu", "bf16"), [(AVX2_ONLY, False), (AVX512_NO_AMX, False), (AMX, True)])
def test_bf16_is_chosen_only_where_amx_bf16_is_found(monkeypatch, cpu, bf16) -> None:
    """Without AMX (an AVX2-only AMD, or AVX-512 without AMX) torch runs bf16 emulated or
    widened, no faster than fp32 and often many times slower: the default stays fp32."""
    monkeypatch.setattr(machine, "cpu_info", lambda: cpu)
    assert machine.has_amx_bf16() is bf16
    assert config_mod.TD3Config().bf16 is bf16
    assert config_mod.TD3Config(bf16=False).bf16 is False  # --no-bf16 always wins
    assert machine.describe()["numerics"].startswith("bf16" if bf16 else "fp32")


def test_one_thread_for_a_single_agent_every_free_core_for_stacked_ones() -> None:
    cores = machine.usable_cores()
    assert machine.pick_threads(1, free=float(cores)) == 1
    assert machine.pick_threads(5, free=float(cores)) == cores
    assert machine.pick_threads(5, free=0.5) == 1  # a busy machine: one thread


def test_ci_prints_the_machine_and_its_numerics() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "mavtrack.learn.machine"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    for key in ("cpu:", "flags:", "numerics:", "threads_single_agent: 1"):
        assert key in out, out
