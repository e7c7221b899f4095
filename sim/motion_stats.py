"""How a task's target moves, in numbers: heading persistence, mean speed, "same motion".

The statistic that tells the paper's random targets apart is the **heading persistence**

    c = E[exp(i * omega)],  omega the clipped turn rate of one step,

the mean unit vector of the heading change per decision step. For an i.i.d. turn rate
(§4.2's ``paper`` model) the target's heading autocorrelation at lag k is exactly c^k, so
c says how long the target keeps its course: c near 1 is a straight runner, c near 0
forgets its heading every step, c < 0 tends to reverse (clipping at ±3 rad/s puts the
tails of a wide Gaussian at ±172°). Its argument is the turn bias. For
omega ~ N(mu, sigma) clipped to ±L, c has the closed form :func:`paper_turn_persistence`.

A general, model-free **signature** (:func:`motion_signature`) is measured by simulation:
the target alone, from its task's start, 400 steps, the UAV parked at its own start (so a
reactive model such as ``evasive`` shows its untriggered behaviour). It holds the heading
autocorrelation R(k) = E[exp(i (phi_{t+k} - phi_t))] at the lags :data:`LAGS` and the
mean speed. Two tasks have the **same motion** when :func:`motion_distance`

    max( max_k |R_a(k) - R_b(k)|,  |v_a - v_b| / SPEED_SCALE_MPS )

is below :data:`SAME_MOTION_TOL` = 0.1. The tolerance is about twice the standard error
of c estimated from one 400-step episode (sqrt((1 - |c|^2) / 400) <= 0.05): motions closer
than that cannot be told apart from one episode of the target's own turn rates.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sim.dynamics import HEADING, SPEED, kinematics_step
from sim.targets import PaperRandom
from sim.tasks import Task

LAGS: tuple[int, ...] = (1, 2, 5, 10, 20, 50)
"""Lags (decision steps) of the heading autocorrelation in a signature."""
SPEED_SCALE_MPS: float = 10.0
"""A mean-speed difference of 1 m/s counts like a heading-correlation difference of 0.1."""
SAME_MOTION_TOL: float = 0.1
"""Motions closer than this (:func:`motion_distance`) are the same motion."""
SIGNATURE_EPISODES: int = 100
SIGNATURE_STEPS: int = 400
SIGNATURE_SEED: int = 20_201_789
"""Generator seed of the signature simulation (a statistic, not an episode of any run)."""


def paper_turn_persistence(
    mean: float, sigma: float, limit: float = 3.0, nodes: int = 4001
) -> complex:
    """c = E[exp(i clip(omega, -limit, limit))] for omega ~ N(mean, sigma), by quadrature.

    The clipped law is the Gaussian density on (-limit, limit) plus point masses at
    ±limit; the interior integral is taken with Simpson's rule on ``nodes`` points (error
    below 1e-9 for the paper's parameters).
    """
    if sigma <= 0:
        w = float(np.clip(mean, -limit, limit))
        return complex(np.exp(1j * w))
    from math import erf, sqrt

    def cdf(x: float) -> float:
        return 0.5 * (1.0 + erf((x - mean) / (sigma * sqrt(2.0))))

    w = np.linspace(-limit, limit, nodes)
    dens = np.exp(-0.5 * ((w - mean) / sigma) ** 2) / (sigma * np.sqrt(2.0 * np.pi))
    f = np.exp(1j * w) * dens
    h = w[1] - w[0]
    inner = h / 3.0 * (f[0] + f[-1] + 4.0 * f[1:-1:2].sum() + 2.0 * f[2:-1:2].sum())
    tails = (1.0 - cdf(limit)) * np.exp(1j * limit) + cdf(-limit) * np.exp(-1j * limit)
    return complex(inner + tails)


@dataclass(frozen=True)
class MotionSignature:
    """A target motion's measured statistics (see the module docstring)."""

    heading_corr: tuple[complex, ...]
    """R(k) for k in :data:`LAGS`; R(1) is the heading persistence c."""
    mean_speed: float
    """Mean target speed over the episode, m/s."""
    rms_displacement: float
    """Root-mean-square distance of the target from its start after the episode, m."""

    @property
    def persistence(self) -> complex:
        """c = R(1) = E[exp(i omega)]."""
        return self.heading_corr[0]


@lru_cache(maxsize=256)
def motion_signature(
    task: Task,
    episodes: int = SIGNATURE_EPISODES,
    steps: int = SIGNATURE_STEPS,
    seed: int = SIGNATURE_SEED,
) -> MotionSignature:
    """Simulate ``task``'s target alone and measure its :class:`MotionSignature`."""
    rng = np.random.default_rng(seed)
    starts = [task.draw_start(rng) for _ in range(episodes)]
    uav = np.stack([u for u, _, _ in starts])
    target = np.stack([t for _, t, _ in starts])
    clock0 = np.array([c for _, _, c in starts])
    origin = target[:, :2].copy()
    k = task.motion.noise_dim
    noise = rng.standard_normal((steps, episodes, k)) if k else np.zeros((steps, episodes, 0))
    dt = task.target_limits.dt
    heading = np.empty((steps + 1, episodes))
    speed = np.empty((steps, episodes))
    heading[0] = target[:, HEADING]
    for t in range(steps):
        omega, accel = task.motion.controls((t + clock0) * dt, target, uav, noise[t], dt)
        target = kinematics_step(target, omega, accel, task.target_limits)
        heading[t + 1], speed[t] = target[:, HEADING], target[:, SPEED]
    unit = np.exp(1j * heading)
    corr = tuple(complex(np.mean(unit[lag:] * np.conj(unit[:-lag]))) for lag in LAGS)
    disp = float(np.sqrt(np.mean(np.sum((target[:, :2] - origin) ** 2, axis=1))))
    return MotionSignature(corr, float(speed.mean()), disp)


def motion_distance(a: Task | MotionSignature, b: Task | MotionSignature) -> float:
    """The distance between two motions' signatures (module docstring); 0 = identical."""
    sa = a if isinstance(a, MotionSignature) else motion_signature(a)
    sb = b if isinstance(b, MotionSignature) else motion_signature(b)
    corr = max(abs(x - y) for x, y in zip(sa.heading_corr, sb.heading_corr, strict=True))
    return max(corr, abs(sa.mean_speed - sb.mean_speed) / SPEED_SCALE_MPS)


def same_motion(a: Task | MotionSignature, b: Task | MotionSignature) -> bool:
    """True when the two motions are closer than :data:`SAME_MOTION_TOL`."""
    return motion_distance(a, b) < SAME_MOTION_TOL


def closed_form_persistence(task: Task) -> complex | None:
    """c in closed form for the i.i.d. ``paper`` model, else None."""
    m = task.motion
    if not isinstance(m, PaperRandom):
        return None
    sigma = float(np.sqrt(m.turn_sigma)) if m.sigma_is_variance else m.turn_sigma
    return paper_turn_persistence(m.turn_mean, sigma, task.target_limits.turn_rate_max)


def format_persistence(c: complex) -> str:
    """``+0.317`` for a real c, ``-0.218+0.019i`` when the turn is biased."""
    if abs(c.imag) < 0.0005:
        return f"{c.real:+.3f}"
    return f"{c.real:+.3f}{c.imag:+.3f}i"


__all__ = [
    "LAGS",
    "SAME_MOTION_TOL",
    "SPEED_SCALE_MPS",
    "MotionSignature",
    "closed_form_persistence",
    "format_persistence",
    "motion_distance",
    "motion_signature",
    "paper_turn_persistence",
    "same_motion",
]
