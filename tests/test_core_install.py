"""A companion computer's install: the core dependencies alone, and it flies.

A fresh venv (``--without-pip``: the running pip installs into it with ``--python``, which
saves bootstrapping a pip) gets ``pip install`` of a copy of the project (its wheel built
by this environment's setuptools where it can, saving pip's build venv), no extras, with
the core dependencies (and theirs) pinned to the versions this environment runs, so pip
finds them in its cache or the index and resolves nothing new. There torch, gymnasium and
rerun-sdk are not installed; the shipped policies come with the wheel
(``<venv>/share/mavtrack/policies``), ``mavtrack fly --sim --policy residual-es --steps
50`` flies (the sim child too is the core install), and ``mavtrack train`` and
``fly --record`` say in one line which extra they need. The venv's installed size is
printed (docs/fly.md quotes a plain ``pip install``, pip and bytecode included).

Needs the package index (CI: PyPI) or pip's cache: 25-40 s on a loaded 2-core machine,
about half of it pip, half the flight (a ``fly --sim`` start and takeoff take ~8 s).
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
import venv
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(300)

REPO = Path(__file__).resolve().parent.parent
ABSENT_MODULES = ("torch", "gymnasium", "rerun", "matplotlib", "ray")
ABSENT_DISTS = ("torch", "gymnasium", "rerun-sdk", "matplotlib", "ray")

CHECK = """
import importlib.metadata as md, importlib.util as u, json, sys, mavtrack
from mavtrack.policy import policies_dir, shipped_policies
print(json.dumps({
    "modules": [m for m in sys.argv[1:] if u.find_spec(m) is not None],
    "dists": sorted(d.metadata["Name"].lower() for d in md.distributions()),
    "mavtrack": mavtrack.__file__,
    "policies": str(policies_dir()),
    "shipped": sorted(shipped_policies()),
}))
"""


def _env() -> dict[str, str]:
    """This environment minus what would leak the test's own packages or policies."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "MAVTRACK_POLICIES")
    }
    env |= {
        "PIP_DISABLE_PIP_VERSION_CHECK": "1",
        "PIP_NO_INPUT": "1",
        "PIP_ROOT_USER_ACTION": "ignore",
        "PIP_USER": "0",
    }
    return env


def _name(requirement: str) -> str:
    return re.split(r"[\s\[<>=!~;(@]", requirement.strip(), maxsplit=1)[0].lower()


def _pins(path: Path) -> Path:
    """A constraints file: the core dependencies (pyproject.toml) and theirs, each at the
    version this environment runs."""
    todo = [_name(r) for r in tomllib.loads((REPO / "pyproject.toml").read_text())[
        "project"]["dependencies"]]  # fmt: skip
    pins: dict[str, str] = {}
    while todo:
        name = todo.pop()
        if name in pins:
            continue
        try:
            dist = importlib.metadata.distribution(name)
        except importlib.metadata.PackageNotFoundError:
            continue  # pip resolves it unpinned
        pins[name] = dist.version
        todo += [_name(r) for r in dist.requires or [] if "extra ==" not in r]
    path.write_text("".join(f"{n}=={v}\n" for n, v in sorted(pins.items())))
    return path


def _copy_project(dest: Path) -> Path:
    """What the wheel is built from (pip builds a local folder in place: not the repo)."""
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc")
    for name in ("mavtrack", "sim", "policies"):
        shutil.copytree(REPO / name, dest / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, dest / name)
    return dest


def _can_build_here() -> bool:
    """Whether this environment's setuptools builds the wheel alone (pyproject.toml wants
    setuptools >= 68 and wheel; from 70.1 setuptools has bdist_wheel itself)."""
    try:
        version = importlib.metadata.version("setuptools")
    except importlib.metadata.PackageNotFoundError:
        return False
    major, minor = (int(x) for x in re.findall(r"\d+", version)[:2])
    has_wheel = importlib.util.find_spec("wheel") is not None
    return (major, minor) >= (70, 1) or ((major, minor) >= (68, 0) and has_wheel)


def _size_mb(root: Path) -> float:
    total = 0
    for dirpath, _, files in os.walk(root):
        for f in files:
            total += os.lstat(os.path.join(dirpath, f)).st_size
    return total / 1e6


def test_the_core_install_flies_without_torch_gymnasium_or_rerun(tmp_path, capsys):
    pip_version = tuple(int(x) for x in re.findall(r"\d+", importlib.metadata.version("pip"))[:2])
    assert pip_version >= (22, 3), "pip --python needs pip 22.3 (tools/install.sh upgrades it)"
    env = _env()
    t0 = time.monotonic()
    root = tmp_path / "core"
    venv.EnvBuilder(with_pip=False, symlinks=os.name != "nt").create(root)
    python = root / "bin" / "python"
    src = _copy_project(tmp_path / "src")
    pip = [sys.executable, "-m", "pip"]
    if _can_build_here():  # the wheel from this environment's setuptools: no build venv
        built = subprocess.run(
            [*pip, "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp_path / "w"),
             str(src)],
            capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120,
        )  # fmt: skip
        assert built.returncode == 0, built.stderr[-3000:]
        src = next((tmp_path / "w").glob("mavtrack-*.whl"))
    install = subprocess.run(
        [*pip, "--python", str(python), "install", "--no-compile", "-q",
         "-c", str(_pins(tmp_path / "pins.txt")), str(src)],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=240,
    )  # fmt: skip
    assert install.returncode == 0, install.stdout[-3000:] + install.stderr[-3000:]
    t_install = time.monotonic() - t0

    where = tmp_path / "companion"  # an empty cwd: the shipped policies come with the wheel
    where.mkdir()
    check = subprocess.run(
        [str(python), "-c", CHECK, *ABSENT_MODULES],
        capture_output=True,
        text=True,
        env=env,
        cwd=where,
    )
    assert check.returncode == 0, check.stderr
    found = json.loads(check.stdout)
    assert found["modules"] == []
    assert [d for d in ABSENT_DISTS if d in found["dists"]] == []
    assert {"numpy", "pymavlink", "rich", "mavtrack"} <= set(found["dists"])
    assert Path(found["mavtrack"]).is_relative_to(root)  # the installed copy, not the repo
    assert Path(found["policies"]).is_relative_to(root), found["policies"]
    assert found["shipped"] == sorted(p.stem for p in (REPO / "policies").glob("*.npz"))

    mavtrack = str(root / "bin" / "mavtrack")
    t0 = time.monotonic()
    fly = subprocess.run(
        [mavtrack, "fly", "--sim", "--policy", "residual-es", "--steps", "50",
         "--json", "-q"],
        capture_output=True, text=True, env=env, cwd=where, timeout=120,
    )  # fmt: skip
    assert fly.returncode == 0, fly.stderr
    t_fly = time.monotonic() - t0
    flight = json.loads(fly.stdout)
    assert flight["policy"].startswith("residual")
    assert flight["flights"][0]["reason"] == "completed 50 steps"
    assert flight["flights"][0]["steps"] == 50

    # `mavtrack train` builds the whole parser (every subcommand, as --help does) first
    for argv, want in (
        (["train"], "mavtrack train needs the 'train' extra: pip install 'mavtrack[train]'\n"),
        (["fly", "--sim", "--record", "f.rrd"],
         "mavtrack fly --record needs the 'record' extra: pip install 'mavtrack[record]'\n"),
    ):  # fmt: skip
        out = subprocess.run(
            [mavtrack, *argv], capture_output=True, text=True, env=env, cwd=where, timeout=60
        )
        assert (out.returncode, out.stderr) == (2, want), argv
    with capsys.disabled():
        print(
            f"\ncore-only venv: {_size_mb(root):.0f} MB installed (without bytecode of the "
            f"modules not run), {len(found['dists'])} distributions: {', '.join(found['dists'])};"
            f" venv + pip install {t_install:.1f} s, the 50-step flight {t_fly:.1f} s"
        )
