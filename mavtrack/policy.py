"""The policy interface every controller implements, and ``load_policy`` by name or path.

Loading a ``.npz`` policy or a built-in never imports torch; checkpoints need it.

A policy maps a batch of Eq. 4 observations ``(N, 6)`` to actions in [-1, 1]^2 ``(N, 2)``.
Stateful policies (the pursuit baseline) reset at each episode start.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from sim.tracking import ObservationScales

if TYPE_CHECKING:
    from sim.tasks import Task


@runtime_checkable
class Policy(Protocol):
    name: str

    def reset(self, num_envs: int = 1) -> None:
        """Start new episodes in a batch of ``num_envs``."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions for observations ``(N, 6)``."""


class RandomPolicy:
    """Uniform random actions: the floor every policy must clear."""

    name = "random"

    def __init__(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self, num_envs: int = 1) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        n = np.atleast_2d(obs).shape[0]
        return self._rng.uniform(-1.0, 1.0, size=(n, 2)).astype(np.float32)


class HoldPolicy:
    """Zero action: keep the initial heading and speed."""

    name = "hold"

    def reset(self, num_envs: int = 1) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros((np.atleast_2d(obs).shape[0], 2), dtype=np.float32)


BUILTIN_POLICIES = ("pursuit", "random", "hold")
AUTO = "auto"
"""The default ``--policy``: per task, the policy ``policies/defaults.toml`` names."""
DEFAULTS_FILE = "defaults.toml"
POLICIES_ENV = "MAVTRACK_POLICIES"
"""Environment variable naming the folder of shipped policies (default :func:`policies_dir`)."""


def policies_dir() -> Path:
    """The folder of shipped policies: ``$MAVTRACK_POLICIES``; else ``policies/`` at the top
    of the source tree (beside the ``mavtrack`` package: a checkout or an editable install);
    else ``<sys.prefix>/share/mavtrack/policies``, where a wheel installs them
    (``pyproject.toml``'s ``data-files``)."""
    env = os.environ.get(POLICIES_ENV)
    if env:
        return Path(env)
    source = Path(__file__).resolve().parent.parent / "policies"
    installed = Path(sys.prefix) / "share" / "mavtrack" / "policies"
    return installed if not source.is_dir() and installed.is_dir() else source


def shipped_policies(folder: Path | None = None) -> dict[str, Path]:
    """Shipped policies by name (file stem), e.g. ``{"meta-td3": .../meta-td3.npz}``."""
    folder = policies_dir() if folder is None else folder
    if not folder.is_dir():
        return {}
    return {p.stem: p for p in sorted(folder.glob("*.npz"))}


def find_shipped(name: str, folder: Path | None = None) -> Path | None:
    """The shipped policy ``name``: an exact stem, or the one stem starting ``name-``
    (``meta`` finds ``meta-td3.npz``). None if there is none; ValueError if ambiguous."""
    shipped = shipped_policies(folder)
    if name in shipped:
        return shipped[name]
    hits = [s for s in shipped if s.startswith(f"{name}-")]
    if len(hits) > 1:
        raise ValueError(f"policy name {name!r} is ambiguous: {', '.join(hits)}")
    return shipped[hits[0]] if hits else None


def default_policies(folder: Path | None = None) -> tuple[str, dict[str, str]]:
    """``defaults.toml`` in the shipped-policies folder: its ``default`` and its ``[tasks]``
    table (task -> policy name); ``("pursuit", {})`` when there is no such file.

    Raises ValueError for a file that cannot be read or has the wrong shape.
    """
    import tomllib

    path = (policies_dir() if folder is None else folder) / DEFAULTS_FILE
    if not path.is_file():
        return "pursuit", {}
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the default policies: {exc}") from None
    tasks, default = data.get("tasks", {}), data.get("default", "pursuit")
    if (
        not isinstance(tasks, dict)
        or not isinstance(default, str)
        or not all(isinstance(v, str) for v in tasks.values())
    ):
        raise ValueError(f"{path}: want default = NAME and a [tasks] table of TASK = NAME")
    return default, dict(tasks)


def firmware_overrides(folder: Path | None = None) -> dict[str, dict[str, str]]:
    """``defaults.toml``'s ``[firmware.AUTOPILOT]`` tables: per autopilot, the tasks where
    ``--policy auto`` flies another policy on the firmware vehicle model (``mavtrack fly
    --sim``, the default model) than ``[tasks]`` names for the env; ``{}`` without any."""
    import tomllib

    path = (policies_dir() if folder is None else folder) / DEFAULTS_FILE
    if not path.is_file():
        return {}
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8")).get("firmware", {})
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the default policies: {exc}") from None
    if not isinstance(data, dict) or not all(
        isinstance(t, dict) and all(isinstance(v, str) for v in t.values())
        for t in data.values()
    ):
        raise ValueError(f"{path}: want [firmware.AUTOPILOT] tables of TASK = NAME")
    return {autopilot: dict(table) for autopilot, table in data.items()}


def default_policy(
    task: str | None, folder: Path | None = None, firmware: str | None = None
) -> str:
    """The policy ``--policy auto`` flies on ``task`` (a task name; None: unknown, as on a
    real vehicle): the ``[tasks]`` entry of ``defaults.toml`` in the shipped-policies
    folder, else its ``default``, else ``pursuit``. ``firmware`` (an autopilot, for a
    ``mavtrack fly --sim`` flight on the firmware vehicle model) applies that autopilot's
    ``[firmware.AUTOPILOT]`` overrides first.

    A learned policy is listed there only for the tasks where it beats pursuit on
    validation seeds (``tools/choose_defaults.py``), and on the firmware model only where
    it does not lose more than pursuit there (``tools/sim_gap.py``).
    """
    default, tasks = default_policies(folder)
    if task is None:
        return default
    if firmware is not None:
        name = firmware_overrides(folder).get(firmware, {}).get(task)
        if name is not None:
            return name
    name = tasks.get(task)
    return name if name is not None else default


def policy_scales(policy: Policy) -> ObservationScales:
    """The observation scales and UAV limits ``policy`` expects (Eqs. 4-5).

    A policy loaded from a ``policy.npz`` (or the pursuit baseline) carries its own
    ``scales``; the others (random, hold, torch files) get the defaults the env uses. A
    controller normalises its observations and scales actions with these, exactly as in
    training.
    """
    scales = getattr(policy, "scales", None)
    return scales if isinstance(scales, ObservationScales) else ObservationScales()


def load_policy(spec: str, seed: int | None = None, task: Task | None = None) -> Policy:
    """A policy from a built-in name, a shipped policy's name, or a file.

    - ``pursuit``, ``random``, ``hold``: the built-ins; pursuit takes ``task``'s UAV limits
      (a task file may set its own ``[uav_limits]``), or the paper's without a task;
    - a path to a ``.npz`` policy (:mod:`mavtrack.npz_policy`; torch is not imported), or
      to a residual policy ``.npz`` (:mod:`mavtrack.residual`, also torch-free);
    - a path to a training checkpoint or ``policy.pt`` (needs torch); ``FILE#K`` picks
      member K of a stacked ``--num-seeds`` run (default 0);
    - a name in :func:`policies_dir` (``meta`` or ``meta-td3`` for ``meta-td3.npz``);
    - ``auto``: :func:`default_policy` for an unknown task (callers that know the task
      resolve ``auto`` with :func:`default_policy` first).

    Raises ValueError with the reason (unknown name, corrupt or mismatched file).
    """
    if spec == AUTO:
        spec = default_policy(None)
    if spec == "pursuit":
        from mavtrack.pursuit import PursuitPolicy

        return PursuitPolicy() if task is None else PursuitPolicy.for_task(task)
    if spec == "random":
        return RandomPolicy(seed)
    if spec == "hold":
        return HoldPolicy()
    path_str, member = split_member(spec)
    path = Path(path_str)
    if not path.exists():
        bare = member is None and "/" not in spec and os.sep not in spec
        shipped = find_shipped(spec) if bare else None
        if shipped is None:
            folder, names = policies_dir(), sorted(shipped_policies())
            where = f"{', '.join(names)} in {folder}" if names else f"none found in {folder}"
            raise ValueError(
                f"unknown policy {spec!r}: not a built-in ({', '.join(BUILTIN_POLICIES)}), "
                f"no such file, and not a shipped policy ({where})"
            )
        path = shipped
    if path.suffix == ".npz":
        from mavtrack.residual import is_residual_file, load_residual

        if is_residual_file(path):
            return load_residual(path)
        from mavtrack.npz_policy import load_npz_policy

        pol = load_npz_policy(path)
        held = pol.meta.get("member")
        if member is not None and member != (held or 0):
            raise ValueError(
                f"{path}: a policy.npz holds one actor (member {held or 0}), not member {member}"
            )
        return pol
    from mavtrack.extras import require_extra

    require_extra("train", f"the torch policy file {path}", ("torch",))
    from mavtrack.learn.export import policy_from_file

    return policy_from_file(path, member)


def split_member(spec: str) -> tuple[str, int | None]:
    """``"FILE#K"`` -> ``("FILE", K)``; anything else (or a file that exists under the
    whole name) -> ``(spec, None)``."""
    head, sep, k = spec.rpartition("#")
    if not sep or Path(spec).exists() or not k.isdigit():
        return spec, None
    return head, int(k)
