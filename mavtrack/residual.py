"""A residual policy on top of the pursuit baseline (beyond the paper).

    a = clip(pursuit(s) + g(d) * scale * pi(f), -1, 1)     (scale per action: turn, accel)

``pursuit`` is the frozen classical controller (:mod:`mavtrack.pursuit`), ``pi`` a small
tanh MLP, ``f`` its input features. With ``pi`` = 0 the policy *is* pursuit, so training
starts at pursuit's score and learns corrections. The optional gate g(d) switches the
residual off far from the target (pursuit's approach is within a few steps of the
hindsight ceiling's, docs/results.md): 1 within ``gate_m[0]``, 0 beyond ``gate_m[1]``.
The paper's actor maps Eq. 4 to the action directly; the residual form, the gate and the
``rich`` features are ours, not the paper's.

Feature sets (:data:`FEATURE_SETS`):

- ``eq4``: the Eq. 4 observation s = [x, y, phi, v, psi, d] alone (6).
- ``rich`` (beyond Eq. 4): s, pursuit's action (2), the target's velocity in the
  line-of-sight frame (along, across; / 15 m/s) from :class:`TargetVelocity` (2),
  sin psi and cos psi (2), d on a near scale, min(d, 500) / 250 - 1 (1), and a flag that
  x or y is clipped at the arena's edge (1): 14 features. Eq. 4 has no target velocity;
  this estimate uses d, psi, phi and v only, so unlike pursuit's (which rebuilds the
  target from x, y) it stays right outside the +-2500 m box; the near scale resolves the
  100 m capture radius that d / 6000 squeezes into 0.03 units.
- ``history`` (beyond Eq. 4): ``rich`` and two slow statistics of the recent past from
  :class:`TargetVelocity`: an exponential average of how far each new target-velocity
  sample lands from the estimate (/ 15 m/s), and of |psi_t - psi_{t-1}| (/ 0.3 rad),
  both with weight 0.1 on the newest step (16 features). They tell a target that
  re-draws its heading every step (the §4.2 law) from one that holds a course.

Inference is numpy only (no torch), so the policy loads anywhere ``mavtrack`` does.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from mavtrack.pursuit import PursuitPolicy
from sim.dynamics import wrap_angle
from sim.tracking import ObservationScales, unnormalise_observation

FEATURE_SETS: dict[str, int] = {"eq4": 6, "rich": 14, "history": 16}
"""Feature set name -> number of features."""
FORMAT = "mavtrack-residual-policy"
VERSION = 1


class TargetVelocity:
    """The target's velocity estimated from Eq. 4 without x and y (which clip at the arena's
    edge): target - UAV = d (sin(phi + psi), cos(phi + psi)), and the UAV's own step is
    v_t (sin phi_t, cos phi_t) dt (Eq. 1), so the target's step is their sum. Smoothed by
    an exponential average with weight ``smoothing`` on the newest sample."""

    HISTORY_SMOOTHING = 0.1
    """Weight of the newest step in :attr:`history` (the ``history`` features)."""

    def __init__(self, smoothing: float = 0.67, scales: ObservationScales | None = None) -> None:
        self.smoothing = smoothing
        self.scales = scales or ObservationScales()
        self._rel: np.ndarray | None = None
        self._psi: np.ndarray | None = None
        self.value = np.zeros((1, 2))
        self.history = np.zeros((1, 2))
        """(N, 2): averages of the velocity innovation / 15 m/s and of |dpsi| / 0.3 rad."""

    def reset(self, num_envs: int = 1) -> None:
        self._rel = None
        self._psi = None
        self.value = np.zeros((num_envs, 2))
        self.history = np.zeros((num_envs, 2))

    def update(self, obs: np.ndarray) -> np.ndarray:
        """Take the observations ``(N, 6)`` of this step; returns the estimate ``(N, 2)``."""
        s = unnormalise_observation(np.atleast_2d(obs), self.scales)
        b = s["heading"] + s["psi"]
        rel = s["distance"][:, None] * np.stack([np.sin(b), np.cos(b)], axis=-1)
        own = s["speed"][:, None] * np.stack([np.sin(s["heading"]), np.cos(s["heading"])], -1)
        dt = self.scales.limits.dt
        if self._rel is None or self._rel.shape != rel.shape:
            self.value = np.zeros_like(rel)
            self.history = np.zeros_like(rel)
        else:
            sample = (rel - self._rel) / dt + own
            innovation = np.hypot(*(sample - self.value).T) / 15.0
            swing = np.abs(wrap_angle(s["psi"] - self._psi)) / 0.3
            h = self.HISTORY_SMOOTHING
            self.history = (1.0 - h) * self.history + h * np.stack([innovation, swing], axis=-1)
            self.value = (1.0 - self.smoothing) * self.value + self.smoothing * sample
        self._rel = rel
        self._psi = s["psi"]
        return self.value


def features(
    obs: np.ndarray,
    base: np.ndarray,
    vel: np.ndarray,
    kind: str,
    history: np.ndarray | None = None,
) -> np.ndarray:
    """Features ``(N, F)`` float32 of observations ``(N, 6)``, pursuit's actions ``base``
    and the :class:`TargetVelocity` estimate ``vel`` (and, for ``history``, its
    :attr:`~TargetVelocity.history`) of this step."""
    obs = np.atleast_2d(np.asarray(obs, dtype=np.float32))
    if kind == "eq4":
        return obs
    if kind == "history":
        if history is None:
            raise ValueError("the history feature set needs TargetVelocity.history")
        rich = features(obs, base, vel, "rich")
        return np.concatenate([rich, np.clip(history, 0.0, 2.0)], axis=-1).astype(np.float32)
    if kind != "rich":
        raise ValueError(f"unknown feature set {kind!r}; known: {', '.join(FEATURE_SETS)}")
    s = unnormalise_observation(obs)
    bearing = s["heading"] + s["psi"]
    los = np.stack([np.sin(bearing), np.cos(bearing)], axis=-1)
    across = np.stack([np.cos(bearing), -np.sin(bearing)], axis=-1)
    extra = np.stack(
        [
            np.sum(vel * los, axis=-1) / 15.0,
            np.sum(vel * across, axis=-1) / 15.0,
            np.sin(s["psi"]),
            np.cos(s["psi"]),
            np.minimum(s["distance"], 500.0) / 250.0 - 1.0,
            (np.abs(obs[:, :2]).max(axis=-1) >= 0.999).astype(np.float64),
        ],
        axis=-1,
    )
    return np.concatenate([obs, base, np.clip(extra, -2.0, 2.0)], axis=-1).astype(np.float32)


def gate(obs: np.ndarray, gate_m: tuple[float, float] | None) -> np.ndarray:
    """Weight ``(N, 1)`` of the residual: 1 within ``gate_m[0]`` metres of the target, 0
    beyond ``gate_m[1]``, linear between; all ones without a gate."""
    obs = np.atleast_2d(obs)
    if gate_m is None:
        return np.ones((obs.shape[0], 1))
    d = unnormalise_observation(obs)["distance"]
    near, far = gate_m
    return np.clip((far - d) / max(far - near, 1e-9), 0.0, 1.0)[:, None]


def compose(base: np.ndarray, u: np.ndarray, scale: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The executed action clip(base + g * scale * u, -1, 1), float32."""
    return np.clip(base + g * np.asarray(scale) * u, -1.0, 1.0).astype(np.float32)


def mlp(x: np.ndarray, weights: list[np.ndarray]) -> np.ndarray:
    """ReLU MLP with a tanh output; ``weights = [W1, b1, W2, b2, ...]``, W as (in, out)."""
    n = len(weights) // 2
    for k in range(n):
        x = x @ weights[2 * k] + weights[2 * k + 1]
        x = np.maximum(x, 0.0) if k < n - 1 else np.tanh(x)
    return x


class ResidualPolicy:
    """pursuit + scale * pi(features) (module docstring), batched and stateful."""

    def __init__(
        self,
        weights: list[np.ndarray],
        scale: float | tuple[float, float],
        feature_set: str,
        name: str = "residual",
        meta: dict[str, Any] | None = None,
        gate_m: tuple[float, float] | None = None,
    ) -> None:
        if feature_set not in FEATURE_SETS:
            raise ValueError(f"unknown feature set {feature_set!r}")
        if weights[0].shape[0] != FEATURE_SETS[feature_set] or weights[-1].shape[-1] != 2:
            raise ValueError(
                f"residual weights take {weights[0].shape[0]} inputs and give "
                f"{weights[-1].shape[-1]} outputs; feature set {feature_set!r} needs "
                f"{FEATURE_SETS[feature_set]} -> 2"
            )
        self.weights = [np.asarray(w, dtype=np.float32) for w in weights]
        self.scale = np.broadcast_to(np.asarray(scale, dtype=np.float32), (2,)).copy()
        self.feature_set = feature_set
        self.gate_m = None if gate_m is None else (float(gate_m[0]), float(gate_m[1]))
        self.name = name
        self.meta = meta or {}
        self.pursuit = PursuitPolicy()
        self.velocity = TargetVelocity()

    def reset(self, num_envs: int = 1) -> None:
        self.pursuit.reset(num_envs)
        self.velocity.reset(num_envs)

    def act(self, obs: np.ndarray) -> np.ndarray:
        base = self.pursuit.act(obs)
        v = self.velocity.update(obs)
        f = features(obs, base, v, self.feature_set, self.velocity.history)
        u = mlp(f, self.weights)
        return compose(base, u, self.scale, gate(obs, self.gate_m))

    def save(self, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
        """Write an ``.npz`` with the weights and a JSON metadata string."""
        info = {  # the policy's own form last: a loaded file's metadata cannot override it
            **self.meta,
            **(meta or {}),
            "format": FORMAT,
            "version": VERSION,
            "scale": self.scale.tolist(),
            "feature_set": self.feature_set,
            "gate_m": None if self.gate_m is None else list(self.gate_m),
        }
        arrays = {f"w{i}": w for i, w in enumerate(self.weights)}
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as f:
            np.savez(f, meta=np.array(json.dumps(info)), **arrays)
        return path


def is_residual_file(path: str | Path) -> bool:
    """True for an ``.npz`` written by :meth:`ResidualPolicy.save`."""
    path = Path(path)
    if path.suffix != ".npz" or not path.is_file():
        return False
    try:
        with np.load(path, allow_pickle=False) as z:
            return "meta" in z and json.loads(str(z["meta"])).get("format") == FORMAT
    except Exception:  # unreadable, empty or foreign: the .npz loader reports it
        return False


def load_residual(path: str | Path) -> ResidualPolicy:
    """Read a residual policy file; a malformed one raises ValueError naming the file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            n = sum(1 for k in z.files if k.startswith("w"))
            weights = [z[f"w{i}"] for i in range(n)]
    except (OSError, EOFError, KeyError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable residual policy: {exc}") from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: format is {meta.get('format')!r}, expected {FORMAT!r}")
    if int(meta.get("version", 0)) > VERSION:
        raise ValueError(f"{path}: version {meta['version']} is newer than this mavtrack")
    if n == 0 or n % 2:
        raise ValueError(f"{path}: expected weight/bias pairs, found {n} arrays")
    try:
        return ResidualPolicy(
            weights,
            meta["scale"],
            meta["feature_set"],
            name=f"residual:{path.name}",
            meta=meta,
            gate_m=meta.get("gate_m"),
        )
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None
