"""A hindsight planner: an upper reference ("ceiling") for the return of an episode.

No policy can beat a planner that knows the episode's future. This one gets the world
itself: every episode's noise sequence is drawn at reset (:mod:`sim.world`), the target
model is a deterministic function of it and of the states, so rolling a copy of the
world forward with candidate actions is exact. That holds in closed loop too: on
``evasive`` the target reacts to each candidate's own UAV, through the same code.

Three stages per batch of seeds, all rolled out with :class:`sim.world.TrackingWorld`
(Eq. 1 in ``sim/dynamics.py``, Eq. 9 in ``sim/tracking.py``):

1. **Pursuit.** The frozen baseline's episode; its action sequence is the first
   incumbent, so the planner never scores below pursuit.
2. **Hindsight controller, gains searched per seed.** A controller that reads the
   target's *next* state from the world (:meth:`TrackingWorld.next_target`): far away it
   flies at the earliest intercept point of the target's future path (from stage 1: the
   exact path on open-loop tasks); near, it picks the heading that holds psi (so the
   |Δψ| term of Eq. 7 is ~0) and a speed that holds a standoff. Its five gains are
   sampled per seed and the best episode becomes the incumbent if it beats pursuit.
3. **Receding-horizon CEM.** For windows [t0, t0 + H) stepping by ``stride``: candidate
   action sequences around the incumbent's, each followed by the hindsight controller to
   the episode's end, scored by the whole remaining return; the incumbent (replayed
   open-loop) is always a candidate and is replaced only by a better full episode.

The result is an action sequence per seed; replaying it through
:class:`mavtrack.vector_env.TrackingVectorEnv` (the evaluator's env) gives the reported
return, so the ceiling is a return some action sequence really earns.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mavtrack.env import EPISODE_STEPS
from mavtrack.evaluate import Rollout, rollout
from mavtrack.pursuit import PursuitPolicy
from mavtrack.vector_env import TrackingVectorEnv
from sim.dynamics import HEADING, SPEED, X, Y, wrap_angle
from sim.tasks import Task, resolve_task
from sim.tracking import RewardParams
from sim.world import TrackingWorld

GAIN_NAMES: tuple[str, ...] = ("standoff_m", "speed_gain", "psi_keep", "margin_m", "switch_m")
"""Gains of the hindsight controller (see :func:`hindsight_action`)."""
GAIN_LOW = np.array([10.0, 0.1, 0.5, 0.0, 100.0])
GAIN_HIGH = np.array([95.0, 1.5, 1.0, 95.0, 500.0])
GAIN_DEFAULT = np.array([50.0, 0.5, 0.9, 50.0, 200.0])
REACTIVE_MODELS: frozenset[str] = frozenset({"evasive"})
"""Motion models whose target reacts to the UAV (their path is not open-loop)."""
LOOKAHEAD = 150
"""Steps of the target's future path searched for an intercept point."""


@dataclass(frozen=True)
class PlannerConfig:
    """Effort of the planner (defaults: a few seconds of CPU per episode)."""

    gain_samples: int = 128
    """Hindsight-controller gain vectors tried per seed (stage 2; the first is the default)."""
    window: int = 20
    """H: actions optimised per CEM window (stage 3)."""
    stride: int = 20
    """Steps between window starts."""
    candidates: int = 16
    """Action sequences per seed per CEM iteration."""
    iterations: int = 1
    """CEM iterations per window (0 skips stage 3)."""
    elite_frac: float = 0.2
    init_std: tuple[float, float] = (0.03, 0.3)
    """Std of the first iteration's noise on the normalised (turn, accel) actions."""
    seed: int = 0


@dataclass
class PlanResult:
    task: str
    seeds: list[int]
    pursuit: np.ndarray
    """(S,) pursuit's return per seed."""
    controller: np.ndarray
    """(S,) best hindsight-controller return per seed (stage 2)."""
    ceiling: np.ndarray
    """(S,) the planner's return per seed, replayed through the evaluator's env."""
    planned: np.ndarray
    """(S,) the return the planner's own rollouts predicted (equals ``ceiling`` up to
    floating-point noise)."""
    actions: np.ndarray
    """(T, S, 2) the planned normalised actions."""
    gains: np.ndarray
    """(S, 5) the best controller gains (:data:`GAIN_NAMES`)."""
    bound: np.ndarray | None
    """(S,) :func:`return_bound`, or None where the target reacts to the UAV."""


def return_bound(
    task: Task,
    path: np.ndarray,
    reward_params: RewardParams | None = None,
    uav0: np.ndarray | None = None,
) -> np.ndarray:
    """An upper bound ``(S,)`` on any policy's return, valid where the target's path
    ``path`` ``(S, T + 1, 2)`` does not depend on the UAV (not ``evasive``).

    From its start the UAV cannot be farther than reach(t) = sum_{i<=t} min(v_0 + a_max i,
    v_max) dt from where it began, whatever it steers (turn limits only shrink that). So
    d_t >= g_t = |p_target(t) - p_uav(0)| - reach(t), and each step earns at most
    r_e(g_t) - delta g_t / d_max (psi term >= 0): r where g_t < D, 0 out to L, p beyond.
    ``uav0`` ``(S, 4)``: each episode's UAV start (default: the task's nominal start).
    """
    rp = reward_params or RewardParams()
    lim = task.uav_limits
    steps = path.shape[1] - 1
    u0 = np.broadcast_to(task.uav.state() if uav0 is None else uav0, (path.shape[0], 4))
    speeds = np.clip(
        u0[:, SPEED, None] + lim.accel_max * lim.dt * np.arange(1, steps + 1)[None, :],
        0,
        lim.speed_max,
    )
    reach = np.cumsum(speeds, axis=1) * lim.dt  # (S, T)
    far = np.hypot(path[:, 1:, 0] - u0[:, X, None], path[:, 1:, 1] - u0[:, Y, None])  # (S, T)
    g = np.maximum(far - reach, 0.0)
    r_e = np.where(
        g < rp.capture_radius_m,
        rp.r_capture,
        np.where(g > rp.penalty_radius_m if rp.band_mode == "band" else True, rp.p_far, 0.0),
    )
    return (r_e - rp.delta * g / rp.d_max_m).sum(axis=1)


# ---- world copies --------------------------------------------------------------------------


@dataclass
class _State:
    uav: np.ndarray
    target: np.ndarray
    t: np.ndarray
    psi: np.ndarray
    clock0: np.ndarray


def _snapshot(w: TrackingWorld) -> _State:
    return _State(w.uav.copy(), w.target.copy(), w.t.copy(), w.psi.copy(), w.clock0.copy())


def _load(w: TrackingWorld, s: _State, copies: int) -> None:
    w.uav = np.repeat(s.uav, copies, axis=0)
    w.target = np.repeat(s.target, copies, axis=0)
    w.t = np.repeat(s.t, copies, axis=0)
    w.psi = np.repeat(s.psi, copies, axis=0)
    w.clock0 = np.repeat(s.clock0, copies, axis=0)


def _replicate(task: Task, base: TrackingWorld, copies: int) -> TrackingWorld:
    """A world of ``base.n * copies`` rows; row ``i`` has the noise of ``base`` row
    ``i // copies`` (so it is that episode)."""
    w = TrackingWorld([task] * (base.n * copies), base.reward_params, base.max_steps)
    w.noise[:] = np.repeat(base.noise, copies, axis=0)
    return w


def _as_env_action(a: np.ndarray) -> np.ndarray:
    """Actions as the evaluator passes them: float32, clipped to [-1, 1], then float64."""
    return np.clip(np.asarray(a, dtype=np.float32), -1.0, 1.0).astype(np.float64)


def _step(w: TrackingWorld, a: np.ndarray) -> np.ndarray:
    return w.step_normalised(a)["reward"]  # Eq. 5 with the world's tasks' UAV limits


# ---- the hindsight controller ----------------------------------------------------------------


def hindsight_action(
    w: TrackingWorld, task: Task, path: np.ndarray, row_episode: np.ndarray, gains: np.ndarray
) -> np.ndarray:
    """Normalised actions ``(N, 2)`` of the hindsight controller for every row of ``w``.

    ``path`` is ``(S, T + 1, 2)``: each episode's target positions (a guess of the future
    on closed-loop tasks, used only to pick the intercept point); ``row_episode`` maps
    rows to episodes; ``gains`` is ``(N, 5)`` (:data:`GAIN_NAMES`).

    - Speed: v* = u_par + k (d - standoff), capped by u_par+ + sqrt(2 a_max (d - standoff)),
      where u_par is the target's exact speed away from the UAV this step.
    - Heading beyond ``switch_m``: toward the first future target position the UAV can
      reach to within ``margin_m`` accelerating flat out (the earliest intercept).
    - Heading within ``switch_m``: the heading that makes psi_{t+1} = kappa psi_t exactly,
      given the target's next position (kappa = ``psi_keep``): Eq. 7 then costs
      (1 - kappa) |psi_t| per step.
    """
    lim = task.uav_limits
    dt = lim.dt
    standoff, k_gain, keep, margin, switch = (gains[:, i] for i in range(5))
    uav, target = w.uav, w.target
    nxt = w.next_target()
    pos = uav[:, [X, Y]]
    v, phi = uav[:, SPEED], uav[:, HEADING]
    rel = nxt[:, [X, Y]] - pos
    d_next = np.maximum(np.hypot(rel[:, 0], rel[:, 1]), 1e-9)
    los = rel / d_next[:, None]
    u_par = np.sum((nxt[:, [X, Y]] - target[:, [X, Y]]) / dt * los, axis=-1)

    gap = d_next - standoff
    v_cmd = u_par + k_gain * gap
    v_cmd = np.minimum(
        v_cmd, np.maximum(u_par, 0.0) + np.sqrt(2 * lim.accel_max * np.maximum(gap, 0))
    )
    near = d_next <= switch
    c = keep * w.psi
    # Holding psi = c moves the UAV at angle c off the line of sight: scale the speed so
    # its component along the line is v*.
    v_cmd = np.where(near, v_cmd / np.maximum(np.cos(c), 0.3), v_cmd)
    v_cmd = np.clip(v_cmd, lim.speed_min, lim.speed_max)
    accel = np.clip((v_cmd - v) / dt, -lim.accel_max, lim.accel_max)
    v_next = np.clip(v + accel * dt, lim.speed_min, lim.speed_max)

    # Near: solve sin(alpha - c) = -(v_next / d) sin c, alpha = bearing - heading.
    bearing0 = np.arctan2(rel[:, 0], rel[:, 1])
    ratio = v_next * np.sin(c) / d_next
    alpha = c - np.arcsin(np.clip(ratio, -1.0, 1.0))
    h_near = bearing0 - np.where(np.abs(ratio) < 1.0, alpha, c)

    # Far: the earliest reachable point of the target's future path.
    h_far = bearing0
    if not near.all():
        t = w.t[:, None] + np.arange(1, LOOKAHEAD + 1)[None, :]
        t = np.minimum(t, path.shape[1] - 1)
        future = path[row_episode[:, None], t]  # (N, L, 2)
        gaps = np.hypot(future[..., 0] - pos[:, None, 0], future[..., 1] - pos[:, None, 1])
        speeds = np.clip(
            v[:, None] + lim.accel_max * dt * np.arange(1, LOOKAHEAD + 1), 0, lim.speed_max
        )
        reach = np.cumsum(speeds, axis=1) * dt
        ok = gaps - reach <= margin[:, None]
        j = np.where(ok.any(axis=1), ok.argmax(axis=1), LOOKAHEAD - 1)
        aim = future[np.arange(len(j)), j] - pos
        h_far = np.arctan2(aim[:, 0], aim[:, 1])
    heading = np.where(near, h_near, h_far)
    omega = wrap_angle(heading - phi) / dt
    return np.stack([omega / lim.turn_rate_max, accel / lim.accel_max], axis=-1)


def _run(
    w: TrackingWorld,
    task: Task,
    path: np.ndarray,
    row_episode: np.ndarray,
    gains: np.ndarray,
    forced: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Step ``w`` from its state to the episode end. ``forced`` ``(L, N, 2)`` holds the
    actions of the first L steps, NaN where the hindsight controller decides.
    Returns the return of these steps ``(N,)`` and the actions taken ``(steps, N, 2)``."""
    steps = w.max_steps - int(w.t[0])
    taken = np.empty((steps, w.n, 2))
    ret = np.zeros(w.n)
    for i in range(steps):
        a = forced[i] if i < len(forced) else np.full((w.n, 2), np.nan)
        free = np.isnan(a[:, 0])
        if free.any():
            a = np.where(free[:, None], hindsight_action(w, task, path, row_episode, gains), a)
        a = _as_env_action(a)
        taken[i] = a
        ret += _step(w, a)
    return ret, taken


class _Replay:
    """A policy that plays fixed action sequences ``(T, S, 2)`` open-loop."""

    name = "hindsight"

    def __init__(self, actions: np.ndarray) -> None:
        self.actions = actions
        self.t = 0

    def reset(self, num_envs: int = 1) -> None:
        self.t = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        a = self.actions[self.t]
        self.t += 1
        return a.astype(np.float32)


def replay(
    task: str | Task,
    seeds: list[int],
    actions: np.ndarray,
    reward_params: RewardParams | None = None,
) -> Rollout:
    """The evaluator's rollout (:func:`mavtrack.evaluate.rollout`) of open-loop action
    sequences ``(T, S, 2)``, episode i with seed ``seeds[i]``."""
    return rollout(_Replay(actions), resolve_task(task), list(seeds), len(actions), reward_params)


def plan(
    task: str | Task,
    seeds: list[int],
    config: PlannerConfig = PlannerConfig(),
    reward_params: RewardParams | None = None,
    steps: int = EPISODE_STEPS,
    progress: Callable[[float], None] | None = None,
) -> PlanResult:
    """The hindsight plan of every episode ``seeds[i]`` of ``task`` (module docstring)."""
    task = resolve_task(task)
    rp = reward_params or RewardParams()
    c = config
    rng = np.random.default_rng(c.seed)
    n_ep = len(seeds)
    # Stage 1: pursuit, the first incumbent, and the target's path.
    ref = rollout(PursuitPolicy.for_task(task), task, list(seeds), steps, rp)
    best_actions = ref.actions.astype(np.float64)  # (T, S, 2)
    best_ret = ref.rewards.sum(axis=0)
    pursuit_ret = best_ret.copy()
    path = ref.target[:, :, [X, Y]].transpose(1, 0, 2)  # (S, T + 1, 2)
    env = TrackingVectorEnv(num_envs=n_ep, task=task, reward_params=rp, max_steps=steps)
    env.reset(seed=list(seeds))
    base = env.world
    start = _snapshot(base)

    # Stage 2: the hindsight controller over sampled gains, per seed.
    g = c.gain_samples
    big = _replicate(task, base, g)
    gains = GAIN_LOW + (GAIN_HIGH - GAIN_LOW) * rng.random((n_ep, g, 5))
    gains[:, 0] = GAIN_DEFAULT
    gains = gains.reshape(n_ep * g, 5)
    _load(big, start, g)
    ret, taken = _run(big, task, path, np.repeat(np.arange(n_ep), g), gains, np.empty((0, 0, 2)))
    ret = ret.reshape(n_ep, g)
    pick = ret.argmax(axis=1)
    best_gains = gains.reshape(n_ep, g, 5)[np.arange(n_ep), pick]
    controller_ret = ret[np.arange(n_ep), pick]
    better = controller_ret > best_ret
    rows = np.arange(n_ep) * g + pick
    best_actions[:, better] = taken[:, rows[better]]
    best_ret = np.where(better, controller_ret, best_ret)
    if progress:
        progress(0.0)

    # Stage 3: receding-horizon CEM, each candidate completed by the controller.
    k = max(2, c.candidates)
    if c.iterations > 0:
        big = _replicate(task, base, k)
        row_ep = np.repeat(np.arange(n_ep), k)
        row_gains = np.repeat(best_gains, k, axis=0)
        n_elite = max(1, round(c.elite_frac * k))
        prefix = np.zeros(n_ep)
        for t0 in range(0, steps, c.stride):
            h = min(c.window, steps - t0)
            mean = best_actions[t0 : t0 + h]  # (h, S, 2)
            std = np.broadcast_to(np.asarray(c.init_std), mean.shape).copy()
            for _ in range(c.iterations):
                cand = mean[:, :, None] + std[:, :, None] * rng.standard_normal((h, n_ep, k, 2))
                cand = np.clip(cand, -1.0, 1.0)
                cand[:, :, 0] = mean  # the window mean, then the controller
                forced = np.full((steps - t0, n_ep, k, 2), np.nan)
                forced[:h] = cand
                forced[:, :, 1] = best_actions[t0:]  # the incumbent, replayed open-loop
                forced = forced.reshape(steps - t0, n_ep * k, 2)
                _load(big, start, k)
                r, taken = _run(big, task, path, row_ep, row_gains, forced)
                r = r.reshape(n_ep, k) + prefix[:, None]
                top = np.argsort(-r, axis=1)
                win = top[:, 0]
                improved = r[np.arange(n_ep), win] > best_ret
                idx = np.arange(n_ep) * k + win
                best_actions[t0:, improved] = taken[:, idx[improved]]
                best_ret = np.where(improved, r[np.arange(n_ep), win], best_ret)
                elite = taken[:h].reshape(h, n_ep, k, 2)
                elite = np.take_along_axis(elite, top[None, :, :n_elite, None], axis=2)
                mean = elite.mean(axis=2)
                std = np.maximum(elite.std(axis=2), 0.02)
            # Advance the start state along the incumbent.
            base_state = _State(start.uav, start.target, start.t, start.psi, start.clock0)
            _load(base, base_state, 1)
            for a in best_actions[t0 : t0 + c.stride]:
                prefix += _step(base, _as_env_action(a))
            start = _snapshot(base)
            if progress:
                progress(min(1.0, (t0 + c.stride) / steps))

    verified = replay(task, list(seeds), best_actions, rp).rewards.sum(axis=0)
    # Floating-point noise between batch sizes may make a replay differ in the last
    # digits; pursuit's own sequence is always available, so never report less.
    worse = verified < pursuit_ret
    best_actions[:, worse] = ref.actions[:, worse]
    ceiling = np.where(worse, pursuit_ret, verified)
    return PlanResult(
        task=task.name,
        seeds=list(seeds),
        pursuit=pursuit_ret,
        controller=controller_ret,
        ceiling=ceiling,
        planned=best_ret,
        actions=best_actions,
        gains=best_gains,
        bound=(
            None if task.motion.name in REACTIVE_MODELS else return_bound(task, path, rp, start.uav)
        ),
    )
