"""What the flight loop asks of an autopilot, and the command helpers every one uses.

The loop (:mod:`mavtrack.fly.loop`) holds the phases of a flight; an :class:`Autopilot`
holds what differs between firmware families: its mode names, how it takes off and hands
over to velocity control, the setpoint it wants, the parameters it checks (and restores),
and how a flight ends at height. Adding a family is one file with a subclass and a line in
:data:`mavtrack.fly.autopilots.DRIVERS`.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from mavtrack.link.companion import CommandRefused, LinkError
from sim.mavlink.protocol.client import Ack, ClientTimeout
from sim.mavlink.protocol.dialect import command_name, mavlink
from sim.mavlink.protocol.modes import ModeTable
from sim.mavlink.protocol.setpoint import MASK_VELOCITY_YAW

if TYPE_CHECKING:
    from mavtrack.fly.loop import FlightController
    from mavtrack.fly.setpoints import Setpoint

IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
IN_PROGRESS_WAIT_S = 30.0
"""Vehicle seconds to wait for the final ACK after MAV_RESULT_IN_PROGRESS."""
CLIMBING_M_S = 0.3
"""A climb rate (or a height gain since the command) above which a NAV_TAKEOFF whose ACK
was lost is taken as flown."""
EXIT_MODES = ("auto", "brake", "guided", "loiter", "hold", "land")
"""``--exit-mode`` choices; each autopilot says which it flies (:meth:`Autopilot.exit_mode`)."""


@dataclass(frozen=True)
class ExitPlan:
    """How a flight ends: a mode to switch to (None: stay in the velocity mode on a
    zero-velocity hold) and why."""

    mode: int | None
    name: str
    note: str = ""


class Autopilot(ABC):
    """One firmware family, as the controller commands it (module docstring)."""

    family: ClassVar[str]
    default_exit: ClassVar[str]
    needs_stream_before_offboard: ClassVar[bool] = False
    """Whether the velocity mode is refused unless setpoints already stream (PX4)."""

    def __init__(self, modes: ModeTable) -> None:
        self.modes = modes
        self.speed_cap_m_s: float | None = None
        """The vehicle's own horizontal speed limit, read at start (None: none known)."""

    # --- commands (shared) ---------------------------------------------------------------

    @staticmethod
    def command_once(
        ctl: FlightController, command: int, *params: float, timeout_s: float = 1.5
    ) -> Ack | None:
        """COMMAND_LONG; the final ACK (MAV_RESULT_IN_PROGRESS waited out, as MAVSDK
        does, up to :data:`IN_PROGRESS_WAIT_S` of vehicle time) or None without one."""
        link = ctl.link
        try:
            ack = link.command(command, *params, timeout_s=timeout_s)
        except ClientTimeout:
            return None
        if ack.result == IN_PROGRESS:
            ctl.event("command", f"{command_name(command)} in progress: waiting for its result")
            wall_limit = time.monotonic() + IN_PROGRESS_WAIT_S / ctl.clock.speedup + timeout_s
            while ack.result == IN_PROGRESS:
                left = wall_limit - time.monotonic()
                if left <= 0:
                    return ack
                try:
                    m = link.recv(
                        "COMMAND_ACK", left, condition=lambda m: link.is_my_ack(m, command)
                    )
                except ClientTimeout:
                    return ack
                ack = Ack(m.command, m.result, m.result_param2)
        return ack

    def checked(
        self,
        ctl: FlightController,
        command: int,
        *params: float,
        what: str = "",
        tries: int = 3,
        timeout_s: float = 1.5,
    ) -> Ack:
        """:meth:`command_once` until ACKed (``tries`` sends); CommandRefused unless
        ACCEPTED, LinkError without an ACK."""
        for _ in range(tries):
            ack = self.command_once(ctl, command, *params, timeout_s=timeout_s)
            if ack is not None and ack.result != IN_PROGRESS:
                break
        else:
            link = ctl.link
            raise LinkError(
                f"no final COMMAND_ACK for {command_name(command)} from vehicle "
                f"{link.vehicle_sysid} on {link.device} ({tries} tries, {timeout_s:g} s each)"
            )
        if not ack.accepted:
            raise CommandRefused(command, ack.result, what)
        return ack

    def set_mode(self, ctl: FlightController, custom_mode: int) -> Ack:
        return self.checked(
            ctl,
            mavlink.MAV_CMD_DO_SET_MODE,
            *self.modes.set_mode_params(custom_mode),
            what=f"mode {self.modes.name(custom_mode)}",
        )

    @staticmethod
    def param(ctl: FlightController, name: str, tries: int = 2) -> float | None:
        """A parameter's value (PARAM_REQUEST_READ), None if the vehicle does not answer."""
        for _ in range(tries):
            try:
                return float(ctl.link.param_get(name, timeout_s=1.0))
            except (ClientTimeout, OSError):
                continue
        return None

    def takeoff_command(
        self, ctl: FlightController, params: tuple[float, ...], alt_m: float, tries: int = 3
    ) -> None:
        """MAV_CMD_NAV_TAKEOFF, re-sent on a lost ACK only while the vehicle is not
        already climbing (a second takeoff in the air is refused, or flown twice)."""
        fix = ctl.estimate.fix
        start = fix.rel_alt_m if fix is not None else 0.0

        def climbing() -> bool:
            f = ctl.estimate.fix
            return f is not None and (
                f.climb_m_s > CLIMBING_M_S or f.rel_alt_m - start > CLIMBING_M_S
            )

        for attempt in range(tries):
            ack = self.command_once(ctl, mavlink.MAV_CMD_NAV_TAKEOFF, *params)
            if ack is not None and ack.result != IN_PROGRESS:
                if not ack.accepted:
                    raise CommandRefused(ack.command, ack.result, f"takeoff to {alt_m:g} m")
                return
            ctl.pump_for(1.0)  # flown or lost? look before sending it again
            if climbing():
                ctl.event("takeoff", "NAV_TAKEOFF not ACKed, but the vehicle climbs: flown")
                return
            ctl.event("takeoff", f"NAV_TAKEOFF not ACKed and no climb (try {attempt + 1})")
        raise LinkError(
            f"no COMMAND_ACK for NAV_TAKEOFF from vehicle {ctl.link.vehicle_sysid} on "
            f"{ctl.link.device} and no climb ({tries} tries)"
        )

    # --- the phases ---------------------------------------------------------------------

    def check_parameters(self, ctl: FlightController) -> None:
        """Read the parameters that bound what the controller may command."""
        return None  # a hook: nothing to do unless an autopilot needs it

    @abstractmethod
    def takeoff(self, ctl: FlightController, alt_m: float) -> None:
        """Mode, arm and the climb command (the loop then waits for the altitude)."""

    def enter_velocity_mode(self, ctl: FlightController) -> None:
        """After the climb: hand over to velocity control (nothing where the takeoff
        already happens in it)."""
        return None  # a hook: nothing to do unless an autopilot needs it

    def send_setpoint(self, ctl: FlightController, sp: Setpoint, time_boot_ms: int) -> None:
        """One velocity + yaw setpoint: SET_POSITION_TARGET_LOCAL_NED, LOCAL_NED, mask
        2503 (vx, vy, vz, yaw) with vz from :meth:`climb_rate`."""
        link = ctl.link
        link.mav.set_position_target_local_ned_send(
            time_boot_ms & 0xFFFFFFFF, link.vehicle_sysid, link.vehicle_compid,
            mavlink.MAV_FRAME_LOCAL_NED, MASK_VELOCITY_YAW, 0.0, 0.0, 0.0,
            sp.vn, sp.ve, self.climb_rate(ctl), 0.0, 0.0, 0.0, sp.yaw, 0.0,
        )  # fmt: skip
        link.note_setpoint(sp.vn, sp.ve)

    def climb_rate(self, ctl: FlightController) -> float:
        """The setpoint's vz (NED, m/s): 0, the vehicle holds its height."""
        return 0.0

    @abstractmethod
    def exit_mode(self, choice: str) -> ExitPlan:
        """The :class:`ExitPlan` for an ``--exit-mode`` choice; ValueError if this family
        cannot end that way."""

    def restore(self, ctl: FlightController) -> None:
        """Put back the parameters the flight changed."""
        return None  # a hook: nothing to do unless an autopilot needs it


def finite_or(value: float | None, default: float) -> float:
    return value if value is not None and math.isfinite(value) else default
