"""``--set KEY=VALUE``: one typed parser for mavtrack train and both residual trainers."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from mavtrack.learn.config import MetaTD3Config, parse_overrides
from mavtrack.learn.residual_es import ESConfig
from mavtrack.learn.residual_td3 import ResidualConfig

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def tool(name: str):
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_values_take_the_fields_types():
    got = parse_overrides(
        ResidualConfig,
        ["hidden=64,64", "gate_m=(50, 400)", "actor_lr=1e-4", "batch_size=128",
         "init=none", "tasks=train-1,wide", "feature-set=eq4"],
    )  # fmt: skip
    assert got == {
        "hidden": (64, 64), "gate_m": (50.0, 400.0), "actor_lr": 1e-4, "batch_size": 128,
        "init": None, "tasks": ("train-1", "wide"), "feature_set": "eq4",
    }  # fmt: skip
    assert isinstance(got["gate_m"][0], float) and isinstance(got["batch_size"], int)
    assert parse_overrides(ESConfig, ["widen_to=runs/w.npz", "sigma=0.05"]) == {
        "widen_to": "runs/w.npz",
        "sigma": 0.05,
    }
    meta = parse_overrides(MetaTD3Config, ["meta_reduce=mean", "bf16=off", "compile=yes"])
    assert meta == {"meta_reduce": "mean", "bf16": False, "compile": True}


@pytest.mark.parametrize(
    "pair, message",
    [
        ("batch_size", "--set wants KEY=VALUE"),
        ("no_such=1", "unknown option 'no_such'"),
        ("batch_size=1.5", "--set batch_size: invalid literal"),
        ("scale=0.1", "--set scale: expected 2 comma-separated values"),
        ("hidden=none", "--set hidden: invalid literal"),  # not optional
    ],
)
def test_bad_pairs_say_why(pair, message):
    with pytest.raises(ValueError, match=message):
        parse_overrides(ResidualConfig, [pair])


@pytest.mark.parametrize("name", ["train_residual", "train_residual_es"])
def test_both_residual_trainers_use_it(name, tmp_path, capsys):
    """A bad ``--set`` is a usage error before any training starts."""
    main = tool(name).main
    with pytest.raises(SystemExit) as exc:
        main(["--out", str(tmp_path / "r"), "--set", "hidden=wide"])
    assert exc.value.code == 2
    assert "--set hidden: invalid literal for int() with base 10: 'wide'" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
