"""The flight loop: the phases of a flight, one thread, in vehicle time.

:meth:`FlightController.run` is the flight: :meth:`~FlightController.prepare` (exit plan,
telemetry rates, arena frame, a first fix, the vehicle's parameters), then
:meth:`~FlightController.takeoff` or :meth:`~FlightController.wait_for_pilot`, then
:meth:`~FlightController.track`, then :meth:`~FlightController.stop_vehicle` and the
parameter restore. What differs between ArduPilot and PX4 (takeoff sequence, velocity
mode entry, setpoint fields, parameter checks, exit modes) is the
:class:`~mavtrack.fly.autopilots.base.Autopilot` of the vehicle's family.

One loop pass per input or deadline:

- every parsed message updates the state through a link hook (so nothing is lost while
  a command waits for its ACK): the vehicle clock, the vehicle's fix and attitude, its
  mode and armed state, the target's fixes, the received telemetry rates;
- at each decision time t_k = t_0 + k dt the state is projected to t_k, step k's
  distance and Eq. 9 reward are taken, and (no failsafe) the policy acts on the env's
  exact Eq. 4 observation; its action becomes a setpoint (:mod:`.setpoints`);
- the current setpoint is re-sent at ``stream_hz`` (20 Hz) of vehicle time in between,
  so GUID_TIMEOUT and PX4's offboard loss never fire in normal flight; a decision's
  setpoint goes out first in its pass and takes the stream slot of t_k;
- a 1 Hz companion HEARTBEAT; the rate watchdog (:mod:`.rates`);
- the failsafes of :mod:`.failsafe`, highest priority first.

The episode is steps 1..T after t_0 = the moment the takeoff completed (or, without
``--takeoff``, the pilot handed over in GUIDED/OFFBOARD), matching the env's episode
whose step 0 is the start.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from mavtrack.fly.autopilots import ExitPlan, driver_for
from mavtrack.fly.clock import VehicleClock
from mavtrack.fly.failsafe import (
    EXIT_ERROR,
    EXIT_HEARTBEAT_LOST,
    EXIT_OK,
    EXIT_OVERRIDE,
    EXIT_TARGET_LOST,
    Counters,
    Event,
    Failsafe,
    Inputs,
    assess,
)
from mavtrack.fly.flight import FlightConfig, FlightError, FlightResult, Status
from mavtrack.fly.rates import EventRate, RateWatchdog
from mavtrack.fly.setpoints import Setpoint, decide_setpoint
from mavtrack.fly.state import ArenaFrame, VehicleEstimate
from mavtrack.fly.target import TargetTracker
from mavtrack.link.companion import CommandRefused, CompanionLink, LinkError
from mavtrack.policy import Policy
from sim.dynamics import HEADING
from sim.mavlink.protocol.client import ClientTimeout
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.modes import is_armed
from sim.tracking import distance, los_angle, observation
from sim.tracking import reward_terms as eq9_terms

LANDED_IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
MSG_HOME_POSITION = mavlink.MAVLINK_MSG_ID_HOME_POSITION
RECORD_TELEMETRY_HZ = 5.0
"""Measured telemetry rows recorded per vehicle second (between decisions)."""
HEARTBEAT_WALL_FLOOR_S = 3.0
"""Before tracking, at a speedup above 1: wall seconds without a heartbeat before the
heartbeat grace can end a flight (``FlightController._heartbeat_gone``)."""
RATE_REQUEST_WALL_S = (1.0, 2.0, 3.0)
"""Wall seconds to wait for each SET_MESSAGE_INTERVAL ACK before the flight (a vehicle
still starting up, e.g. a simulator on a busy host, may be slow to answer the first)."""
MSG_GPI = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
MSG_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
USED_MESSAGES = frozenset(
    getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
    for name in (
        "HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "EXTENDED_SYS_STATE", "HOME_POSITION",
        "COMMAND_ACK", "PARAM_VALUE", "STATUSTEXT", "FOLLOW_TARGET",
    )
)  # fmt: skip
"""What the controller reads; on UDP other frames (and frames of systems other than the
vehicle and the target) are not even decoded."""
TIMESTAMPED = frozenset({"GLOBAL_POSITION_INT", "ATTITUDE", "LOCAL_POSITION_NED"})


class FlightController:
    """Flies ``policy`` over ``link`` (module docstring). :meth:`run` returns the result."""

    def __init__(
        self,
        link: CompanionLink,
        config: FlightConfig,
        policy: Policy,
        recorder: Any = None,
        on_status: Callable[[Status], None] | None = None,
        on_event: Callable[[Event], None] | None = None,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        if link.modes is None:
            raise ValueError("connect the link first")
        self.link = link
        self.cfg = config
        self.policy = policy
        self.recorder = recorder
        self.on_status = on_status
        self.on_event = on_event
        self.wall = wall
        self.wall0 = wall()
        self.clock = VehicleClock(config.speedup, wall)
        self.modes = link.modes
        self.autopilot = driver_for(link.modes)
        self.limits = config.scales.limits
        self.safety = config.safety
        """``config.safety`` with the vehicle's own speed cap (PX4 MPC_XY_VEL_MAX) folded in."""
        self.exit_plan: ExitPlan | None = None
        self.ended_in: str | None = None
        self.hold_alt_m: float | None = None
        """The height tracking holds (the takeoff altitude, or where the pilot handed over)."""
        self.rates = RateWatchdog(
            {
                MSG_GPI: ("GLOBAL_POSITION_INT", config.telemetry_hz),
                MSG_ATTITUDE: ("ATTITUDE", config.telemetry_hz),
            }
        )
        self.tracking_gpi = 0
        self._rates_warned = False
        self._hold_stream = False
        """While set, each stream slot re-sends a hold built at the current nose."""
        self.frame: ArenaFrame | None = None
        self.estimate: VehicleEstimate | None = None
        self.tracker: TargetTracker | None = None
        self.counters = Counters()
        self.events: list[Event] = []
        self.stop_request: str | None = None
        # vehicle state from the link
        self.mode: int | None = None
        self.armed = False
        self.landed_state: int | None = None
        self.heartbeat_t = -math.inf
        self.heartbeat_wall = wall()
        """Wall time of the last vehicle heartbeat (:meth:`_heartbeat_gone`)."""
        self.telemetry_t = -math.inf
        self.home_msg: Any = None
        self.expected_mode: int | None = None
        # commanding
        self.stream: Setpoint | None = None
        self.stream_enabled = False
        self.next_stream_t = 0.0
        self.next_decision_t: float | None = None
        """While tracking: the vehicle time of the next decision (its setpoint takes the
        stream slot it falls in)."""
        self.next_heartbeat_t = 0.0
        self.next_status_wall = 0.0
        self.phase = "connecting"
        self.failsafe = Failsafe.OK
        self.failsafe_since = 0.0
        self.step = 0
        self.decision_rate = EventRate()
        self.stream_rate = EventRate()
        self.last_distance: float | None = None
        self.last_input_wall = wall()
        self._next_rec_t = -math.inf
        self._last_setpoint_t: float | None = None
        self.airborne_t: float | None = None
        self.tracked_s = 0.0
        self.track_t0: float | None = None
        link.add_hook(self._on_message)
        link.only_parse(set(USED_MESSAGES), {link.vehicle_sysid, config.target_sysid})
        stamped = [m for t in TIMESTAMPED if (m := link.latest(t)) is not None]
        if stamped:  # anchor vehicle time on what connect() already received
            self.clock.observe(max(stamped, key=lambda m: m._timestamp).time_boot_ms)
        hb = link.latest("HEARTBEAT")  # the one connect() found
        if hb is not None:
            self._on_heartbeat(hb)

    # --- input --------------------------------------------------------------------------

    def _on_message(self, msg: Any) -> None:
        self.last_input_wall = self.wall()
        src, comp, kind = msg.get_srcSystem(), msg.get_srcComponent(), msg.get_type()
        link = self.link
        if src == link.vehicle_sysid and comp == link.vehicle_compid:
            if kind in TIMESTAMPED and self.clock.observe(msg.time_boot_ms):
                self.heartbeat_t = self.clock.now()  # a heartbeat came before the first stamp
            if kind == "HEARTBEAT":
                self._on_heartbeat(msg)
            elif kind == "GLOBAL_POSITION_INT":
                t = msg.time_boot_ms * 1e-3
                self.telemetry_t = t
                self.rates.on_message(MSG_GPI, self.clock.now())
                if self.track_t0 is not None and self.phase == "tracking":
                    self.tracking_gpi += 1
                if self.estimate is not None:
                    self.estimate.on_global_position(msg, t)
                    fix = self.estimate.fix
                    if self.recorder is not None and fix is not None and t >= self._next_rec_t:
                        self._next_rec_t = t + 1.0 / RECORD_TELEMETRY_HZ
                        self.recorder.log_telemetry(t, self.estimate.state_at(t), fix.vn, fix.ve)
            elif kind == "ATTITUDE":
                self.rates.on_message(MSG_ATTITUDE, self.clock.now())
                if self.estimate is not None:
                    self.estimate.on_attitude(msg, msg.time_boot_ms * 1e-3)
            elif kind == "EXTENDED_SYS_STATE":
                self.landed_state = msg.landed_state
            elif kind == "HOME_POSITION":
                self.home_msg = msg
            elif kind == "STATUSTEXT":
                self.event("statustext", msg.text, "WARN" if msg.severity <= 4 else "INFO")
        elif src == self.cfg.target_sysid and self.tracker is not None:
            fix = self.tracker.on_message(msg, self.clock.now())
            if fix is not None and self.recorder is not None:
                self.recorder.log_target_report(fix.t_s, fix.x, fix.y)

    def _on_heartbeat(self, msg: Any) -> None:
        self.heartbeat_t = self.clock.now()
        self.heartbeat_wall = self.wall()
        self.armed = is_armed(msg.base_mode)
        if msg.custom_mode != self.mode:
            self.note_mode(msg.custom_mode)

    def note_mode(self, custom_mode: int, how: str = "") -> None:
        """The vehicle is in ``custom_mode`` (a heartbeat said so, or an ACK: ``how``)."""
        old = "-" if self.mode is None else self.modes.name(self.mode)
        self.mode = custom_mode
        self.event("mode", f"{old} -> {self.modes.name(custom_mode)}{' ' + how if how else ''}")

    def event(self, kind: str, text: str, level: str = "INFO") -> Event:
        t = self.clock.now()
        ev = Event(t, self.wall() - self.wall0, kind, text, level)
        self.events.append(ev)
        if self.recorder is not None:
            self.recorder.log_event(t, kind, text, level)
        if self.on_event is not None:
            self.on_event(ev)
        return ev

    # --- output -------------------------------------------------------------------------

    def stream_hold(self) -> None:
        """Stream hold setpoints from now on, each at the nose of the moment (PX4 wants
        a stream before OFFBOARD; a frozen heading would turn the vehicle on entry)."""
        self.stream = Setpoint.hold(self._nose())
        self.stream_enabled = True
        self._hold_stream = True

    def _nose(self) -> float:
        return self.estimate.nose_rad if self.estimate is not None else 0.0

    def _send_setpoint(self, sp: Setpoint) -> None:
        now = self.clock.now()
        self.autopilot.send_setpoint(self, sp, int(now * 1000))
        self.counters.setpoints += 1
        if self.phase == "tracking" and self._last_setpoint_t is not None:
            gap = now - self._last_setpoint_t
            self.counters.max_setpoint_gap_s = max(self.counters.max_setpoint_gap_s, gap)
        self._last_setpoint_t = now
        self.stream_rate.add(now)
        self.next_stream_t = now + 1.0 / self.cfg.stream_hz

    def _service(self) -> None:
        """Send a due stream slot, receive, then send the rest that is due: heartbeat,
        status. The re-send goes first: it needs no new input, and a burst of telemetry
        to parse would delay it."""
        self._stream_if_due()
        self.link.poll()
        now = self.clock.now()
        if self.link.identity.heartbeat_hz > 0 and now >= self.next_heartbeat_t:
            self.link.send_heartbeat()
            self.next_heartbeat_t = now + 1.0 / self.link.identity.heartbeat_hz
        self._stream_if_due()  # the poll may have moved the clock past a slot
        self._watch_rates(now)
        wall = self.wall()
        if self.on_status is not None and wall >= self.next_status_wall:
            self.next_status_wall = wall + self.cfg.status_period_s
            self.on_status(self.status())

    def _stream_if_due(self) -> None:
        """Re-send the current setpoint if its stream slot has come. Phase-locked slots: a
        late send does not push the later ones back; a slot missed entirely (more than a
        period late) is skipped and counted."""
        now = self.clock.now()
        if self._stream_due_at() is not None and now >= self.next_stream_t:
            period = 1.0 / self.cfg.stream_hz
            slot = self.next_stream_t
            missed = int((now - slot) / period)
            self.counters.missed_stream_slots += missed
            if self._hold_stream:
                self.stream = Setpoint.hold(self._nose())
            self._send_setpoint(self.stream)
            self.next_stream_t = slot + (missed + 1) * period

    def _watch_rates(self, now: float) -> None:
        """Re-assert the telemetry rates the watchdog finds fallen (:mod:`.rates`); the
        first time, say so (once a flight)."""
        low = []
        for msg_id, measured, _first in self.rates.due(now):
            self._ask_rate(msg_id)
            low.append(f"{self.rates.streams[msg_id].name} at {measured:.1f} Hz")
        if low and not self._rates_warned:
            self._rates_warned = True
            self.event(
                "rates",
                f"{', '.join(low)}, asked {self.cfg.telemetry_hz:g} Hz (another GCS's "
                "REQUEST_DATA_STREAM?): asking again whenever it falls",
                "WARN",
            )

    def _ask_rate(self, msg_id: int) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL without waiting (its ACK comes through the hooks)."""
        self.link.send_command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / self.cfg.telemetry_hz
        )

    def pump_for(self, vehicle_s: float) -> None:
        """Serve the link for ``vehicle_s`` vehicle seconds."""
        t_end = self.clock.now() + vehicle_s
        self._pump_until(lambda: self.clock.now() >= t_end, None, "", False, False)

    def _stream_due_at(self) -> float | None:
        """Vehicle time of the next stream re-send; None when nothing streams or when the
        slot falls within half a period before the next decision: that decision's new
        setpoint is sent in it (no stale re-send just before it)."""
        if not self.stream_enabled or self.stream is None:
            return None
        nd = self.next_decision_t
        if nd is not None and self.next_stream_t > nd - 0.5 / self.cfg.stream_hz:
            return None
        return self.next_stream_t

    def _wait(self, until_t: float) -> None:
        """Block for input until vehicle time ``until_t`` or the next stream/heartbeat slot."""
        deadlines = [until_t, self.next_heartbeat_t]
        if (slot := self._stream_due_at()) is not None:
            deadlines.append(slot)
        wall_s = self.clock.wall_until(min(deadlines))
        wall_s = min(wall_s, self.cfg.status_period_s, 0.2)
        self.link.wait_input(wall_s)

    def _pump_until(
        self,
        cond: Callable[[], bool],
        timeout_t: float | None,
        what: str,
        interruptible: bool = True,
        check_heartbeat: bool = True,
    ) -> None:
        """Serve the link until ``cond()``; FlightError after ``timeout_t`` vehicle seconds,
        KeyboardInterrupt on a stop request (unless not ``interruptible``: when stopping)."""
        deadline = None if timeout_t is None else self.clock.now() + timeout_t
        while not cond():
            if interruptible and self.stop_request is not None:
                raise KeyboardInterrupt(self.stop_request)
            if check_heartbeat:
                self._check_heartbeat()
            self._service()
            if cond():  # what just came in may be it: do not wait a pass for it
                return
            now = self.clock.now()
            if deadline is not None and now > deadline:
                raise FlightError(f"timed out after {timeout_t:g} s (vehicle time) {what}")
            self._wait(now + 0.05)

    def _heartbeat_gone(self, now: float) -> bool:
        """No heartbeat for ``heartbeat_grace_s`` of vehicle time. Before tracking starts,
        with a speedup above 1 (a simulator), the gap must also last
        :data:`HEARTBEAT_WALL_FLOOR_S` of wall time: vehicle time is extrapolated from the
        wall clock between stamps, and a simulator that stalls for a second while it is
        still starting (cold caches, a busy host) is not a lost vehicle. From the first
        decision on, the grace is vehicle time alone, the same at any speedup."""
        fs = self.cfg.failsafe
        if now - self.heartbeat_t <= fs.heartbeat_grace_s:
            return False
        if self.track_t0 is None and self.clock.speedup > 1.0:
            return self.wall() - self.heartbeat_wall > HEARTBEAT_WALL_FLOOR_S
        return True

    def _check_heartbeat(self) -> None:
        now = self.clock.now()
        if self._heartbeat_gone(now):
            raise FlightError(
                f"vehicle heartbeat lost for {now - self.heartbeat_t:.1f} s on {self.link.device}"
            )

    def status(self) -> Status:
        now = self.clock.now()
        fix = self.estimate.fix if self.estimate is not None else None
        return Status(
            phase=self.phase,
            t_s=now,
            step=self.step,
            steps=self.cfg.steps,
            mode="-" if self.mode is None else self.modes.name(self.mode),
            armed=self.armed,
            failsafe=self.failsafe.value,
            distance_m=self.last_distance,
            decision_hz=self.decision_rate.hz(now),
            stream_hz=self.stream_rate.hz(now),
            alt_m=None if fix is None else fix.rel_alt_m,
        )

    # --- phases -------------------------------------------------------------------------

    def prepare(self) -> None:
        """The exit plan (a bad --exit-mode fails here, before any command), the telemetry
        rates, the arena frame, a first fix, the vehicle's parameters (PX4 MPC_XY_VEL_MAX)."""
        self.phase = "preparing"
        try:
            self.exit_plan = self.autopilot.exit_mode(self.cfg.exit_mode)
        except ValueError as exc:
            raise FlightError(f"--exit-mode {self.cfg.exit_mode}: {exc}") from None
        self._request_rates()
        if self.cfg.origin is not None:
            self.frame = ArenaFrame(self.cfg.origin, "--origin")
        else:
            for _ in range(5):
                self.link.request_message(MSG_HOME_POSITION)
                try:
                    self._pump_until(
                        lambda: self.home_msg is not None,
                        1.0 * self.cfg.speedup,
                        "waiting for HOME_POSITION",
                    )
                    break
                except FlightError:
                    continue
            if self.home_msg is None:
                raise FlightError(
                    f"no HOME_POSITION from vehicle {self.link.vehicle_sysid} (asked 5 times "
                    "with MAV_CMD_REQUEST_MESSAGE 242): give the arena origin with --origin LAT,LON"
                )
            self.frame = ArenaFrame.from_home_position(self.home_msg)
        o = self.frame.origin
        self.event(
            "frame", f"arena origin {o.lat_deg:.7f},{o.lon_deg:.7f} from {self.frame.source}"
        )
        self.estimate = VehicleEstimate(self.frame, self.cfg.course_speed_m_s)
        self.tracker = TargetTracker(
            self.frame, self.cfg.target_sysid, self.cfg.failsafe.target_timeout_s
        )
        last = self.link.latest("GLOBAL_POSITION_INT")
        if last is not None:
            self.estimate.on_global_position(last, last.time_boot_ms * 1e-3)
        att = self.link.latest("ATTITUDE")
        if att is not None:
            self.estimate.on_attitude(att, att.time_boot_ms * 1e-3)
        self._pump_until(lambda: self.estimate.fix is not None, 10.0, "waiting for a position fix")
        self.autopilot.check_parameters(self)
        cap = self.autopilot.speed_cap_m_s
        if cap is not None and cap < self.limits.speed_max:
            mine = self.safety.max_speed_m_s
            capped = cap if mine is None else min(mine, cap)
            self.safety = replace(self.safety, max_speed_m_s=capped)

    def _request_rates(self) -> None:
        """SET_MESSAGE_INTERVAL for GLOBAL_POSITION_INT and ATTITUDE, each ACK waited for
        in wall time (:data:`RATE_REQUEST_WALL_S`); a refusal is said, a missing ACK is
        left to the rate watchdog, which asks again while the rate is low."""
        names = {MSG_GPI: "GLOBAL_POSITION_INT", MSG_ATTITUDE: "ATTITUDE"}
        hz = self.cfg.telemetry_hz
        for msg_id, name in names.items():
            ack = None
            for wait_s in RATE_REQUEST_WALL_S:
                try:
                    ack = self.link.command(
                        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                        float(msg_id),
                        1e6 / hz,
                        timeout_s=wait_s,
                    )
                    break
                except ClientTimeout:
                    continue
            if ack is None:
                self.event(
                    "rates",
                    f"no ACK for {hz:g} Hz of {name} in {sum(RATE_REQUEST_WALL_S):g} s wall: "
                    "the rate watchdog will ask again",
                    "WARN",
                )
            elif not ack.accepted:
                self.event(
                    "rates",
                    f"vehicle refused {hz:g} Hz of {name} (MAV_RESULT {ack.result})",
                    "WARN",
                )
        self.rates.start(self.clock.now())

    def _airborne(self) -> bool:
        """At the tracking altitude (within 1 m) and no longer climbing; notes the fix's
        time, which is the episode's t_0 (``mavtrack sim`` starts its target then)."""
        fix = self.estimate.fix if self.estimate else None
        if fix is None:
            return False
        done = fix.rel_alt_m >= self.cfg.altitude_m - 1.0 and abs(fix.climb_m_s) < 0.2
        if done and self.airborne_t is None:
            self.airborne_t = fix.t_s
        return done

    def takeoff(self) -> None:
        """Mode, arm, climb to the tracking altitude; every ACK checked."""
        self.phase = "takeoff"
        if self.armed:
            raise FlightError(
                "--takeoff needs a disarmed vehicle on the ground; it is armed "
                "(fly without --takeoff to take over a flying vehicle)"
            )
        alt = self.cfg.altitude_m
        wall_start = self.wall()
        self.autopilot.takeoff(self, alt)
        self.event("takeoff", f"climbing to {alt:g} m")
        timeout = self.cfg.takeoff_timeout_s or alt / 1.0 + 30.0
        self._pump_until(self._airborne, timeout, f"climbing to {alt:g} m")
        self.autopilot.enter_velocity_mode(self)
        self.track_t0 = self.airborne_t
        self.hold_alt_m = alt
        self.takeoff_wall_s = self.wall() - wall_start
        self.event(
            "airborne",
            f"at {self.estimate.fix.rel_alt_m:.1f} m in {self.takeoff_wall_s:.2f} s wall",
        )

    def wait_for_pilot(self) -> None:
        """Without ``--takeoff``: armed, airborne and in GUIDED/OFFBOARD, set by the pilot."""
        self.phase = "waiting for pilot"
        self.event(
            "waiting",
            f"for the pilot to arm, take off and switch to {self.modes.name(self.modes.offboard)}",
        )
        needs_stream = self.autopilot.needs_stream_before_offboard

        def ready() -> bool:
            fix = self.estimate.fix
            flying = fix is not None and (self.landed_state == LANDED_IN_AIR or fix.rel_alt_m > 2.0)
            if needs_stream and self.armed and flying and not self.stream_enabled:
                # PX4 refuses OFFBOARD unless setpoints already stream.
                self.stream_hold()
                self.event("stream", "streaming hold setpoints so the pilot can engage OFFBOARD")
            return self.armed and flying and self.mode == self.modes.offboard

        self._pump_until(ready, self.cfg.pilot_timeout_s, "waiting for the pilot")
        self.expected_mode = self.modes.offboard
        self.hold_alt_m = self.estimate.fix.rel_alt_m

    # --- tracking -----------------------------------------------------------------------

    def _inputs(self, now: float) -> Inputs:
        return Inputs(
            heartbeat_age_s=now - self.heartbeat_t,
            telemetry_age_s=now - self.telemetry_t,
            target_age_s=self.tracker.age_s(now),
            in_offboard_mode=self.mode == self.modes.offboard,
        )

    def _transition(self, new: Failsafe, now: float) -> None:
        old = self.failsafe
        if new == old:
            return
        self.failsafe, self.failsafe_since = new, now
        entries = self.counters.failsafe_entries
        if new is not Failsafe.OK:
            entries[new.value] = entries.get(new.value, 0) + 1
        hold_heading = self._nose()
        if new is Failsafe.OK:
            self.event("failsafe", f"{old.value} cleared: tracking")
            self.stream_enabled = True
        elif not new.commanding:
            self.stream_enabled = False  # stop at once: not one more setpoint
            self._last_setpoint_t = None
            self.event("failsafe", f"{new.value}: setpoints stopped", "WARN")
        else:
            self.stream = Setpoint.hold(hold_heading)
            self.stream_enabled = True
            self._send_setpoint(self.stream)
            self.event("failsafe", f"{new.value}: zero velocity (hover)", "WARN")

    def track(self) -> tuple[int, str]:
        """Fly the decision steps; returns (exit code, reason)."""
        self.phase = "tracking"
        cfg, dt = self.cfg, self.cfg.decision_period_s
        self.policy.reset(1)
        now = self.clock.now()
        t0 = self.track_t0 if self.track_t0 is not None and now - self.track_t0 < 0.5 * dt else now
        self.t0 = t0
        self.event("tracking", f"start: {cfg.steps or 'unlimited'} steps of {dt:g} s")
        next_decision = t0
        self.next_decision_t = t0
        k = 0
        psi_prev: float | None = None
        last_action = np.zeros(2)
        last_sp: Setpoint | None = None
        self.stream_enabled = True
        self._hold_stream = False
        if self.hold_alt_m is None and self.estimate.fix is not None:
            self.hold_alt_m = self.estimate.fix.rel_alt_m
        while True:
            if self.stop_request is not None:
                return EXIT_OK, f"interrupted ({self.stop_request})"
            self._service()
            now = self.clock.now()
            fs = assess(self._inputs(now), cfg.failsafe)
            if fs is Failsafe.OVERRIDE and self.failsafe is not Failsafe.OVERRIDE:
                self.expected_mode = None
            self._transition(fs, now)
            if fs is Failsafe.HEARTBEAT_LOST and self._heartbeat_gone(now):
                return EXIT_HEARTBEAT_LOST, (
                    f"vehicle heartbeat lost for {now - self.heartbeat_t:.1f} s"
                )
            if fs is Failsafe.OVERRIDE and not cfg.failsafe.resume_on_guided:
                mode = "-" if self.mode is None else self.modes.name(self.mode)
                return EXIT_OVERRIDE, f"pilot override (mode {mode})"
            lost_for = self.tracker.age_s(now) - cfg.failsafe.target_timeout_s
            if fs is Failsafe.TARGET_LOST and lost_for >= cfg.failsafe.lost_hold_s:
                return EXIT_TARGET_LOST, (f"target lost for {self.tracker.age_s(now):.1f} s")
            if now >= next_decision:
                wall_in = self.wall()
                if now - next_decision > 0.5 * dt:
                    # Stalled (a loaded machine, a blocking command): decide now, for now,
                    # and count it; every step of the episode is still flown and scored.
                    self.counters.late_decisions += 1
                    next_decision = now
                    self.next_decision_t = now
                tk = next_decision
                uav = self.estimate.state_at(tk)
                tgt = self.tracker.position_at(tk) if self.tracker.fix is not None else None
                psi = d = None
                if tgt is not None:
                    d = float(distance(uav, tgt))
                    psi = float(los_angle(uav, tgt))
                    self.last_distance = d
                record = tgt is not None and k >= 1 and psi_prev is not None
                if cfg.steps is not None and k >= cfg.steps:
                    if record:
                        self._record_step(k, tk, uav, tgt, d, psi, psi_prev, last_action, last_sp)
                    return EXIT_OK, f"completed {cfg.steps} steps"
                sp: Setpoint | None
                action = np.zeros(2)
                if fs is Failsafe.OK and tgt is not None:
                    obs = observation(uav[None], tgt[None], cfg.scales)
                    action = np.asarray(self.policy.act(obs), dtype=np.float64).reshape(-1)
                    sp = decide_setpoint(action, uav, self.limits, self.safety)
                elif fs.commanding:
                    sp = Setpoint.hold(self._nose())
                else:
                    sp = None
                if sp is not None and fs.commanding:
                    # Out first; the bookkeeping below waits. The decision's setpoint takes
                    # the stream slot of t_k, and the re-sends go on from there.
                    self.stream = sp
                    t_send, wall_send = self.clock.now(), self.wall()
                    self._send_setpoint(sp)
                    wall_out = self.wall()
                    self.result_latency.append((wall_out - wall_in) * 1e3)
                    self.result_decision_due.append(
                        ((t_send - tk) / cfg.speedup + wall_out - wall_send) * 1e3
                    )
                    self.result_decision_sends.append((tk, wall_send))
                    self.next_stream_t = tk + 1.0 / cfg.stream_hz
                if fs is Failsafe.OK and tgt is not None:
                    self._count(sp, action)
                if record:  # step k's distance and reward, for the action flown during it
                    self._record_step(k, tk, uav, tgt, d, psi, psi_prev, last_action, last_sp)
                self.counters.decisions += 1
                self.decision_rate.add(now)
                self.tracked_s = tk + dt - t0
                last_action, last_sp = action, sp
                psi_prev = psi
                self.step = k
                k += 1
                next_decision += dt
                self.next_decision_t = next_decision
            self._wait(next_decision)

    def _count(self, sp: Setpoint, action: np.ndarray) -> None:
        c = self.counters
        if sp.kind == "invalid":
            c.invalid_actions += 1
            self.event("policy", f"invalid action {np.round(action, 4).tolist()}: held", "WARN")
        elif sp.kind == "fence":
            c.fence_holds += 1
            if c.fence_holds == 1 or c.fence_holds % 10 == 0:
                self.event(
                    "fence",
                    f"hold at the {self.cfg.safety.fence_radius_m:g} m fence "
                    f"({c.fence_holds} so far)",
                    "WARN",
                )
        elif sp.kind == "max-speed":
            c.speed_capped += 1

    def _record_step(self, k, tk, uav, tgt, d, psi, psi_prev, action, sp) -> None:
        r_d, r_psi, r_e = (float(v) for v in eq9_terms(d, psi, psi_prev, self.cfg.reward_params))
        r = r_d + r_psi + r_e
        self.result_distances.append(d)
        self.result_rewards.append(r)
        for key, v in (("r_d", r_d), ("r_psi", r_psi), ("r_e", r_e)):
            self.result_terms[key].append(v)
        self.result_uav.append([float(v) for v in uav])
        self.result_target.append([float(tgt[0]), float(tgt[1])])
        self.result_actions.append([float(v) for v in np.asarray(action).reshape(-1)[:2]])
        if self.recorder is not None:
            if sp is None:
                sp = Setpoint.hold(uav[HEADING])
            commanded = {"heading": sp.yaw, "speed": sp.speed, "vn": sp.vn, "ve": sp.ve}
            a = np.asarray(action, dtype=np.float64).reshape(-1)[:2]
            a = np.where(np.isfinite(a), a, 0.0)
            self.recorder.log_step(
                k,
                tk,
                uav,
                tgt[:2],
                d,
                r,
                {"r_d": r_d, "r_psi": r_psi, "r_e": r_e},
                a,
                commanded,
                self.stream_rate.hz(tk),
            )

    # --- ending -------------------------------------------------------------------------

    def stop_vehicle(self, reason: str) -> None:
        """Zero velocity, then the exit plan's mode (BRAKE on ArduPilot, HOLD on PX4 by
        default; ``--exit-mode``): the vehicle is left holding position and height, not
        sinking in LOITER with the stick at minimum, nor failing over from OFFBOARD."""
        if self.mode != self.modes.offboard:
            return  # the pilot (or a failsafe) has it: send nothing
        if self.clock.now() - self.heartbeat_t > self.cfg.failsafe.heartbeat_timeout_s:
            self.event("exit", f"{reason}: vehicle not heard, not commanding it", "WARN")
            return
        self.stream = Setpoint.hold(self._nose())
        self.stream_enabled = True
        self._send_setpoint(self.stream)
        self.pump_for(0.2)
        self.stream_enabled = False
        plan = self.exit_plan or self.autopilot.exit_mode(self.cfg.exit_mode)
        try:
            self._enter_exit_mode(reason, plan)
        except CommandRefused as exc:
            fallback = getattr(self.autopilot, "fallback_exit", None)
            if fallback is None or plan.mode is None:
                self.event("exit", f"{reason}: zero velocity; {plan.name} failed: {exc}", "ERROR")
                return
            self.event("exit", f"{plan.name} refused ({exc})", "WARN")
            self._enter_exit_mode(reason, fallback())
        except FlightError as exc:
            self.event("exit", str(exc), "WARN")
        except LinkError as exc:
            self.event("exit", f"{reason}: zero velocity; {plan.name} failed: {exc}", "ERROR")

    def _enter_exit_mode(self, reason: str, plan: ExitPlan) -> None:
        note = f" ({plan.note})" if plan.note else ""
        if plan.mode is None:
            self.ended_in = plan.name
            self.event("exit", f"{reason}: zero velocity, left in {plan.name}{note}")
            return
        target, name = plan.mode, plan.name
        self.expected_mode = target
        self.autopilot.set_mode(self, target)
        self.ended_in = name
        self.event("exit", f"{reason}: zero velocity, then {name}{note}")
        # As MAVSDK does: the heartbeat must show the mode (1 Hz, so within ~1 s).
        self._pump_until(
            lambda: self.mode == target, 3.0, f"for the heartbeat to show {name}", False, False
        )

    def run(self) -> FlightResult:
        """Prepare, take off (or wait for the pilot), track, stop well; never raises for
        flight outcomes (they are in the result's exit code and reason)."""
        self.result_distances: list[float] = []
        self.result_rewards: list[float] = []
        self.result_terms: dict[str, list[float]] = {"r_d": [], "r_psi": [], "r_e": []}
        self.result_uav: list[list[float]] = []
        self.result_target: list[list[float]] = []
        self.result_actions: list[list[float]] = []
        self.result_latency: list[float] = []
        self.result_decision_due: list[float] = []
        self.result_decision_sends: list[tuple[float, float]] = []
        self.takeoff_wall_s = None
        code, reason = EXIT_ERROR, "error"
        try:
            self.prepare()
            if self.cfg.takeoff:
                self.takeoff()
            else:
                self.wait_for_pilot()
            code, reason = self.track()
        except KeyboardInterrupt:
            code, reason = EXIT_OK, f"interrupted ({self.stop_request or 'Ctrl-C'})"
        except (FlightError, LinkError) as exc:
            code, reason = EXIT_ERROR, str(exc)
            self.event("error", reason, "ERROR")
        self.phase = "stopping"
        self.next_decision_t = None
        if code in (EXIT_OK, EXIT_TARGET_LOST, EXIT_ERROR) and self.estimate is not None:
            try:
                self.stop_vehicle(reason)
            except (FlightError, LinkError, OSError) as exc:  # e.g. the heartbeat lost meanwhile
                self.event("exit", f"could not stop the vehicle: {exc}", "ERROR")
        try:
            self.autopilot.restore(self)
        except (LinkError, OSError) as exc:
            self.event("params", f"could not restore parameters: {exc}", "ERROR")
        now = self.clock.now()
        telemetry: dict[str, Any] = dict(self.rates.summary(now))
        if self.tracked_s > 0:
            telemetry["tracking_gpi_hz"] = round(self.tracking_gpi / self.tracked_s, 3)
        self.event("end", reason, "INFO" if code == EXIT_OK else "WARN")
        return FlightResult(
            exit_code=code,
            reason=reason,
            autopilot=self.modes.autopilot.value,
            frame={}
            if self.frame is None
            else {
                "lat": self.frame.origin.lat_deg,
                "lon": self.frame.origin.lon_deg,
                "source": self.frame.source,
            },
            distances=self.result_distances,
            rewards=self.result_rewards,
            terms=self.result_terms,
            uav=self.result_uav,
            target=self.result_target,
            actions=self.result_actions,
            events=self.events,
            counters=self.counters,
            vehicle_time_s=self.tracked_s,
            wall_time_s=self.wall() - self.wall0,
            takeoff_wall_s=self.takeoff_wall_s,
            decision_latency_ms=self.result_latency,
            decision_due_latency_ms=self.result_decision_due,
            decision_sends=self.result_decision_sends,
            telemetry=telemetry,
            exit_mode=self.ended_in,
            vehicle_speed_cap_m_s=self.autopilot.speed_cap_m_s,
        )
