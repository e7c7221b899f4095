"""``mavtrack sim``: the SITL-style MAVLink vehicle simulator (``docs/sim.md``)."""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
from pathlib import Path

from mavtrack.cli import CLIError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sim",
        help="run a MAVLink vehicle + moving target that GCS tools accept as a live copter",
        description=(
            "Simulate a copter (sysid 1) that answers as ArduPilot Copter or as PX4, flying as "
            "that autopilot's controllers do (--vehicle-model firmware) or the env's Eq. 1 "
            "dynamics (--vehicle-model ideal), and the task's moving target (sysid 2, "
            "GLOBAL_POSITION_INT and FOLLOW_TARGET). Like SITL it pushes MAVLink 2 to --udp; "
            "faults can be injected at set simulated times. See docs/sim.md."
        ),
    )
    link = p.add_argument_group("link")
    link.add_argument(
        "--udp",
        action="append",
        metavar="HOST:PORT",
        help="push to this address (udpout semantics; repeatable). "
        "Default 127.0.0.1:14550 unless only --listen is given",
    )
    link.add_argument(
        "--listen", metavar="[HOST:]PORT", help="also accept clients that send first here"
    )
    link.add_argument(
        "--bind",
        default="127.0.0.1",
        metavar="HOST",
        help="local address of the pushing socket (default %(default)s; use 0.0.0.0 to reach "
        "other hosts)",
    )
    add_signing_arguments(link, "sign everything, reject unsigned input")
    vehicle = p.add_argument_group("vehicle")
    vehicle.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="which autopilot the vehicle answers as: modes, heartbeat, rules, parameters "
        "(default %(default)s)",
    )
    vehicle.add_argument(
        "--vehicle-model",
        choices=("firmware", "ideal"),
        default="firmware",
        help="firmware: velocity shaped by the autopilot's acceleration/jerk limits, yaw "
        "slewed separately, PX4's MPC_XY_VEL_MAX cap, ArduCopter LOITER follows the RC "
        "throttle; ideal: the env's Eq. 1 exactly, LOITER/HOLD hover (default %(default)s)",
    )
    vehicle.add_argument(
        "--rc-throttle",
        type=float,
        default=1000.0,
        metavar="PWM",
        help="RC throttle input in us, as SITL's RC input (default %(default)g, the stick at "
        "minimum: ArduCopter LOITER then descends at PILOT_SPEED_DN); 1500 holds height "
        "(firmware model)",
    )
    vehicle.add_argument(
        "--sysid",
        type=int,
        default=1,
        metavar="N",
        help="the vehicle's MAVLink system id, 1-250 except the target's 2 (default %(default)s)",
    )
    vehicle.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="initial parameter value, e.g. COM_OF_LOSS_T=2 or GUID_TIMEOUT=5 (repeatable)",
    )
    world = p.add_argument_group("world")
    world.add_argument(
        "--task",
        default="task1",
        help="built-in task name or a .toml task file (default %(default)s)",
    )
    world.add_argument("--seed", type=int, help="target noise seed (default: the task's seed)")
    world.add_argument(
        "--target-start",
        choices=("airborne", "boot"),
        default="airborne",
        help="when the target starts moving: when the first takeoff completes (default), "
        "or at once",
    )
    world.add_argument(
        "--home",
        default="-35.363261,149.165230,584",
        metavar="LAT,LON[,ALT]",
        help="geodetic position of the local NED origin, degrees and metres AMSL "
        "(default: ArduPilot SITL's CMAC, %(default)s)",
    )
    clock = p.add_argument_group("clock and rates")
    clock.add_argument(
        "--speedup",
        default="1",
        metavar="K",
        help="simulated seconds per wall second (default %(default)s); 'max' runs as fast as "
        "the CPU allows",
    )
    clock.add_argument(
        "--lockstep",
        action="store_true",
        help="advance only on MAV_CMD_USER_1 (31010) STEP commands, param1 = ticks",
    )
    clock.add_argument(
        "--physics-hz", type=float, default=50.0, help="physics tick rate, Hz (default %(default)g)"
    )
    clock.add_argument(
        "--target-rate",
        type=float,
        default=4.0,
        help="target broadcast rate, Hz (TGT_RATE, default %(default)g)",
    )
    clock.add_argument(
        "--rate",
        action="append",
        default=[],
        metavar="SR0_GROUP=HZ",
        help="initial stream rate, e.g. SR0_POSITION=10 (repeatable)",
    )
    clock.add_argument("--duration", type=float, metavar="S", help="stop after S simulated seconds")
    faults = p.add_argument_group(
        "fault injection", "times are simulated seconds since boot (the same at any --speedup)"
    )
    faults.add_argument(
        "--drop-target-after",
        type=float,
        metavar="S",
        help="the target stops broadcasting (heartbeat, GLOBAL_POSITION_INT, FOLLOW_TARGET)",
    )
    faults.add_argument(
        "--freeze-telemetry-after",
        type=float,
        metavar="S",
        help="position, attitude and velocity telemetry stop; heartbeats go on",
    )
    faults.add_argument(
        "--silence-after",
        type=float,
        metavar="S",
        help="the vehicle sends nothing more, heartbeats included (a lost link); it still "
        "obeys what it hears",
    )
    faults.add_argument(
        "--refuse-arm",
        action="store_true",
        help="refuse every arm request (ArduPilot: FAILED, PX4: TEMPORARILY_REJECTED)",
    )
    faults.add_argument(
        "--mode-change-after",
        nargs=2,
        metavar=("S", "MODE"),
        help="a pilot takes over: switch to MODE at S, e.g. LOITER (ArduPilot) or POSCTL (PX4)",
    )
    out = p.add_argument_group("output")
    out.add_argument("--json", metavar="PATH", help="write the exit summary as JSON ('-': stdout)")
    out.add_argument("-v", "--verbose", action="store_true", help="log every routine event")
    out.add_argument("-q", "--quiet", action="store_true", help="log warnings and the summary only")
    p.set_defaults(func=run)


def add_signing_arguments(group: argparse._ArgumentGroup, effect: str) -> None:
    """``--signing-key HEX`` / ``--signing-key-file FILE`` (``mavtrack sim`` and ``fly``);
    read them with :func:`signing_key`."""
    group.add_argument(
        "--signing-key",
        metavar="HEX",
        help=f"MAVLink 2 signing key, 64 hex digits: {effect}",
    )
    group.add_argument(
        "--signing-key-file",
        type=Path,
        metavar="FILE",
        help="read the signing key (64 hex digits) from FILE instead (not visible in ps)",
    )


def signing_key(args: argparse.Namespace) -> bytes | None:
    """The 32-byte key of ``--signing-key`` / ``--signing-key-file``; None; CLIError."""
    from sim.mavlink.protocol.dialect import parse_signing_key

    if args.signing_key and args.signing_key_file:
        raise CLIError("give --signing-key or --signing-key-file, not both")
    text = args.signing_key
    if args.signing_key_file:
        try:
            text = args.signing_key_file.read_text(encoding="ascii")
        except (OSError, UnicodeDecodeError) as exc:
            raise CLIError(f"cannot read {args.signing_key_file}: {exc}") from None
    if text is None:
        return None
    try:
        return parse_signing_key(text)
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def build_config(args: argparse.Namespace):
    """The :class:`sim.mavlink.server.SimConfig` for parsed arguments; CLIError if bad."""
    from sim.mavlink.clock import parse_speedup
    from sim.mavlink.link import is_loopback, parse_address
    from sim.mavlink.persona import persona
    from sim.mavlink.protocol.geo import GeoPoint
    from sim.mavlink.server import MAX_SYSID, SimConfig, make_faults
    from sim.mavlink.services.heartbeat import TARGET_SYSID
    from sim.mavlink.services.telemetry import STREAM_GROUPS
    from sim.tasks import TaskFileError, resolve_task

    try:
        task = resolve_task(args.task)
    except (TaskFileError, ValueError) as exc:
        raise CLIError(str(exc)) from None
    try:
        listen = parse_address(args.listen) if args.listen else None
        push_specs = args.udp if args.udp else ([] if listen else ["127.0.0.1:14550"])
        push = [parse_address(s) for s in push_specs]
        home = GeoPoint.parse(args.home)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    for host, _ in push:
        if is_loopback(args.bind) and not is_loopback(host):
            raise CLIError(
                f"--udp {host} is not a loopback address; the pushing socket binds to "
                f"{args.bind}: add --bind 0.0.0.0 (or this host's address) to reach it"
            )
    try:
        speedup = parse_speedup(args.speedup)  # math.inf for 'max'
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    rates: dict[str, float] = {}
    for item in args.rate:
        name, sep, value = item.partition("=")
        name = name.strip().upper()
        if not sep or name not in STREAM_GROUPS:
            raise CLIError(f"--rate expects one of {', '.join(STREAM_GROUPS)}=HZ, got {item!r}")
        try:
            rates[name] = float(value)
        except ValueError:
            raise CLIError(f"--rate {item!r}: not a number") from None
        if not 0.0 <= rates[name] <= 50.0:
            raise CLIError(f"--rate {item!r}: rate must be in [0, 50] Hz")
    if not 0.0 <= args.target_rate <= 50.0:
        raise CLIError("--target-rate must be in [0, 50] Hz")
    if not 1.0 <= args.physics_hz <= 1000.0:
        raise CLIError("--physics-hz must be in [1, 1000]")
    if not (math.isfinite(args.rc_throttle) and 800.0 <= args.rc_throttle <= 2200.0):
        raise CLIError(f"--rc-throttle must be a PWM in [800, 2200] us, got {args.rc_throttle:g}")
    if args.duration is not None and not args.duration > 0:
        raise CLIError("--duration must be positive")
    if not 1 <= args.sysid <= MAX_SYSID or args.sysid == TARGET_SYSID:
        raise CLIError(
            f"--sysid must be in 1..{MAX_SYSID} and not {TARGET_SYSID} (the target's), "
            f"got {args.sysid}"
        )
    for flag in ("drop_target_after", "freeze_telemetry_after", "silence_after"):
        value = getattr(args, flag)
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise CLIError(f"--{flag.replace('_', '-')} must be a time >= 0 s, got {value}")
    params: dict[str, float] = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        try:
            params[name.strip().upper()] = float(value)
        except ValueError:
            raise CLIError(f"--param expects NAME=VALUE, got {item!r}") from None
        if not sep or not name.strip():
            raise CLIError(f"--param expects NAME=VALUE, got {item!r}")
    mode_change = None
    if args.mode_change_after:
        at_text, mode_name = args.mode_change_after
        try:
            at = float(at_text)
        except ValueError:
            raise CLIError(
                f"--mode-change-after S MODE: S must be a number, got {at_text!r}"
            ) from None
        mode_change = (at, mode_name)
        try:
            make_faults(
                SimConfig(autopilot=args.autopilot, mode_change_after=mode_change),
                persona(args.autopilot),
            )
        except ValueError as exc:
            raise CLIError(f"--mode-change-after: {exc}") from None
    return SimConfig(
        task=task,
        push=push,
        listen=listen,
        bind_host=args.bind,
        speedup=speedup,
        lockstep=args.lockstep,
        physics_hz=args.physics_hz,
        home=home,
        signing_key=signing_key(args),
        seed=args.seed,
        target_start=args.target_start,
        target_rate_hz=args.target_rate,
        duration_s=args.duration,
        rates_hz=rates,
        autopilot=args.autopilot,
        sysid=args.sysid,
        drop_target_after_s=args.drop_target_after,
        freeze_telemetry_after_s=args.freeze_telemetry_after,
        silence_after_s=args.silence_after,
        refuse_arm=args.refuse_arm,
        mode_change_after=mode_change,
        params=params,
        vehicle_model=args.vehicle_model,
        rc_throttle_us=args.rc_throttle,
    )


def run(args: argparse.Namespace) -> int:
    from sim.mavlink.events import log
    from sim.mavlink.server import SimServer

    config = build_config(args)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s", "%H:%M:%S"))
    saved = (log.level, log.propagate)
    log.addHandler(handler)
    log.setLevel(logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO)
    log.propagate = False
    try:
        try:
            server = SimServer(config)
        except (OSError, ValueError) as exc:
            raise CLIError(str(exc)) from None
        print(server.status_line(), file=sys.stderr, flush=True)
        # Both signals stop the loop cleanly. SIGINT gets its own handler because a
        # process started in the background of a non-interactive shell inherits SIGINT
        # ignored, and Python then never raises KeyboardInterrupt.
        previous = {
            signal.SIGTERM: signal.signal(signal.SIGTERM, lambda *_: server.stop("SIGTERM")),
            signal.SIGINT: signal.signal(signal.SIGINT, lambda *_: server.stop("interrupted")),
        }
        try:
            summary = server.run()
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)
            server.close()
    finally:
        log.removeHandler(handler)
        log.setLevel(saved[0])
        log.propagate = saved[1]
    print(f"mavtrack sim: {summary.one_line()}", file=sys.stderr, flush=True)
    if args.json == "-":
        print(summary.to_json())
    elif args.json:
        Path(args.json).write_text(summary.to_json() + "\n", encoding="utf-8")
    return 0
