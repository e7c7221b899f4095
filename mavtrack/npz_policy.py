"""Policies without torch: the ``policy.npz`` file format and a numpy actor that flies it.

A ``policy.npz`` (docs/policies.md) is a numpy ``.npz`` archive holding the actor pi_phi
of one trained agent (§4.1: 6 x 256 x 256 x 2, ReLU, tanh output) and a ``meta`` JSON
string: the format name and version, hidden sizes, the observation scales of Eq. 4 and
the UAV limits that scale the action (Eq. 5), the decision period, and where the actor
came from (algorithm, tasks, episodes, seed, member, git commit, optional eval metrics).

This module imports numpy and :mod:`sim` only. :func:`load_npz_policy` validates the
whole file and raises :class:`PolicyFileError` (a ValueError) naming the file and the
field on anything that does not fit, so a controller never flies a damaged policy.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import zipfile
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from sim.dynamics import Limits
from sim.tracking import ACT_DIM, OBS_DIM, ObservationScales, scale_action

NPZ_FORMAT = "mavtrack-policy-npz"
NPZ_VERSION = 1
META_KEY = "meta"
REQUIRED_META: tuple[str, ...] = (
    "format",
    "version",
    "obs_dim",
    "act_dim",
    "hidden",
    "activation",
    "output",
    "observation_scales",
    "limits",
    "algo",
    "tasks",
    "episodes",
    "seed",
    "member",
    "commit",
)
"""Keys every file's metadata has (a value may be null where the source did not know it)."""


class PolicyFileError(ValueError):
    """A policy file that is unreadable, corrupt or does not fit this format."""


def scales_to_dict(scales: ObservationScales) -> tuple[dict[str, float], dict[str, float]]:
    """``(observation_scales, limits)`` of the metadata."""
    obs = {"position_m": float(scales.position_m), "d_max_m": float(scales.d_max_m)}
    lim = {f.name: float(getattr(scales.limits, f.name)) for f in fields(Limits)}
    return obs, lim


def _scales_from_meta(path: Path, meta: dict[str, Any]) -> ObservationScales:
    obs, lim = meta["observation_scales"], meta["limits"]
    for field_name, d, keys in (
        ("observation_scales", obs, ("position_m", "d_max_m")),
        ("limits", lim, tuple(f.name for f in fields(Limits))),
    ):
        if not isinstance(d, dict) or set(d) != set(keys):
            raise PolicyFileError(f"{path}: meta.{field_name} must hold exactly {', '.join(keys)}")
        for k in keys:
            v = d[k]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise PolicyFileError(f"{path}: meta.{field_name}.{k} is not a finite number")
    if obs["position_m"] <= 0 or obs["d_max_m"] <= 0:
        raise PolicyFileError(f"{path}: meta.observation_scales must be positive")
    try:
        limits = Limits(**{k: float(v) for k, v in lim.items()})
    except ValueError as exc:
        raise PolicyFileError(f"{path}: meta.limits: {exc}") from None
    return ObservationScales(float(obs["position_m"]), float(obs["d_max_m"]), limits)


def layer_names(n_layers: int) -> list[str]:
    """Array names ``layers.K.weight`` / ``layers.K.bias`` in layer order (torch's names)."""
    return [f"layers.{k}.{p}" for k in range(n_layers) for p in ("weight", "bias")]


def _check_layers(
    path: Path | str, hidden: Sequence[int], arrays: dict[str, np.ndarray]
) -> list[tuple[np.ndarray, np.ndarray]]:
    sizes = (OBS_DIM, *hidden, ACT_DIM)
    n = len(sizes) - 1
    expected = layer_names(n)
    missing = [k for k in expected if k not in arrays]
    if missing:
        raise PolicyFileError(f"{path}: missing weight array(s) {', '.join(missing)}")
    extra = sorted(set(arrays) - set(expected))
    if extra:
        raise PolicyFileError(
            f"{path}: unexpected array(s) {', '.join(extra)} for hidden sizes {list(hidden)}"
        )
    layers = []
    for k in range(n):
        w, b = arrays[f"layers.{k}.weight"], arrays[f"layers.{k}.bias"]
        for name, a, shape in (
            (f"layers.{k}.weight", w, (sizes[k], sizes[k + 1])),
            (f"layers.{k}.bias", b, (sizes[k + 1],)),
        ):
            if a.shape != shape:
                raise PolicyFileError(
                    f"{path}: {name} has shape {a.shape}, expected {shape} for hidden sizes "
                    f"{list(hidden)}"
                )
            if not np.issubdtype(a.dtype, np.floating):
                raise PolicyFileError(f"{path}: {name} has dtype {a.dtype}, expected float")
            if not np.isfinite(a).all():
                raise PolicyFileError(f"{path}: {name} holds NaN or infinite weights")
        layers.append((w.astype(np.float32), b.astype(np.float32)))
    return layers


def _check_meta(path: Path, meta: Any) -> dict[str, Any]:
    if not isinstance(meta, dict):
        raise PolicyFileError(f"{path}: meta is not a JSON object")
    if meta.get("format") != NPZ_FORMAT:
        raise PolicyFileError(
            f"{path}: meta.format is {meta.get('format')!r}, expected {NPZ_FORMAT!r}"
        )
    if meta.get("version") != NPZ_VERSION:
        raise PolicyFileError(
            f"{path}: meta.version {meta.get('version')!r} is not supported (this mavtrack "
            f"reads version {NPZ_VERSION})"
        )
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise PolicyFileError(f"{path}: meta lacks {', '.join(missing)}")
    if meta["obs_dim"] != OBS_DIM or meta["act_dim"] != ACT_DIM:
        raise PolicyFileError(
            f"{path}: meta.obs_dim/act_dim are {meta['obs_dim']}/{meta['act_dim']}, this "
            f"mavtrack uses {OBS_DIM}/{ACT_DIM} (Eqs. 4-5)"
        )
    hidden = meta["hidden"]
    if (
        not isinstance(hidden, list)
        or not hidden
        or not all(isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in hidden)
    ):
        raise PolicyFileError(f"{path}: meta.hidden must be a list of positive ints")
    if meta["activation"] != "relu" or meta["output"] != "tanh":
        raise PolicyFileError(
            f"{path}: meta.activation/output are {meta['activation']!r}/{meta['output']!r}, "
            "only relu/tanh is supported"
        )
    if not isinstance(meta["tasks"], list) or not all(isinstance(t, str) for t in meta["tasks"]):
        raise PolicyFileError(f"{path}: meta.tasks must be a list of task names")
    if "metrics" in meta and meta["metrics"] is not None and not isinstance(meta["metrics"], dict):
        raise PolicyFileError(f"{path}: meta.metrics must be an object")
    return meta


class NumpyActorPolicy:
    """The deterministic actor pi_phi of a ``policy.npz`` as a :class:`mavtrack.policy.Policy`.

    ``act`` computes ``tanh(relu(relu(s W1 + b1) W2 + b2) W3 + b3)`` in float32, the
    forward pass of :class:`mavtrack.learn.nets.Actor`.

    :ivar scales: the observation normalisation (Eq. 4) and UAV limits (Eq. 5 action
        scaling, dt) the actor was trained with.
    :ivar meta: the file's metadata.
    """

    def __init__(
        self,
        layers: Sequence[tuple[np.ndarray, np.ndarray]],
        scales: ObservationScales,
        meta: dict[str, Any],
        name: str = "npz",
    ) -> None:
        self.layers = [(np.asarray(w, np.float32), np.asarray(b, np.float32)) for w, b in layers]
        self.scales = scales
        self.meta = meta
        self.name = name

    def reset(self, num_envs: int = 1) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(np.asarray(obs, dtype=np.float32))
        if x.ndim != 2 or x.shape[1] != OBS_DIM:
            raise ValueError(f"observations must be shaped (N, {OBS_DIM}), got {x.shape}")
        last = len(self.layers) - 1
        for k, (w, b) in enumerate(self.layers):
            x = x @ w + b
            x = np.maximum(x, 0.0, out=x) if k < last else np.tanh(x)
        return np.clip(x, -1.0, 1.0).astype(np.float32, copy=False)

    def scale_action(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actions in [-1, 1]^2 as (omega rad/s, n m/s^2) with the file's limits (Eq. 5)."""
        lim = self.scales.limits
        return scale_action(action, lim.turn_rate_max, lim.accel_max)


def load_npz_policy(path: str | Path) -> NumpyActorPolicy:
    """Read and validate a ``policy.npz``.

    Raises :class:`PolicyFileError` naming the file and field for a missing, empty,
    non-zip, truncated, foreign, newer-version or malformed file, wrong shapes or
    non-finite weights.
    """
    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise PolicyFileError(f"{path}: empty file, not a policy")
    if not zipfile.is_zipfile(path):
        raise PolicyFileError(f"{path}: not a .npz (zip) archive")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile, zlib and numpy raise several types for damage
        msg = (str(exc).strip().splitlines() or [""])[0][:200]
        raise PolicyFileError(
            f"{path}: unreadable .npz (corrupt or truncated?): {type(exc).__name__}: {msg}"
        ) from None
    if META_KEY not in arrays:
        raise PolicyFileError(f"{path}: no {META_KEY!r} entry, not a mavtrack policy.npz")
    raw = arrays.pop(META_KEY)
    if raw.shape != () or raw.dtype.kind != "U":
        raise PolicyFileError(f"{path}: {META_KEY!r} entry is not a JSON string")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as exc:
        raise PolicyFileError(f"{path}: meta is not valid JSON: {exc}") from None
    meta = _check_meta(path, meta)
    scales = _scales_from_meta(path, meta)
    layers = _check_layers(path, meta["hidden"], arrays)
    label = meta["algo"] or "policy"
    return NumpyActorPolicy(layers, scales, meta, name=f"{label}:{path.name}")


def save_npz_policy(
    path: str | Path,
    layers: Sequence[tuple[np.ndarray, np.ndarray]],
    scales: ObservationScales,
    info: dict[str, Any],
) -> Path:
    """Write a ``policy.npz`` atomically (temp file + fsync + ``os.replace``).

    ``layers`` are ``(W [in, out], b [out])`` pairs; ``info`` holds the provenance keys
    of :data:`REQUIRED_META` (``algo``, ``tasks``, ``episodes``, ``seed``, ``member``,
    ``commit``) and optionally ``metrics`` and others (JSON-serialisable). The file is
    read back and validated before it replaces ``path``.
    """
    path = Path(path)
    hidden = [int(w.shape[1]) for w, _ in layers[:-1]]
    obs_scales, limits = scales_to_dict(scales)
    meta = {
        "format": NPZ_FORMAT,
        "version": NPZ_VERSION,
        "obs_dim": OBS_DIM,
        "act_dim": ACT_DIM,
        "hidden": hidden,
        "activation": "relu",
        "output": "tanh",
        "observation_scales": obs_scales,
        "limits": limits,
        **{k: None for k in ("algo", "tasks", "episodes", "seed", "member", "commit")},
        **info,
    }
    arrays: dict[str, np.ndarray] = {META_KEY: np.array(json.dumps(meta, sort_keys=True))}
    for name, a in zip(layer_names(len(layers)), (a for wb in layers for a in wb), strict=True):
        arrays[name] = np.ascontiguousarray(a, dtype=np.float32)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp.npz", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)  # type: ignore[arg-type]
            f.flush()
            os.fsync(f.fileno())
        load_npz_policy(tmp)  # never leave a file that does not load
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
