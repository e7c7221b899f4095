"""``mavtrack fly``: fly a policy over MAVLink as a companion computer (``docs/fly.md``)."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from mavtrack.cli import CLIError

DEFAULT_SIM_SPEEDUP = 20.0
SIM_EPISODE_STEPS = 400


def auto_sentence() -> str:
    """What ``--policy auto`` flies, read from ``policies/defaults.toml`` (for ``--help``)."""
    from mavtrack.policy import default_policies

    try:
        default, tasks = default_policies()
    except ValueError:
        return "The default policy is the one policies/defaults.toml names for the task."
    by_policy: dict[str, list[str]] = {}
    for task, name in tasks.items():
        if name != default:
            by_policy.setdefault(name, []).append(task)
    if not by_policy:
        return f"The default policy is {default}."
    where = "; ".join(f"{', '.join(ts)}: {name}" for name, ts in by_policy.items())
    return (
        f"The default policy is {default}, except on the sim tasks where a shipped learned "
        f"policy beats it on held-out seeds (policies/defaults.toml: {where})."
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "fly",
        help="fly a policy on a real or simulated ArduPilot/PX4 copter over MAVLink",
        description=(
            "Fly a tracking policy as a companion computer: read the vehicle's and the "
            "target's MAVLink telemetry, build the env's Eq. 4 observation, and send the "
            "policy's Eq. 5 action as SET_POSITION_TARGET_LOCAL_NED velocity + yaw (mask "
            "2503) at the trained 1 s decision period, re-sent at 20 Hz, with failsafes. "
            "`mavtrack fly --sim` starts `mavtrack sim` on loopback and flies one 400-step "
            f"episode per --episodes. {auto_sentence()} See docs/fly.md."
        ),
    )
    p.add_argument(
        "--policy",
        default="auto",
        help="auto (default): with --sim, the policy policies/defaults.toml names for the "
        "sim's task (pursuit unless a shipped policy beats it there), else pursuit; or a "
        "built-in (pursuit, random, hold), a shipped policy's name, or an exported policy / "
        "checkpoint file",
    )
    link = p.add_argument_group("link")
    link.add_argument(
        "--udp",
        metavar="HOST:PORT",
        help="listen where the vehicle pushes, like a GCS (default 0.0.0.0:14550)",
    )
    link.add_argument(
        "--connect",
        metavar="STRING",
        help="any pymavlink connection string: udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyACM0",
    )
    link.add_argument("--baud", type=int, default=115200, help="serial baud (default %(default)s)")
    link.add_argument(
        "--vehicle-sysid",
        type=int,
        help="fly this vehicle (default: the first autopilot heartbeat)",
    )
    from mavtrack.cli.sim_cmd import add_signing_arguments

    add_signing_arguments(
        link,
        "sign everything we send, and accept only messages signed with it (as `mavtrack sim` "
        "takes it; with --sim the simulator gets it too). Without it, a vehicle that signs "
        "and does not answer our unsigned commands ends the flight at once (exit 1)",
    )
    link.add_argument("--sysid", type=int, help="our system id (default: the vehicle's)")
    link.add_argument(
        "--compid",
        type=int,
        default=191,
        help="our component id (default %(default)s, MAV_COMP_ID_ONBOARD_COMPUTER)",
    )
    link.add_argument(
        "--target-sysid",
        type=int,
        default=2,
        help="system id of the target's GLOBAL_POSITION_INT / FOLLOW_TARGET (default %(default)s)",
    )
    link.add_argument(
        "--connect-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="wall seconds to wait for the vehicle's heartbeat (default %(default)g)",
    )
    link.add_argument(
        "--speedup",
        metavar="K",
        help="the vehicle's simulated seconds per wall second (1 on a real "
        f"vehicle; with --sim default {DEFAULT_SIM_SPEEDUP:g})",
    )
    flight = p.add_argument_group("flight")
    flight.add_argument(
        "--takeoff",
        action="store_true",
        help="set GUIDED/OFFBOARD, arm and climb to --alt (default: wait for "
        "the pilot to arm, take off and switch to GUIDED/OFFBOARD)",
    )
    flight.add_argument(
        "--alt",
        type=float,
        default=50.0,
        metavar="M",
        help="tracking altitude above home, m (default %(default)g)",
    )
    flight.add_argument(
        "--origin",
        metavar="LAT,LON",
        help="arena origin (x = y = 0 of Eq. 4); default: the vehicle's HOME_POSITION",
    )
    flight.add_argument(
        "--steps",
        type=int,
        help=f"decision steps to fly (default: until Ctrl-C; {SIM_EPISODE_STEPS} with --sim)",
    )
    flight.add_argument(
        "--decision-period",
        type=float,
        metavar="S",
        help="seconds between policy decisions (default: the trained 1 s)",
    )
    flight.add_argument(
        "--stream-hz",
        type=float,
        default=20.0,
        help="setpoint re-send rate, vehicle time (default %(default)g)",
    )
    flight.add_argument(
        "--telemetry-hz",
        type=float,
        default=10.0,
        help="GLOBAL_POSITION_INT / ATTITUDE rate to ask for (default %(default)g)",
    )
    flight.add_argument("--max-speed", type=float, metavar="M/S", help="cap the commanded speed")
    flight.add_argument(
        "--fence-radius",
        type=float,
        metavar="M",
        help="hold instead of leaving this circle around the origin",
    )
    flight.add_argument(
        "--exit-mode",
        choices=("auto", "brake", "guided", "loiter", "hold", "land"),
        default="auto",
        help="how the flight ends, after a zero-velocity setpoint: auto (default) is BRAKE "
        "on ArduPilot and HOLD on PX4, both hold position and height whatever the throttle "
        "stick; guided stays in GUIDED on zero velocity (ArduPilot); loiter/hold is "
        "LOITER (it sinks with the stick at minimum) or HOLD; land lands",
    )
    flight.add_argument(
        "--land-on-exit",
        action="store_true",
        help="the same as --exit-mode land",
    )
    fs = p.add_argument_group("failsafes (vehicle seconds; docs/fly.md)")
    fs.add_argument(
        "--resume-on-guided",
        action="store_true",
        help="after a pilot override, resume when the mode is GUIDED/OFFBOARD again "
        "(default: end the flight)",
    )
    fs.add_argument(
        "--lost-hold",
        type=float,
        default=10.0,
        metavar="S",
        help="after the target is lost (3 s without a fix), hover this long, then "
        "the --exit-mode (BRAKE/HOLD) and end (default %(default)g)",
    )
    fs.add_argument(
        "--target-timeout",
        type=float,
        default=3.0,
        metavar="S",
        help="target lost after this long without a fix (default %(default)g)",
    )
    fs.add_argument(
        "--telemetry-timeout",
        type=float,
        default=1.0,
        metavar="S",
        help="telemetry stale after this long: zero velocity (default %(default)g)",
    )
    fs.add_argument(
        "--heartbeat-timeout",
        type=float,
        default=3.0,
        metavar="S",
        help="vehicle heartbeat lost: stop commanding (default %(default)g)",
    )
    fs.add_argument(
        "--heartbeat-grace",
        type=float,
        default=10.0,
        metavar="S",
        help="exit 3 after this long without a heartbeat (default %(default)g)",
    )
    sim = p.add_argument_group("simulator (--sim)")
    sim.add_argument(
        "--sim",
        action="store_true",
        help="start `mavtrack sim` on loopback and fly it (implies --takeoff)",
    )
    sim.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="the simulator's persona (default %(default)s)",
    )
    sim.add_argument(
        "--vehicle-model",
        choices=("firmware", "ideal"),
        default="firmware",
        help="the simulator's vehicle: firmware (default) flies velocity commands as "
        "ArduCopter/PX4 do (acceleration, jerk and yaw-rate limits, the speed cap); ideal "
        "is the env's Eq. 1 exactly, to compare one for one",
    )
    sim.add_argument(
        "--rc-throttle",
        type=int,
        default=1000,
        metavar="PWM",
        help="the simulator's RC throttle input, us (default %(default)s, SITL's: the "
        "stick at minimum, so ArduPilot LOITER descends)",
    )
    sim.add_argument("--task", default="task1", help="built-in task or .toml file (default task1)")
    sim.add_argument(
        "--seed",
        type=int,
        help="first episode's target seed (default: the task's); "
        "episode i uses SEED+i, as `mavtrack eval`",
    )
    sim.add_argument("--episodes", type=int, default=1, help="episodes to fly (default 1)")
    sim.add_argument(
        "--sim-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="extra argument for the simulator (repeatable), e.g. "
        "--sim-arg=--target-rate --sim-arg=10",
    )
    out = p.add_argument_group("output")
    out.add_argument(
        "--record",
        metavar="PATH.rrd",
        help="write the flight to a Rerun file (one per episode: PATH-ep{i}.rrd when several)",
    )
    out.add_argument("--spawn", action="store_true", help="also stream to a new Rerun viewer")
    out.add_argument("--viewer", metavar="HOST:PORT", help="also stream to a running Rerun viewer")
    out.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    out.add_argument("-q", "--quiet", action="store_true", help="no status line or event log")
    p.set_defaults(func=run)


# --- configuration ------------------------------------------------------------------------


def _speedup(args: argparse.Namespace) -> float:
    if args.speedup is None:
        return DEFAULT_SIM_SPEEDUP if args.sim else 1.0
    try:
        k = float(args.speedup)
    except ValueError:
        raise CLIError(f"--speedup must be a number, got {args.speedup!r}") from None
    if not 0 < k < float("inf"):
        raise CLIError("--speedup must be a positive number")
    return k


def build_config(args: argparse.Namespace, policy: Any):
    """The :class:`mavtrack.fly.FlightConfig` for parsed arguments; CLIError if bad."""
    from mavtrack.fly import FailsafeConfig, FlightConfig, SafetyLimits
    from mavtrack.policy import policy_scales
    from sim.mavlink.protocol.geo import GeoPoint
    from sim.tracking import RewardParams

    scales = policy_scales(policy)
    if args.decision_period is not None:
        if not 0.05 <= args.decision_period <= 60:
            raise CLIError("--decision-period must be in [0.05, 60] s")
        scales = replace(scales, limits=replace(scales.limits, dt=args.decision_period))
    origin = None
    if args.origin:
        try:
            origin = GeoPoint.parse(args.origin)
        except ValueError as exc:
            raise CLIError(f"--origin: {exc}") from None
    steps = args.steps if args.steps is not None else (SIM_EPISODE_STEPS if args.sim else None)
    try:
        return FlightConfig(
            steps=steps,
            takeoff=args.takeoff or args.sim,
            altitude_m=args.alt,
            origin=origin,
            target_sysid=args.target_sysid,
            speedup=_speedup(args),
            stream_hz=args.stream_hz,
            telemetry_hz=args.telemetry_hz,
            scales=scales,
            reward_params=RewardParams(),
            safety=SafetyLimits(args.max_speed, args.fence_radius),
            failsafe=FailsafeConfig(
                telemetry_timeout_s=args.telemetry_timeout,
                target_timeout_s=args.target_timeout,
                lost_hold_s=args.lost_hold,
                heartbeat_timeout_s=args.heartbeat_timeout,
                heartbeat_grace_s=args.heartbeat_grace,
                resume_on_guided=args.resume_on_guided,
            ),
            exit_mode="land" if args.land_on_exit else args.exit_mode,
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def _identity(args: argparse.Namespace):
    from mavtrack.link import Identity

    try:
        return Identity(sysid=args.sysid, compid=args.compid)
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def _validate(args: argparse.Namespace) -> None:
    if args.sim and (args.udp or args.connect):
        raise CLIError("--sim starts its own simulator: drop --udp/--connect")
    if args.udp and args.connect:
        raise CLIError("give --udp or --connect, not both")
    if args.episodes < 1:
        raise CLIError("--episodes must be >= 1")
    if args.episodes > 1 and not args.sim:
        raise CLIError("--episodes needs --sim (a real flight is one episode)")
    if args.steps is not None and args.steps < 1:
        raise CLIError("--steps must be >= 1")
    if not 1 <= args.target_sysid <= 255:
        raise CLIError("--target-sysid must be in 1..255")
    if args.vehicle_sysid is not None and not 1 <= args.vehicle_sysid <= 254:
        raise CLIError("--vehicle-sysid must be in 1..254")
    if args.connect_timeout <= 0:
        raise CLIError("--connect-timeout must be positive")
    if args.land_on_exit and args.exit_mode not in ("auto", "land"):
        raise CLIError("--land-on-exit contradicts --exit-mode: give one")
    if not 800 <= args.rc_throttle <= 2200:
        raise CLIError("--rc-throttle must be in [800, 2200] us")
    if (args.spawn or args.viewer) and not args.record and args.episodes > 1:
        raise CLIError("live viewing streams one flight: use --episodes 1")
    if args.record or args.spawn or args.viewer:  # before any flight, not in the recorder
        from mavtrack.extras import require_extra

        flag = "--record" if args.record else "--spawn" if args.spawn else "--viewer"
        require_extra("record", f"mavtrack fly {flag}")
    if args.sim:
        from sim.tasks import TaskFileError, resolve_task

        try:
            resolve_task(args.task)
        except (TaskFileError, ValueError) as exc:
            raise CLIError(str(exc)) from None


# --- output ---------------------------------------------------------------------------------


class Output:
    """Status line (rich, live on a terminal) and event lines on stderr."""

    def __init__(self, quiet: bool) -> None:
        from rich.console import Console

        self.console = Console(stderr=True, highlight=False, soft_wrap=True)
        self.quiet = quiet
        self.live = None
        self._last_plain = -1e9

    def __enter__(self) -> Output:
        if not self.quiet and self.console.is_terminal:
            from rich.live import Live

            self.live = Live("", console=self.console, refresh_per_second=8, transient=True)
            self.live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.live is not None:
            self.live.__exit__(None, None, None)
            self.live = None

    def status(self, s) -> None:
        from mavtrack.fly.report import status_text

        if self.quiet:
            return
        if self.live is not None:
            self.live.update(status_text(s))
        elif s.t_s - self._last_plain >= 30.0:  # a line per 30 vehicle seconds off a terminal
            self._last_plain = s.t_s
            self.console.print(status_text(s))

    def event(self, ev) -> None:
        if self.quiet or (ev.kind == "statustext" and ev.level == "INFO"):
            return
        style = {"WARN": "yellow", "ERROR": "red"}.get(ev.level, "")
        self.console.print(
            f"[{style}]t {ev.t_s:8.2f} s  {ev.kind}: {ev.text}[/{style}]"
            if style
            else f"t {ev.t_s:8.2f} s  {ev.kind}: {ev.text}"
        )

    def print(self, *a: Any) -> None:
        self.console.print(*a)


# --- running --------------------------------------------------------------------------------


class _Signals:
    """SIGINT/SIGTERM ask the current controller to stop well (zero velocity, the exit mode)."""

    def __init__(self) -> None:
        self.controller = None
        self.received: str | None = None

    def __enter__(self) -> _Signals:
        self._old = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def _handle(self, signum: int, _frame: object) -> None:
        name = signal.Signals(signum).name
        if self.received is not None and self.controller is None:
            raise KeyboardInterrupt(name)
        self.received = name
        if self.controller is not None:
            self.controller.stop_request = name
        else:
            raise KeyboardInterrupt(name)

    def __exit__(self, *exc: object) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)


def _recorder(args: argparse.Namespace, episode: int, meta: dict[str, Any]):
    """A :class:`mavtrack.fly.recorder.RecorderProcess` for ``--record/--spawn/--viewer``."""
    if not (args.record or args.spawn or args.viewer):
        return None
    from mavtrack.fly.recorder import RecorderProcess

    path = args.record
    if path and args.episodes > 1:
        path = str(Path(path).with_suffix("")) + f"-ep{episode}.rrd"
    try:
        return RecorderProcess(path, spawn=args.spawn, connect=args.viewer, meta=meta)
    except RuntimeError as exc:
        raise FlyFailed(str(exc)) from None


def fly_once(
    args,
    config,
    policy,
    device: str,
    out: Output,
    signals: _Signals,
    episode: int,
    link=None,
    meta: dict[str, Any] | None = None,
):
    """Connect (or use ``link``), fly, close; returns the FlightResult."""
    from mavtrack.fly import FlightController
    from mavtrack.link import CompanionLink, LinkError

    if link is None:
        try:
            link = CompanionLink(
                device,
                _identity(args),
                baud=args.baud,
                vehicle_sysid=args.vehicle_sysid,
                signing_key=args.key,
            )
        except LinkError as exc:
            raise FlyFailed(str(exc)) from None
    link.on_warning = lambda text: out.event(_link_event(text))
    try:
        try:
            hb = link.connect(args.connect_timeout)
            if link.vehicle_signs and link.signing_key is None:
                link.check_heard()  # ArduPilot: accepted only on USB; else fail here, now
        except LinkError as exc:
            raise FlyFailed(str(exc)) from None
        if not args.quiet:
            out.print(
                f"mavtrack fly: vehicle {link.vehicle_sysid}/{link.vehicle_compid} "
                f"({link.modes.autopilot.value}, mode {link.modes.name(hb.custom_mode)}) on "
                f"{device}; we are {link.source_system}/{link.source_component}; policy "
                f"{getattr(policy, 'name', type(policy).__name__)}"
            )
        meta = dict(meta or {}) | {"connection": device, "autopilot": link.modes.autopilot.value}
        recorder = _recorder(args, episode, meta)
        controller = FlightController(
            link, config, policy, recorder=recorder, on_status=out.status, on_event=out.event
        )
        link.on_warning = lambda text: controller.event("link", text, "WARN")
        signals.controller = controller
        if signals.received is not None:
            controller.stop_request = signals.received
        result = None
        try:
            result = controller.run()
            result.link = link.link_stats()
        finally:
            signals.controller = None
            if recorder is not None:
                from mavtrack.fly.report import flight_dict

                d = flight_dict(result) if result is not None else {}
                recorder.close({k: v for k, v in d.items() if isinstance(v, int | float | str)})
        return result
    finally:
        link.close()


def _link_event(text: str):
    from mavtrack.fly.failsafe import Event

    return Event(0.0, 0.0, "link", text, "WARN")


class FlyFailed(Exception):
    """A runtime failure (no vehicle, bind error): ``mavtrack fly: error: ...``, exit 1."""


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except FlyFailed as exc:
        print(f"mavtrack fly: error: {exc}", file=sys.stderr)
        return 1


def _run(args: argparse.Namespace) -> int:
    from mavtrack.fly.report import flight_dict, metrics_table, summary_dict
    from mavtrack.link import connection_string
    from mavtrack.policy import AUTO, default_policy, load_policy
    from sim.tasks import resolve_task

    _validate(args)
    from mavtrack.cli.sim_cmd import signing_key

    args.key = signing_key(args)
    try:
        # the sim's task (pursuit takes its UAV limits); a real vehicle's target motion is
        # unknown: pursuit with the paper's limits
        task = resolve_task(args.task) if args.sim else None
        if args.policy == AUTO:
            firmware = args.autopilot if args.sim and args.vehicle_model == "firmware" else None
            args.policy = default_policy(task.name if task is not None else None, None, firmware)
        policy = load_policy(args.policy, task=task)
    except (ValueError, OSError) as exc:
        raise CLIError(str(exc)) from None
    config = build_config(args, policy)
    results = []
    with _Signals() as signals, Output(args.quiet or args.json) as out:
        if args.sim:
            results = _fly_sim(args, config, policy, out, signals)
        else:
            try:
                device = connection_string(args.udp, args.connect)
            except ValueError as exc:
                raise CLIError(str(exc)) from None
            results = [fly_once(args, config, policy, device, out, signals, 0)]
    rp = config.reward_params
    code = next((r.exit_code for r in results if r.exit_code != 0), 0)
    for r in results:
        if r.exit_code == 1:  # a runtime error: said on stderr also with --json
            print(f"mavtrack fly: error: {r.reason}", file=sys.stderr)
    if args.json:
        flights = [flight_dict(r, rp.capture_radius_m) for r in results]
        for f, r in zip(flights, results, strict=True):
            if r.sim_summary is not None:
                f["sim"] = r.sim_summary
        obj: dict[str, Any] = {"policy": getattr(policy, "name", args.policy), "exit_code": code}
        if args.sim:
            obj |= {
                "task": args.task,
                "seed": args.seed,
                "autopilot": args.autopilot,
                "vehicle_model": args.vehicle_model,
                "rc_throttle": args.rc_throttle,
                "speedup": config.speedup,
            }
        sc = config.scales
        obj["observation_scales"] = {
            "position_m": sc.position_m, "d_max_m": sc.d_max_m,
            **{k: getattr(sc.limits, k) for k in ("speed_min", "speed_max", "accel_max",
                                                  "turn_rate_max", "dt")},
        }  # fmt: skip
        obj |= {"summary": summary_dict(results, rp.capture_radius_m), "flights": flights}
        print(json.dumps(obj))
        return code
    from mavtrack.fly.report import flight_metrics

    rows = [
        (f"ep{i}" if len(results) > 1 else "flight", flight_metrics(r, rp.capture_radius_m))
        for i, r in enumerate(results)
    ]
    if len(results) > 1:
        rows.append(("mean", summary_dict(results, rp.capture_radius_m)))
    title = f"policy {getattr(policy, 'name', args.policy)}"
    if args.sim:
        title += (
            f", {args.task}, {len(results)} episode(s) over MAVLink ({args.autopilot}, "
            f"{args.vehicle_model} vehicle model)"
        )
    out.print(metrics_table(rows, title))
    for i, r in enumerate(results):
        c = r.counters
        vt = max(r.vehicle_time_s, 1e-9)
        out.print(
            f"{'ep' + str(i) + ': ' if len(results) > 1 else ''}{r.reason}; exit {r.exit_code}; "
            f"{c.decisions} decisions, {c.setpoints / vt:.1f} setpoints/s over {vt:.1f} s vehicle "
            f"time in {r.wall_time_s:.1f} s wall; invalid actions {c.invalid_actions}, fence "
            f"holds {c.fence_holds}, failsafes {c.failsafe_entries or 'none'}"
        )
        if r.link.get("datagrams"):
            out.print(_link_line(r.link))
    if args.record:
        where = args.record if len(results) == 1 else f"{args.record} (one file per episode)"
        out.print(f"recorded to {where}")
    return code


def _link_line(stats: dict[str, Any]) -> str:
    """``link: 1234 datagrams, 1000 messages; dropped: ...`` (what --json's "link" holds)."""
    from sim.mavlink.protocol.udp_input import COUNT_KEYS

    dropped = [f"{k.replace('_', ' ')} {stats[k]}" for k in COUNT_KEYS[2:] if stats.get(k)]
    where = f", locked to {stats['locked_to']}" if stats.get("locked_to") else ""
    return (
        f"link: {stats['datagrams']} datagrams, {stats['messages']} messages{where}; "
        f"dropped: {', '.join(dropped) or 'none'}"
    )


def _fly_sim(args, config, policy, out: Output, signals: _Signals) -> list:
    from mavtrack.fly.simchild import SimChild, SimChildConfig
    from mavtrack.link import CompanionLink, LinkError
    from sim.tasks import resolve_task

    base = args.seed if args.seed is not None else resolve_task(args.task).seed
    results = []
    for i in range(args.episodes):
        seed = base + i
        try:
            link = CompanionLink(
                "udpin:127.0.0.1:0",
                _identity(args),
                vehicle_sysid=args.vehicle_sysid,
                signing_key=args.key,
            )
        except LinkError as exc:
            raise FlyFailed(str(exc)) from None
        sim_args = list(args.sim_arg)
        if args.signing_key_file:
            sim_args += ["--signing-key-file", str(args.signing_key_file)]
        elif args.signing_key:
            sim_args += ["--signing-key", args.signing_key]
        child = SimChild(
            link.local_port,
            SimChildConfig(
                args.task,
                seed,
                config.speedup,
                args.autopilot,
                sim_args,
                vehicle_model=args.vehicle_model,
                rc_throttle=args.rc_throttle,
            ),
        )
        try:
            meta = {
                "task": args.task,
                "seed": seed,
                "episode": i,
                "policy": args.policy,
                "vehicle_model": args.vehicle_model,
            }
            result = fly_once(
                args,
                config,
                policy,
                f"sim (udpin:127.0.0.1:{link.local_port})",
                out,
                signals,
                i,
                link=link,
                meta=meta,
            )
        except FlyFailed as exc:
            log = child.stop()
            raise FlyFailed(f"{exc}\nsimulator: {' '.join(child.cmd)}\n{log.strip()}") from None
        except BaseException:
            child.stop()
            raise
        lines = [ln for ln in child.stop().splitlines() if ln.startswith("mavtrack sim: stopped")]
        result.sim_summary = lines[-1].removeprefix("mavtrack sim: ") if lines else None
        results.append(result)
        if result.exit_code != 0 or signals.received is not None:
            break
    return results
