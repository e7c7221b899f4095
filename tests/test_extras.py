"""A command that needs a missing extra says which one to install, in one line.

The extras' modules are blocked in a fresh interpreter (``sys.modules[name] = None``:
``import name`` then fails as if it were not installed), and each command is run there
through ``mavtrack.cli.main``. tests/test_core_install.py runs the same commands in a
venv that really has no extras.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mavtrack.extras import EXTRA_MODULES, MissingExtraError, extra_of, missing_module

pytestmark = pytest.mark.timeout(90)

SCRIPT = """
import contextlib, io, json, sys
blocked, runs = json.loads(sys.argv[1])
for name in blocked:
    sys.modules[name] = None
from mavtrack.cli import main
results = []
for argv in runs:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    results.append({"argv": argv, "code": code, "stderr": err.getvalue()})
print(json.dumps(results))
"""


def run_blocked(blocked: list[str], runs: list[list[str]]) -> list[dict]:
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, json.dumps([blocked, runs])],
        capture_output=True,
        text=True,
        timeout=80,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def line(what: str, extra: str) -> str:
    return f"{what} needs the '{extra}' extra: pip install 'mavtrack[{extra}]'\n"


def test_each_command_names_the_extra_it_needs(tmp_path):
    rrd = tmp_path / "a.rrd"
    rrd.write_bytes(b"")
    pt = tmp_path / "policy.pt"
    pt.write_bytes(b"")
    cases = [
        (["train", "--episodes", "1"], line("mavtrack train", "train")),
        (["eval", "--episodes", "1"], line("mavtrack eval", "train")),
        (["export", str(pt), str(tmp_path / "p.npz")], line("mavtrack export", "train")),
        (["experiment", "run", "tiny", "--out", str(tmp_path / "x")],
         line("mavtrack experiment run", "train")),
        (["experiment", "report", str(tmp_path), "--figures", str(tmp_path / "f")],
         line("mavtrack experiment report --figures", "all")),
        (["replay", str(rrd), "--summary"], line("mavtrack replay", "record")),
        # before any flight: no simulator is started, nothing is sent
        (["fly", "--sim", "--record", str(tmp_path / "f.rrd")],
         line("mavtrack fly --record", "record")),
        (["fly", "--sim", "--spawn"], line("mavtrack fly --spawn", "record")),
        (["fly", "--sim", "--policy", str(pt)],
         line(f"the torch policy file {pt}", "train")),
    ]  # fmt: skip
    results = run_blocked(list(EXTRA_MODULES["all"]), [argv for argv, _ in cases])
    for (argv, want), got in zip(cases, results, strict=True):
        assert got["code"] == 2, (argv, got)
        assert got["stderr"] == want, argv  # one line: no traceback


def test_eval_with_gymnasium_but_no_rerun_asks_for_record_only(tmp_path):
    """eval itself runs (gymnasium is there); only its --record needs the extra."""
    results = run_blocked(
        ["rerun"], [["eval", "--episodes", "1", "--record", str(tmp_path / "e.rrd")]]
    )
    assert results[0]["code"] == 2
    assert results[0]["stderr"] == line("mavtrack eval --record", "record")
    assert not (tmp_path / "e.rrd").exists()


def test_an_unchecked_path_still_gets_one_line():
    """The safety net in ``main``: a ModuleNotFoundError of an extra's module that no
    command checked up front is reported the same way; any other one is a real error."""
    script = """
import sys
sys.modules["torch"] = None
import mavtrack.cli.tasks_cmd as tasks_cmd
from mavtrack.cli import main
def needs_torch(args):
    import torch  # noqa: F401
def broken(args):
    import no_such_module_xyz  # noqa: F401
tasks_cmd.run = needs_torch if sys.argv[1] == "torch" else broken
sys.exit(main(["tasks"]))
"""
    run = [sys.executable, "-c", script]
    out = subprocess.run([*run, "torch"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr == line("mavtrack tasks", "train")
    out = subprocess.run([*run, "other"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and "Traceback" in out.stderr  # a bug stays a bug


def test_the_extras_map():
    assert extra_of("torch.nn") == "train" and extra_of("gymnasium") == "train"
    assert extra_of("rerun.blueprint") == "record" and extra_of("matplotlib") == "results"
    assert extra_of("numpy") is None
    assert missing_module("record") is None  # this venv has everything
    assert missing_module("train", ("no_such_module_xyz",)) == "no_such_module_xyz"
    err = MissingExtraError("mavtrack train", "train", "torch")
    assert isinstance(err, ImportError) and err.name == "torch"
