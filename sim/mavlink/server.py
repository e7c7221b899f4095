"""The ``mavtrack sim`` process: a vehicle (sysid 1 by default) and a target (sysid 2) on
one link. The vehicle answers as ArduPilot Copter or as PX4 (its
:class:`~sim.mavlink.persona.Persona`), and faults can be injected at set simulated times
(:class:`Faults`).

One thread runs everything: wait on the sockets until the next physics tick is due (the
clock says when), handle every datagram, run the due ticks. Each tick moves the vehicle
(:class:`~sim.mavlink.vehicle.Vehicle`) and the target
(:class:`~sim.mavlink.target.TargetEmulator`) and sends what is due in simulated time.

Lockstep protocol (``--lockstep``): simulated time stands still until a COMMAND_LONG
MAV_CMD_USER_1 (31010, "STEP") arrives with param1 = the number of physics ticks to run
(a positive integer, at most :data:`MAX_STEP_TICKS`). The ticks run at once, with their
telemetry, and then the STEP is ACKed MAV_RESULT_ACCEPTED with ``result_param2`` = the
simulated time in ms. A setpoint sent before a STEP is flown from its first tick.
Everything else (parameters, commands, REQUEST_MESSAGE) is answered at once, and a
HEARTBEAT also goes out every wall-clock second so that clients keep the link.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sim.dynamics import SPEED, Limits
from sim.mavlink.clock import Clock, LockstepClock, RealTimeClock, make_clock
from sim.mavlink.events import EventLog, log
from sim.mavlink.link import Address, LinkWriter, UdpLink, parse_datagram
from sim.mavlink.persona import Persona, Result, persona
from sim.mavlink.protocol.dialect import mavlink, new_mav, new_signing
from sim.mavlink.protocol.geo import DEFAULT_HOME, GeoPoint, ned_to_geo, to_e7
from sim.mavlink.services.command import (
    ALREADY_ACKED,
    CommandReply,
    CommandRequest,
    CommandService,
    finite,
)
from sim.mavlink.services.heartbeat import (
    HEARTBEAT_PERIOD_S,
    TARGET_COMPID,
    TARGET_SYSID,
    VEHICLE_COMPID,
    target_heartbeat,
    vehicle_heartbeat,
)
from sim.mavlink.services.mission import MISSION_MESSAGES, MissionService
from sim.mavlink.services.param import ParamService, ParamSpec, ParamTable
from sim.mavlink.services.setpoint import SetpointService
from sim.mavlink.services.telemetry import (
    BUILDERS,
    DATA_STREAM_GROUPS,
    DEFAULT_RATES_HZ,
    KINEMATIC_MESSAGES,
    STREAM_GROUPS,
    TelemetryStreams,
    VehicleSnapshot,
    rate_due,
)
from sim.mavlink.target import TargetEmulator
from sim.mavlink.vehicle import FORCE_DISARM_MAGIC, Vehicle, VehicleParams
from sim.tasks import Task, resolve_task

MAV_CMD_STEP = mavlink.MAV_CMD_USER_1
"""Lockstep STEP command: param1 = physics ticks to run."""
MAX_STEP_TICKS = 100_000
MAX_INTERVAL_US = 60_000_000
"""Longest SET_MESSAGE_INTERVAL accepted (60 s; MESSAGE_INTERVAL carries an int32)."""

PARAM_MESSAGES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})
ROUTINE_MODE_CHANGES = frozenset({"command", "takeoff done", "landed", "rtl home"})
"""Mode changes that are logged but not counted as anomalies (offboard loss and a pilot
taking over are)."""
MAX_SYSID = 250
"""Highest vehicle system id accepted (MAVLink's 251-255 are GCS and tool ids by custom)."""


VEHICLE_SYSID_DEFAULT = 1
MAX_LAG_S = 0.2
"""Most simulated time the real-time loop runs in one catch-up batch (see SlippingClock)."""


class SlippingClock(Clock):
    """A real-time clock that lets simulated time slip instead of jumping.

    When the server was starved (the host did not schedule it) and finds itself more than
    ``max_lag_s`` of simulated time behind, the excess is dropped: simulated time slows
    down, as a SITL vehicle's does on a slow host. Running the whole backlog in one batch
    instead would stamp every setpoint that queued meanwhile with the old time, and time
    out a controller that sent them in time (PX4's COM_OF_LOSS_T, GUID_TIMEOUT).
    """

    def __init__(self, inner: Clock, max_lag_s: float = MAX_LAG_S) -> None:
        self.inner = inner
        self.max_lag_s = max_lag_s
        self.name = inner.name
        self.slipped_s = 0.0
        self.slips = 0

    def sim_time(self, simulated_s: float) -> float:
        t = self.inner.sim_time(simulated_s) - self.slipped_s
        excess = t - simulated_s - self.max_lag_s
        if excess > 0:
            self.slipped_s += excess
            self.slips += 1
            t -= excess
        return t

    def wall_wait_s(self, next_tick_s: float, simulated_s: float) -> float | None:
        return self.inner.wall_wait_s(next_tick_s + self.slipped_s, simulated_s + self.slipped_s)

    def start(self) -> None:
        self.inner.start()
        self.slipped_s = 0.0
        self.slips = 0

    def describe(self) -> str:
        return self.inner.describe()


@dataclass
class SimConfig:
    """Everything ``mavtrack sim`` needs; the CLI flags map one to one."""

    task: str | Task = "task1"
    """Built-in task name or ``.toml`` path: the vehicle's start and the target's motion."""
    push: list[Address] = field(default_factory=lambda: [("127.0.0.1", 14550)])
    """Addresses the link pushes to (udpout semantics)."""
    listen: Address | None = None
    """Address that accepts clients that speak first (udpin semantics)."""
    bind_host: str = "127.0.0.1"
    """Local address of the pushing socket."""
    speedup: float | str = 1.0
    """Simulated seconds per wall second; ``"max"`` runs as fast as possible."""
    lockstep: bool = False
    """Advance only on STEP commands (module docstring)."""
    physics_hz: float = 50.0
    home: GeoPoint = DEFAULT_HOME
    """Geodetic position of the local NED origin (HOME_POSITION)."""
    signing_key: bytes | None = None
    """32-byte MAVLink 2 signing key: unsigned or badly signed input is rejected."""
    seed: int | None = None
    """Target noise seed; default: the task's seed."""
    target_start: str = "airborne"
    """``"airborne"``: the target starts moving when the first takeoff completes (its
    step 0 is the start of an env episode); ``"boot"``: at simulated time 0."""
    target_rate_hz: float = 4.0
    duration_s: float | None = None
    """Stop after this much simulated time (None: run until stopped)."""
    rates_hz: dict[str, float] = field(default_factory=dict)
    """Overrides of the SR0_* stream rates."""
    autopilot: str = "ardupilot"
    """The vehicle's persona: ``"ardupilot"`` (Copter) or ``"px4"``."""
    sysid: int = VEHICLE_SYSID_DEFAULT
    """The vehicle's MAVLink system id (SYSID_THISMAV / MAV_SYS_ID); not the target's 2."""
    drop_target_after_s: float | None = None
    """Fault: the target stops broadcasting (heartbeat and positions) at this sim time."""
    freeze_telemetry_after_s: float | None = None
    """Fault: position, attitude and velocity telemetry stop at this sim time; heartbeats,
    SYS_STATUS, EXTENDED_SYS_STATE and HOME_POSITION go on."""
    silence_after_s: float | None = None
    """Fault: the vehicle sends nothing more from this sim time (a lost downlink); it still
    hears and obeys. Lockstep STEP ACKs still go out."""
    refuse_arm: bool = False
    """Fault: every arm request is refused (ArduPilot FAILED, PX4 TEMPORARILY_REJECTED)."""
    mode_change_after: tuple[float, str] | None = None
    """Fault: (time, mode name): a pilot switches the vehicle to that mode at that time."""
    params: dict[str, float] = field(default_factory=dict)
    """Initial parameter values by name (as PARAM_SET would set them, checked the same)."""
    vehicle_model: str = "firmware"
    """``"firmware"``: the autopilot's shaping, yaw slew, caps and LOITER stick
    (:mod:`sim.mavlink.firmware_model`); ``"ideal"``: Eq. 1 exactly."""
    rc_throttle_us: float = 1000.0
    """RC throttle input, µs (SITL's default 1000, the minimum); ArduPilot LOITER
    follows it in the firmware model."""


def make_params(config: SimConfig, vp: VehicleParams, who: Persona) -> ParamTable:
    """The parameter set: the persona's own (GUID_TIMEOUT, ... or COM_OF_LOSS_T, ...), the
    Eq. 1 limits, stream and target rates, and the read-only system id."""
    specs = [
        ParamSpec(b.name, getattr(vp, b.field) / b.scale, b.min, b.max, b.unit, b.description)
        for b in who.params
    ]
    limits = vp.limits
    specs += [
        ParamSpec("LIM_SPEED_MAX", limits.speed_max, 0.5, 50.0, "m/s", "Eq. 1 speed bound"),
        ParamSpec("LIM_ACCEL_MAX", limits.accel_max, 0.1, 20.0, "m/s/s", "Eq. 1 |n| bound"),
        ParamSpec(
            "LIM_YAWRATE_MAX", limits.turn_rate_max, 0.1, 10.0, "rad/s", "Eq. 1 |omega| bound"
        ),
    ]
    for group in STREAM_GROUPS:
        rate = config.rates_hz.get(group, DEFAULT_RATES_HZ[group])
        specs.append(
            ParamSpec(group, rate, 0.0, 50.0, "Hz", f"rate of {', '.join(STREAM_GROUPS[group])}")
        )
    specs.append(
        ParamSpec("TGT_RATE", config.target_rate_hz, 0.0, 50.0, "Hz", "target broadcast rate")
    )
    specs.append(
        ParamSpec(
            who.sysid_param, config.sysid, config.sysid, config.sysid, "", "vehicle system id",
            read_only=True,
        )
    )  # fmt: skip
    return ParamTable(specs)


@dataclass(frozen=True)
class Faults:
    """Fault injection at simulated times (seconds since boot); None: never."""

    drop_target_after_s: float | None = None
    freeze_telemetry_after_s: float | None = None
    silence_after_s: float | None = None
    refuse_arm: bool = False
    mode_change_after_s: float | None = None
    mode_change_to: int | None = None

    @staticmethod
    def due(at_s: float | None, now_s: float) -> bool:
        return at_s is not None and now_s >= at_s - 1e-9


def make_faults(config: SimConfig, who: Persona) -> Faults:
    """Validated :class:`Faults` of ``config``; ValueError names the bad field."""
    for name in ("drop_target_after_s", "freeze_telemetry_after_s", "silence_after_s"):
        value = getattr(config, name)
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a time >= 0 s, got {value}")
    at, mode = None, None
    if config.mode_change_after is not None:
        at, name = config.mode_change_after
        if not (math.isfinite(at) and at >= 0):
            raise ValueError(f"mode change time must be >= 0 s, got {at}")
        mode = who.modes.parse(name)
        if who.mode(mode) is None:
            flown = ", ".join(who.mode_name(m) for m in who.behaviours)
            raise ValueError(f"{who.name} mode {name!r} is not simulated (choose {flown})")
    return Faults(
        config.drop_target_after_s,
        config.freeze_telemetry_after_s,
        config.silence_after_s,
        config.refuse_arm,
        at,
        mode,
    )


@dataclass
class SimSummary:
    """What a run did; printed on exit and written by ``--json``."""

    sim_time_s: float
    wall_time_s: float
    ticks: int
    real_time_factor: float
    datagrams_in: int
    messages_in: int
    messages_out: int
    events: dict[str, int]
    vehicle: dict[str, Any]
    target: dict[str, Any]
    reason: str
    clock_slipped_s: float = 0.0
    """Simulated time dropped because the host starved the loop (SlippingClock)."""

    def to_json(self) -> str:
        return json.dumps(self.__dict__, indent=2, sort_keys=True)

    def one_line(self) -> str:
        routine = (
            "commands_accepted", "setpoints", "setpoints_held", "steps", "gcs_heartbeats",
            "ignored_messages",
        )  # fmt: skip
        problems = {k: n for k, n in self.events.items() if k not in routine}
        probs = ", ".join(f"{k}={n}" for k, n in sorted(problems.items())) or "none"
        v = self.vehicle
        return (
            f"stopped ({self.reason}) after {self.sim_time_s:.1f} s simulated in "
            f"{self.wall_time_s:.1f} s wall ({self.real_time_factor:.1f}x), {self.ticks} ticks; "
            f"in {self.messages_in} msgs / {self.datagrams_in} datagrams, out {self.messages_out}; "
            f"vehicle {v['mode']} {'armed' if v['armed'] else 'disarmed'} at "
            f"N {v['north_m']:.1f} E {v['east_m']:.1f} alt {v['alt_m']:.1f} m; anomalies: {probs}"
            + (
                f"; clock slipped {self.clock_slipped_s:.2f} s (host too slow)"
                if self.clock_slipped_s > 0
                else ""
            )
        )


class SimServer:
    """The simulated vehicle and target on a UDP link; :meth:`run` serves until stopped."""

    def __init__(
        self,
        config: SimConfig,
        clock: Clock | None = None,
        wall: Callable[[], float] = time.monotonic,
        logger: logging.Logger = log,
    ) -> None:
        if not (math.isfinite(config.physics_hz) and 1.0 <= config.physics_hz <= 1000.0):
            raise ValueError(f"physics rate must be in [1, 1000] Hz, got {config.physics_hz}")
        if config.target_start not in ("airborne", "boot"):
            raise ValueError("target_start must be 'airborne' or 'boot'")
        if not 1 <= config.sysid <= MAX_SYSID or config.sysid == TARGET_SYSID:
            raise ValueError(
                f"vehicle sysid must be in [1, {MAX_SYSID}] and not the target's "
                f"{TARGET_SYSID}, got {config.sysid}"
            )
        self.persona = persona(config.autopilot)
        self.faults = make_faults(config, self.persona)
        self.sysid = config.sysid
        self.config = config
        self.task = resolve_task(config.task)
        self.clock = clock or make_clock(config.speedup, config.lockstep)
        if isinstance(self.clock, RealTimeClock):
            self.clock = SlippingClock(self.clock)
        self.wall = wall
        self.dt = 1.0 / config.physics_hz
        self.events = EventLog(logger, wall=wall)
        self.link = UdpLink(config.push, config.listen, config.bind_host)
        self.signing = new_signing(config.signing_key)
        self.vehicle_writer = LinkWriter(self.link)
        self.target_writer = LinkWriter(self.link)
        self.mav = new_mav(self.sysid, VEHICLE_COMPID, self.signing)
        self.mav.file = self.vehicle_writer
        self.target_mav = new_mav(TARGET_SYSID, TARGET_COMPID, self.signing)
        self.target_mav.file = self.target_writer
        self.parser = new_mav(0, 0, self.signing)
        if config.signing_key is not None and self.persona.unsigned_accepted:
            accepted = self.persona.unsigned_accepted
            self.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in accepted

        if not (math.isfinite(config.rc_throttle_us) and 800.0 <= config.rc_throttle_us <= 2200.0):
            raise ValueError(f"RC throttle must be in [800, 2200] us, got {config.rc_throttle_us}")
        vp = VehicleParams(
            limits=self.task.uav_limits,
            rc_throttle_us=config.rc_throttle_us,
            **self.persona.vehicle_defaults,
        )
        self.vehicle = Vehicle(self.task.uav.state(), vp, self.persona, config.vehicle_model)
        self.vehicle.arming_refused = self.faults.refuse_arm
        self.target = TargetEmulator(self.task, config.seed)
        self.params = make_params(config, vp, self.persona)
        self.params.on_change.append(self._apply_param)
        self.streams = TelemetryStreams({g: self.params.get(g) for g in STREAM_GROUPS})
        self.commands = CommandService(self.mav, self.events)
        self.param_service = ParamService(self.mav, self.params, self.events)
        self.missions = MissionService(self.mav)
        self.setpoints = SetpointService(self.vehicle, self.events)
        self._register_commands()
        for name, value in config.params.items():
            self._initial_param(name, value)

        self.ticks = 0
        self._logged_mode_changes = 0
        self.fault_log: list[tuple[float, str]] = []
        """(sim time, what) of every fault that took effect."""
        self.datagrams_in = 0
        self.messages_in = 0
        self._next_wall_heartbeat = wall()
        self._stop = threading.Event()
        self._wall_start = wall()
        self.stop_reason = "stopped"
        if self.target_start_boot:
            self.target.start(0.0, self.vehicle.state)
        self._apply_faults()

    # --- configuration ------------------------------------------------------------------

    @property
    def target_start_boot(self) -> bool:
        return self.config.target_start == "boot"

    @property
    def time_s(self) -> float:
        return self.ticks * self.dt

    def _apply_param(self, name: str, value: float) -> None:
        """Make a parameter change take effect; ValueError refuses it (e.g. bad limits)."""
        vp = self.vehicle.params
        lim = vp.limits
        binding = self.persona.binding(name)
        if binding is not None:
            if binding.integer and value != int(value):
                raise ValueError(f"{name} takes whole numbers")
            setattr(vp, binding.field, value * binding.scale)
        elif name == "LIM_SPEED_MAX":
            vp.limits = Limits(lim.speed_min, value, lim.accel_max, lim.turn_rate_max, lim.dt)
        elif name == "LIM_ACCEL_MAX":
            vp.limits = Limits(lim.speed_min, lim.speed_max, value, lim.turn_rate_max, lim.dt)
        elif name == "LIM_YAWRATE_MAX":
            vp.limits = Limits(lim.speed_min, lim.speed_max, lim.accel_max, value, lim.dt)
        elif name in STREAM_GROUPS:
            self.streams.set_group_rate(name, value)

    def _initial_param(self, name: str, value: float) -> None:
        """``SimConfig.params``: set as PARAM_SET would; ValueError if unknown or refused."""
        if name not in self.params.specs:
            known = ", ".join(self.params.order)
            raise ValueError(
                f"no parameter {name!r} in the {self.persona.name} persona (known: {known})"
            )
        if not self.params.set(name, value):
            spec = self.params.specs[name]
            limits = f"{spec.min:g}..{spec.max:g}" + (", read-only" if spec.read_only else "")
            raise ValueError(f"parameter {name} = {value:g} refused ({limits})")

    def _register_commands(self) -> None:
        reg = self.commands.register
        reg(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, self._cmd_arm)
        reg(mavlink.MAV_CMD_DO_SET_MODE, self._cmd_set_mode)
        reg(
            mavlink.MAV_CMD_NAV_TAKEOFF,
            lambda r: int(self.vehicle.takeoff(r.param(7), self.config.home.alt_m)),
        )
        reg(mavlink.MAV_CMD_NAV_LAND, lambda r: int(self.vehicle.land()))
        reg(
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
            lambda r: int(self.vehicle.set_mode(self.persona.modes.rtl)),
        )
        reg(mavlink.MAV_CMD_REQUEST_MESSAGE, self._cmd_request_message)
        reg(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, self._cmd_autopilot_version)
        reg(mavlink.MAV_CMD_GET_HOME_POSITION, self._cmd_home_position)
        reg(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, self._cmd_set_message_interval)
        reg(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, self._cmd_get_message_interval)
        reg(MAV_CMD_STEP, self._cmd_step)

    # --- command handlers ---------------------------------------------------------------

    def _cmd_arm(self, req: CommandRequest) -> int:
        p1, p2 = req.param(1), req.param(2)
        if not finite(p1) or p1 not in (0.0, 1.0):
            return mavlink.MAV_RESULT_DENIED
        return int(self.vehicle.arm(p1 == 1.0, force=p2 == FORCE_DISARM_MAGIC))

    def _cmd_set_mode(self, req: CommandRequest) -> int:
        """DO_SET_MODE: ArduPilot param2 = mode; PX4 param2 = main, param3 = sub mode."""
        p1, p2, p3 = req.param(1), req.param(2), req.param(3)
        if not finite(p1, p2, p3) or not all(0 <= p <= 255 for p in (p1, p2, p3)):
            return mavlink.MAV_RESULT_DENIED
        return self._set_mode(self.persona.mode_from_do_set_mode(p1, p2, p3))

    def _set_mode(self, wanted: int | Result) -> int:
        if isinstance(wanted, Result):
            return int(wanted)
        return int(self.vehicle.set_mode(wanted))

    def _snapshot(self) -> VehicleSnapshot:
        return VehicleSnapshot(self.vehicle, self.config.home, self.time_s)

    def _ack_then_send(self, req: CommandRequest, msg_id: int) -> CommandReply:
        """ACK the request, then send the message it asked for (ArduPilot's order)."""
        accepted = CommandReply(mavlink.MAV_RESULT_ACCEPTED)
        self.commands.ack(req.command, accepted, req.src_system, req.src_component)
        self._send_telemetry(msg_id, self._snapshot())
        return ALREADY_ACKED

    def _cmd_request_message(self, req: CommandRequest) -> CommandReply | int:
        p1 = req.param(1)
        if not finite(p1) or int(p1) not in BUILDERS:
            return mavlink.MAV_RESULT_UNSUPPORTED
        return self._ack_then_send(req, int(p1))

    def _send_telemetry(self, msg_id: int, snap: VehicleSnapshot) -> None:
        """Send one telemetry message, unless a fault froze it."""
        if msg_id in KINEMATIC_MESSAGES and self._telemetry_frozen:
            return
        self.mav.send(BUILDERS[msg_id](self.mav, snap))

    def _cmd_autopilot_version(self, req: CommandRequest) -> CommandReply:
        return self._ack_then_send(req, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    def _cmd_home_position(self, req: CommandRequest) -> CommandReply:
        """The deprecated GET_HOME_POSITION (410), still sent by some GCSs."""
        return self._ack_then_send(req, mavlink.MAVLINK_MSG_ID_HOME_POSITION)

    def _cmd_set_message_interval(self, req: CommandRequest) -> int:
        p1, p2 = req.param(1), req.param(2)
        if not finite(p1, p2) or not 0 <= p1 <= 0xFFFF or not -1 <= p2 <= MAX_INTERVAL_US:
            return mavlink.MAV_RESULT_DENIED
        ok = self.streams.set_interval(int(p1), p2)
        return mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED

    def _cmd_get_message_interval(self, req: CommandRequest) -> int:
        p1 = req.param(1)
        if not finite(p1) or not 0 <= p1 <= 0xFFFF:
            return mavlink.MAV_RESULT_DENIED
        self.mav.send(self.mav.message_interval_encode(int(p1), self.streams.interval_us(int(p1))))
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_step(self, req: CommandRequest) -> CommandReply | int:
        if not isinstance(self.clock, LockstepClock):
            return mavlink.MAV_RESULT_UNSUPPORTED
        n = req.param(1)
        if not finite(n) or n != int(n) or not 1 <= n <= MAX_STEP_TICKS:
            return mavlink.MAV_RESULT_DENIED
        self.clock.request(int(n) * self.dt)
        self.run_due_ticks()
        reply = CommandReply(mavlink.MAV_RESULT_ACCEPTED, round(self.time_s * 1000))
        muted, self.vehicle_writer.muted = self.vehicle_writer.muted, False
        try:  # the simulator's own control channel: a silenced vehicle can still be stepped
            self.commands.ack(req.command, reply, req.src_system, req.src_component)
        finally:
            self.vehicle_writer.muted = muted
        return ALREADY_ACKED

    # --- message handling ---------------------------------------------------------------

    def handle_datagram(self, data: bytes, sock: str, sender: Address) -> None:
        self.datagrams_in += 1
        parsed = parse_datagram(self.parser, data)
        for kind, detail in parsed.errors:
            self.events.note(kind, f"from {sender[0]}:{sender[1]}: {detail}")
        for msg in parsed.messages:
            self.messages_in += 1
            if sock == "listen":
                self.link.add_client(sender)
            try:
                self.handle_message(msg)
            except Exception as exc:  # never let one message take the server down
                self.events.note("handler_error", f"{msg.get_type()}: {exc!r}", logging.ERROR)

    def _for_vehicle(self, msg: mavlink.MAVLink_message) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts in (0, self.sysid) and tc in (0, VEHICLE_COMPID):
            return True
        self.events.count("not_for_vehicle")
        return False

    def handle_message(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        # A companion computer shares the vehicle's sysid with its own compid (191): only
        # a heartbeat claiming the vehicle's or the target's own (sysid, compid) clashes.
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT" and src in (
            (self.sysid, VEHICLE_COMPID),
            (TARGET_SYSID, TARGET_COMPID),
        ):
            self.events.note("sysid_clash", f"a heartbeat from {src[0]}/{src[1]}")
            return
        if kind == "HEARTBEAT":
            self.events.count("gcs_heartbeats")
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_vehicle(msg):
                self.commands.handle(msg)
        elif kind in PARAM_MESSAGES:
            if self._for_vehicle(msg):
                self.param_service.handle(msg)
        elif kind in MISSION_MESSAGES:
            if self._for_vehicle(msg):
                self.missions.handle(msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_vehicle(msg):
                self.setpoints.handle(msg)
        elif kind == "REQUEST_DATA_STREAM":
            if self._for_vehicle(msg):
                self._request_data_stream(msg)
        elif kind == "SET_MODE":
            if msg.target_system in (0, self.sysid):
                wanted = self.persona.mode_from_set_mode(msg.base_mode, msg.custom_mode)
                self.commands.ack(
                    self.persona.set_mode_ack_command,
                    CommandReply(self._set_mode(wanted)),
                    msg.get_srcSystem(),
                    msg.get_srcComponent(),
                )
        else:
            self.events.count("ignored_messages")
        self._log_mode_changes()

    def _request_data_stream(self, msg: mavlink.MAVLink_message) -> None:
        """ArduPilot ``GCS_Common.cpp`` ``handle_request_data_stream``: set the stream's
        SR rate, then ``initialise_message_intervals_for_stream``, which overwrites the
        interval of every message in it, SET_MESSAGE_INTERVAL's included. start_stop
        other than 0 or 1 is ignored. PX4 has no handler for it (ignored)."""
        if not self.persona.request_data_stream:
            self.events.count("ignored_messages")
            return
        if msg.start_stop not in (0, 1):
            return
        groups = DATA_STREAM_GROUPS.get(msg.req_stream_id, ())
        rate = float(msg.req_message_rate) if msg.start_stop else 0.0
        for group in groups:
            self.params.set(group, min(rate, 50.0))
            self.streams.reset_group(group)

    # --- ticks --------------------------------------------------------------------------

    @property
    def _telemetry_frozen(self) -> bool:
        return Faults.due(self.faults.freeze_telemetry_after_s, self.time_s)

    def _apply_faults(self) -> None:
        """Make the faults due at the present simulated time take effect (once each)."""
        f, now = self.faults, self.time_s

        def fire(what: str) -> None:
            self.fault_log.append((now, what))
            self.events.note("fault_injected", f"{what} at {now:.2f} s")

        if Faults.due(f.drop_target_after_s, now) and not self.target_writer.muted:
            self.target_writer.muted = True
            fire("target dropped")
        if Faults.due(f.silence_after_s, now) and not self.vehicle_writer.muted:
            self.vehicle_writer.muted = True
            fire("vehicle silenced")
        if Faults.due(f.freeze_telemetry_after_s, now) and not any(
            w == "telemetry frozen" for _, w in self.fault_log
        ):
            fire("telemetry frozen")
        if Faults.due(f.mode_change_after_s, now) and not any(
            w.startswith("pilot") for _, w in self.fault_log
        ):
            assert f.mode_change_to is not None
            self.vehicle.enter_mode(f.mode_change_to, "pilot")
            fire(f"pilot switched to {self.persona.mode_name(f.mode_change_to)}")
            self._log_mode_changes()

    def _log_mode_changes(self) -> None:
        changes = self.vehicle.mode_changes
        for t, mode, reason in changes[self._logged_mode_changes :]:
            name = self.persona.mode_name(mode)
            if reason in ROUTINE_MODE_CHANGES:
                self.events.logger.info("mode %s at %.2f s (%s)", name, t, reason)
            else:  # a failsafe or a pilot: counted, and a warning
                self.events.note(f"mode_{reason.replace(' ', '_')}", f"{name} at {t:.2f} s")
        self._logged_mode_changes = len(changes)

    def tick(self) -> None:
        """One physics tick: move, then send whatever is due at the new time."""
        v = self.vehicle
        v.step(self.dt)
        self.ticks += 1
        now = self.time_s
        v.time_s = now
        self._apply_faults()
        self._log_mode_changes()
        if not self.target.started and v.airborne_time_s is not None:
            self.target.start(now, v.state)
        self.target.advance(now, v.state)
        hz = self.config.physics_hz
        if rate_due(self.ticks, 1.0 / HEARTBEAT_PERIOD_S, hz):
            self.send_heartbeats()
        snap = self._snapshot()
        for msg_id in self.streams.due(self.ticks, hz):
            self._send_telemetry(msg_id, snap)
        if rate_due(self.ticks, self.params.get("TGT_RATE"), hz):
            self.send_target()

    def send_heartbeats(self) -> None:
        self._next_wall_heartbeat = self.wall() + HEARTBEAT_PERIOD_S
        # The target's first: a client that mistook it for a vehicle would lock onto it.
        # (In lockstep, a wall-clock second without any heartbeat sends one more.)
        self.target_mav.send(target_heartbeat(self.target_mav))
        self.mav.send(vehicle_heartbeat(self.mav, self.vehicle))

    def send_target(self) -> None:
        """GLOBAL_POSITION_INT and FOLLOW_TARGET of the target, from sysid 2."""
        now = self.time_s
        s = self.target.state_at(now)
        vn, ve = TargetEmulator.velocity_ne(s)
        p = ned_to_geo(float(s[1]), float(s[0]), 0.0, self.config.home)
        ms = int(now * 1000.0) & 0xFFFFFFFF
        hdg = float(s[2])
        lat, lon = to_e7(p.lat_deg), to_e7(p.lon_deg)
        self.target_mav.send(
            self.target_mav.global_position_int_encode(
                ms, lat, lon, round(p.alt_m * 1000), 0,
                round(vn * 100), round(ve * 100), 0,
                round(math.degrees(hdg) * 100) % 36000,
            )
        )  # fmt: skip
        q = [math.cos(hdg / 2), 0.0, 0.0, math.sin(hdg / 2)]
        self.target_mav.send(
            self.target_mav.follow_target_encode(
                int(now * 1000.0), 0b011, lat, lon, p.alt_m,
                [vn, ve, 0.0], [0.0] * 3, q, [0.0] * 3, [0.0] * 3, 0,
            )
        )  # fmt: skip

    def run_due_ticks(self, max_ticks: int = MAX_STEP_TICKS) -> int:
        """Run the ticks the clock allows now (at most ``max_ticks``); returns how many."""
        horizon = self.clock.sim_time(self.time_s)
        if self.config.duration_s is not None:
            horizon = min(horizon, self.config.duration_s)
        n = 0
        while (self.ticks + 1) * self.dt <= horizon + 1e-9 and n < max_ticks:
            self.tick()
            n += 1
        return n

    # --- the loop -----------------------------------------------------------------------

    def stop(self, reason: str = "stopped") -> None:
        """Ask :meth:`run` to return (thread-safe; also from a signal handler)."""
        self.stop_reason = reason
        self._stop.set()

    def status_line(self) -> str:
        cfg, t = self.config, self.task
        push = ", ".join(f"{h}:{p}" for h, p in cfg.push) or "-"
        local = self.link.push_local
        listen = self.link.listen_local
        return (
            f"mavtrack sim: vehicle {self.sysid}/{VEHICLE_COMPID} + target "
            f"{TARGET_SYSID}/{TARGET_COMPID} ({t.name}, {t.motion.name}, seed {self.target.seed}); "
            f"{self.persona.name} persona; pushing to {push}"
            + (f" from {local[0]}:{local[1]}" if local else "")
            + (f"; listening on {listen[0]}:{listen[1]}" if listen else "")
            + f"; {self.config.physics_hz:g} Hz physics, {self.clock.describe()}; "
            f"signing {'on' if cfg.signing_key else 'off'}; {cfg.vehicle_model} vehicle model"
            + (
                f", RC throttle {cfg.rc_throttle_us:g} us"
                if cfg.vehicle_model == "firmware" and self.persona.name == "ardupilot"
                else ""
            )
            + "; home "
            f"{cfg.home.lat_deg:.6f},{cfg.home.lon_deg:.6f},{cfg.home.alt_m:g}"
        )

    def run(self) -> SimSummary:
        """Serve until :meth:`stop`, Ctrl-C, or ``duration_s`` of simulated time.

        Simulated time starts here (not when the server was built), and the sockets are
        read between every two physics ticks, also while catching up: a command is
        answered within a tick, as an autopilot's main loop reads its links every loop
        (ArduPilot's scheduler runs ``GCS::update_receive`` each 400 Hz loop), never
        after a batch of simulated seconds.
        """
        self._wall_start = self.wall()
        if self.ticks == 0:
            self.clock.start()
        lockstep = isinstance(self.clock, LockstepClock)
        if lockstep:
            self.send_heartbeats()
        try:
            while not self._stop.is_set():
                if (
                    self.config.duration_s is not None
                    and self.time_s >= self.config.duration_s - 1e-9
                ):
                    self.stop_reason = "duration reached"
                    break
                wait = self.clock.wall_wait_s((self.ticks + 1) * self.dt, self.time_s)
                if lockstep:
                    wait = max(0.0, self._next_wall_heartbeat - self.wall())
                wait = 0.2 if wait is None else min(wait, 0.2)
                for data, sock, sender in self.link.poll(wait):
                    self.handle_datagram(data, sock, sender)
                if lockstep:
                    if self.wall() >= self._next_wall_heartbeat:
                        self.send_heartbeats()
                        self._next_wall_heartbeat = self.wall() + HEARTBEAT_PERIOD_S
                else:
                    for _ in range(max(1, round(1.0 / self.dt))):
                        if self._stop.is_set() or not self.run_due_ticks(max_ticks=1):
                            break
                        for data, sock, sender in self.link.poll(0.0):
                            self.handle_datagram(data, sock, sender)
        except KeyboardInterrupt:
            self.stop_reason = "interrupted"
        return self.summary()

    def summary(self) -> SimSummary:
        wall = max(self.wall() - self._wall_start, 1e-9)
        v = self.vehicle
        n, e, _ = v.position_ned()
        tgt = self.target.state_at(self.time_s)
        events = dict(self.events.counts)
        if self.link.send_errors:
            events["send_errors"] = self.link.send_errors
        return SimSummary(
            sim_time_s=round(self.time_s, 6),
            wall_time_s=round(wall, 6),
            ticks=self.ticks,
            real_time_factor=round(self.time_s / wall, 3),
            datagrams_in=self.datagrams_in,
            messages_in=self.messages_in,
            messages_out=self.mav.total_packets_sent + self.target_mav.total_packets_sent,
            events=events,
            vehicle={
                "autopilot": self.persona.name,
                "model": v.model,
                "sysid": self.sysid,
                "mode": v.mode_name,
                "mode_changes": [
                    {"t_s": round(t, 6), "mode": self.persona.mode_name(m), "reason": r}
                    for t, m, r in v.mode_changes
                ],
                "faults": [{"t_s": round(t, 6), "what": w} for t, w in self.fault_log],
                "last_setpoint_s": (
                    round(v.last_setpoint_s, 6) if math.isfinite(v.last_setpoint_s) else None
                ),
                "armed": v.armed,
                "landed_state": v.landed_state.name,
                "north_m": round(n, 3),
                "east_m": round(e, 3),
                "alt_m": round(v.alt_m, 3),
                "heading_rad": round(v.heading_rad, 6),
                "speed_m_s": round(float(v.state[SPEED]), 6),
            },
            target={
                "north_m": round(float(tgt[1]), 3),
                "east_m": round(float(tgt[0]), 3),
                "steps": self.target.step_index,
            },
            reason=self.stop_reason,
            clock_slipped_s=round(getattr(self.clock, "slipped_s", 0.0), 6),
        )

    def close(self) -> None:
        self.link.close()
