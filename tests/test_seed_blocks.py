"""The protocol's tools: defaults chosen on validation seeds, the test-block report's blocks."""

from __future__ import annotations

import importlib.util
import sys
import tomllib
from pathlib import Path

import pytest

from mavtrack.policy import default_policy
from sim.seeds import VALIDATION_SEED_START, block_of

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_defaults_are_chosen_on_validation_seeds_with_a_ci_rule(tmp_path):
    choose = _tool("choose_defaults")
    seeds = [VALIDATION_SEED_START + i for i in range(3)]
    assert {block_of(s) for s in seeds} == {"validation"}
    res = choose.choose(("task2", "task1"), seeds)
    for r in res.values():
        for row in r["candidates"].values():
            assert row["n"] == 3 and row["ci"][0] <= row["mean"] <= row["ci"][1]
        picked = r["pick"]
        if picked != "pursuit":  # a pick needs its CI above zero
            assert r["candidates"][picked]["ci"][0] > 0
    text = choose.render(res, seeds, "abc1234")
    data = tomllib.loads(text)
    assert data["default"] == "pursuit"
    assert set(data["tasks"]) == {t for t, r in res.items() if r["pick"] != "pursuit"}
    (tmp_path / "defaults.toml").write_text(text)
    assert default_policy("task1", tmp_path) == res["task1"]["pick"]
    assert "validation seeds 1000000000" in text and "never on the sealed test block" in text


def test_the_report_writes_only_between_its_markers(tmp_path):
    report = _tool("report_test")
    doc = tmp_path / "doc.md"
    doc.write_text("before\n<!-- BEGIN report_test:x -->\nold\n<!-- END report_test:x -->\nafter\n")
    report.replace_block(doc, "x", "| new |")
    assert doc.read_text() == (
        "before\n<!-- BEGIN report_test:x -->\n| new |\n<!-- END report_test:x -->\nafter\n"
    )
    with pytest.raises(SystemExit, match="markers"):
        report.replace_block(doc, "y", "z")
