"""Target motion models.

Every model shares one interface: given the time, the target and UAV states (``(N, 4)``,
see :mod:`sim.dynamics`) and ``noise_dim`` standard normals per body, it returns the
target's controls (turn rate omega in rad/s, acceleration n in m/s^2). The caller clips
them to the task's target limits and moves the target with Eq. 1
(:func:`sim.dynamics.kinematics_step`). Randomness enters only through ``noise``, which
the caller draws from a seeded :class:`numpy.random.Generator`, so a model is a pure
function and any batch of bodies is vectorised.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from sim.dynamics import HEADING, SPEED, wrap_angle
from sim.tracking import bearing, distance


def _accel_to_speed(v_des: np.ndarray | float, target: np.ndarray, dt: float) -> np.ndarray:
    """The acceleration that brings the target to ``v_des`` in one step of Eq. 1
    (before the caller clips it to the target's accel limit)."""
    return (v_des - target[..., SPEED]) / dt


@dataclass(frozen=True)
class MotionModel(ABC):
    """Base class: a parameterised, stateless target motion model."""

    name: ClassVar[str] = "base"
    noise_dim: ClassVar[int] = 0
    """Standard normals consumed per body per decision step."""

    @abstractmethod
    def controls(
        self, t: float, target: np.ndarray, uav: np.ndarray, noise: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(turn_rate, accel) for each body at time ``t`` (s since the start; scalar or (N,))."""

    def params(self) -> dict[str, Any]:
        """The model's parameters, as written in a task file's ``[motion]`` table."""
        return {"model": self.name, **dataclasses.asdict(self)}


@dataclass(frozen=True)
class PaperRandom(MotionModel):
    """§4.2: n ~ N(accel_mean, accel_sigma), omega ~ N(turn_mean, turn_sigma), i.i.d. per step.

    Clipping to [-0.25, 0.25] and [-3, 3] comes from the task's target limits. The
    paper writes N(mu, sigma) without saying whether the second argument is a standard
    deviation (our default) or a variance (``sigma_is_variance=True``).
    """

    name: ClassVar[str] = "paper"
    noise_dim: ClassVar[int] = 2
    accel_mean: float = 0.06
    accel_sigma: float = 0.1
    turn_mean: float = 0.0
    turn_sigma: float = 3.0
    sigma_is_variance: bool = False

    def _std(self, s: float) -> float:
        return float(np.sqrt(s)) if self.sigma_is_variance else s

    def controls(self, t, target, uav, noise, dt):
        accel = self.accel_mean + self._std(self.accel_sigma) * noise[..., 0]
        turn = self.turn_mean + self._std(self.turn_sigma) * noise[..., 1]
        return turn, accel


@dataclass(frozen=True)
class ConstantVelocity(MotionModel):
    """Straight line at the initial speed and heading."""

    name: ClassVar[str] = "constant_velocity"

    def controls(self, t, target, uav, noise, dt):
        zero = np.zeros(target.shape[:-1])
        return zero, zero


@dataclass(frozen=True)
class ConstantTurn(MotionModel):
    """A circle: constant turn rate, speed held at ``speed`` (m/s)."""

    name: ClassVar[str] = "constant_turn"
    turn_rate: float = 0.05
    speed: float = 8.0

    def controls(self, t, target, uav, noise, dt):
        turn = np.full(target.shape[:-1], self.turn_rate)
        return turn, _accel_to_speed(self.speed, target, dt)


@dataclass(frozen=True)
class Weave(MotionModel):
    """Sinusoidal heading about the initial course: h(t) = h0 + A sin(2 pi t / T).

    The turn rate is the exact difference of h over one step, so the course never drifts.
    """

    name: ClassVar[str] = "weave"
    amplitude_rad: float = 0.8
    period_s: float = 40.0
    speed: float = 8.0

    def controls(self, t, target, uav, noise, dt):
        w = 2.0 * np.pi / self.period_s
        dh = self.amplitude_rad * (np.sin(w * (t + dt)) - np.sin(w * t)) / dt
        return np.full(target.shape[:-1], dh), _accel_to_speed(self.speed, target, dt)


@dataclass(frozen=True)
class StopAndGo(MotionModel):
    """Cruise for ``go_s`` at ``cruise_speed``, brake and wait ``stop_s``, repeat.

    While moving, the heading random-walks with std ``turn_sigma`` rad/s.
    """

    name: ClassVar[str] = "stop_and_go"
    noise_dim: ClassVar[int] = 1
    go_s: float = 40.0
    stop_s: float = 20.0
    cruise_speed: float = 10.0
    turn_sigma: float = 0.1

    def controls(self, t, target, uav, noise, dt):
        moving = (np.asarray(t) % (self.go_s + self.stop_s)) < self.go_s
        v_des = np.where(moving, self.cruise_speed, 0.0)
        turn = np.where(moving, self.turn_sigma * noise[..., 0], 0.0)
        return turn, _accel_to_speed(v_des, target, dt)


@dataclass(frozen=True)
class Evasive(MotionModel):
    """Cruises with a slow random heading walk; when the UAV comes within
    ``trigger_radius_m`` it turns away from the UAV and speeds up to ``flee_speed``."""

    name: ClassVar[str] = "evasive"
    noise_dim: ClassVar[int] = 1
    trigger_radius_m: float = 150.0
    cruise_speed: float = 5.0
    flee_speed: float = 12.0
    turn_gain: float = 0.5
    turn_sigma: float = 0.05

    def controls(self, t, target, uav, noise, dt):
        away = bearing(uav, target)  # UAV -> target is the way away from the UAV
        fleeing = distance(uav, target) < self.trigger_radius_m
        turn_flee = self.turn_gain * wrap_angle(away - target[..., HEADING]) / dt
        turn = np.where(fleeing, turn_flee, self.turn_sigma * noise[..., 0])
        v_des = np.where(fleeing, self.flee_speed, self.cruise_speed)
        return turn, _accel_to_speed(v_des, target, dt)


MOTION_MODELS: dict[str, type[MotionModel]] = {
    m.name: m for m in (PaperRandom, ConstantVelocity, ConstantTurn, Weave, StopAndGo, Evasive)
}


def make_motion(model: str, **params: Any) -> MotionModel:
    """Build a motion model by name; unknown names or parameters raise ``ValueError``."""
    try:
        cls = MOTION_MODELS[model]
    except KeyError:
        raise ValueError(
            f"unknown motion model {model!r}; known: {', '.join(sorted(MOTION_MODELS))}"
        ) from None
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key, value in params.items():
        if key not in fields:
            raise ValueError(
                f"motion model {model!r} has no parameter {key!r}; "
                f"parameters: {', '.join(fields) or '(none)'}"
            )
        want = fields[key].type
        if want in (bool, "bool"):
            if not isinstance(value, bool):
                raise ValueError(f"motion parameter {key!r} must be true or false, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"motion parameter {key!r} must be a number, got {value!r}")
        elif not np.isfinite(value):
            raise ValueError(f"motion parameter {key!r} must be finite, got {value!r}")
    return cls(**params)
