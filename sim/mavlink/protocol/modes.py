"""Flight modes of ArduPilot Copter and PX4, and the HEARTBEAT fields derived from them.

ArduPilot (``ArduCopter/mode.h``, ``GCS_MAVLink_Copter.cpp``): the mode number goes in
``custom_mode``; ``base_mode`` is CUSTOM_MODE_ENABLED | STABILIZE | MANUAL_INPUT, plus
GUIDED_ENABLED in guided modes and SAFETY_ARMED when armed.

PX4 (``px4_custom_mode.h``, MAVSDK ``px4_custom_mode.hpp``): ``custom_mode`` packs
``main_mode << 16 | sub_mode << 24``; OFFBOARD is main mode 6 (393216), HOLD is AUTO (4)
with sub mode LOITER (3), LAND is AUTO with sub mode LAND (6).

Both sides use these tables: the simulator to report its mode, the controller to read
the vehicle's and to ask for the modes it needs (:class:`ModeTable`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum

from sim.mavlink.protocol.dialect import mavlink


class CopterMode(IntEnum):
    """ArduPilot Copter mode numbers (``custom_mode``)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    POSHOLD = 16
    BRAKE = 17
    FOLLOW = 23


class Px4MainMode(IntEnum):
    """PX4 main modes (``PX4_CUSTOM_MAIN_MODE_*``)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class Px4AutoMode(IntEnum):
    """PX4 sub modes of AUTO (``PX4_CUSTOM_SUB_MODE_AUTO_*``)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT ``custom_mode`` of a PX4 mode: ``main << 16 | sub << 24``."""
    return (int(main) << 16) | (int(sub) << 24)


def px4_split(custom_mode: int) -> tuple[int, int]:
    """``(main, sub)`` of a PX4 ``custom_mode``."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


class Px4Mode(IntEnum):
    """PX4 ``custom_mode`` values of the modes, named as QGroundControl shows them (``.``
    written ``_``; HOLD is AUTO.LOITER)."""

    MANUAL = px4_custom_mode(Px4MainMode.MANUAL)
    ALTCTL = px4_custom_mode(Px4MainMode.ALTCTL)
    POSCTL = px4_custom_mode(Px4MainMode.POSCTL)
    ACRO = px4_custom_mode(Px4MainMode.ACRO)
    OFFBOARD = px4_custom_mode(Px4MainMode.OFFBOARD)
    STABILIZED = px4_custom_mode(Px4MainMode.STABILIZED)
    AUTO_READY = px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.READY)
    AUTO_TAKEOFF = px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.TAKEOFF)
    HOLD = px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.LOITER)
    MISSION = px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.MISSION)
    RTL = px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.RTL)
    LAND = px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.LAND)


PX4_MODE_NAMES: dict[int, str] = {
    px4_custom_mode(Px4MainMode.MANUAL): "MANUAL",
    px4_custom_mode(Px4MainMode.ALTCTL): "ALTCTL",
    px4_custom_mode(Px4MainMode.POSCTL): "POSCTL",
    px4_custom_mode(Px4MainMode.ACRO): "ACRO",
    px4_custom_mode(Px4MainMode.OFFBOARD): "OFFBOARD",
    px4_custom_mode(Px4MainMode.STABILIZED): "STABILIZED",
    px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.READY): "AUTO.READY",
    px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.TAKEOFF): "AUTO.TAKEOFF",
    px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.LOITER): "HOLD",
    px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.MISSION): "MISSION",
    px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.RTL): "RTL",
    px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.LAND): "LAND",
}
"""PX4 ``custom_mode`` values by the names QGroundControl shows."""


SUPPORTED_MODES: frozenset[CopterMode] = frozenset(
    {
        CopterMode.STABILIZE,
        CopterMode.GUIDED,
        CopterMode.LOITER,
        CopterMode.RTL,
        CopterMode.LAND,
        CopterMode.BRAKE,
    }
)
"""ArduPilot modes the simulator flies; DO_SET_MODE to any other fails, as for an unknown
mode."""

ARMABLE_MODES: frozenset[CopterMode] = frozenset(
    {CopterMode.STABILIZE, CopterMode.GUIDED, CopterMode.LOITER}
)
"""Modes that allow arming (ArduPilot refuses to arm in RTL, LAND and AUTO)."""

GUIDED_MODES: frozenset[CopterMode] = frozenset({CopterMode.GUIDED})
"""Modes in which SET_POSITION_TARGET_* is flown and GUIDED_ENABLED is reported."""

BASE_MODE_ALWAYS = (
    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
)


def base_mode(guided: bool, armed: bool) -> int:
    """ArduPilot Copter's HEARTBEAT ``base_mode``: GUIDED_ENABLED in guided modes,
    SAFETY_ARMED when armed (PX4's flags differ: :func:`px4_base_mode`)."""
    flags = BASE_MODE_ALWAYS
    if guided:
        flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


PX4_MANUAL_FLAGS = (
    mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
)
PX4_AUTO_FLAGS = (
    mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
)


def px4_base_mode(custom_mode: int, armed: bool) -> int:
    """HEARTBEAT ``base_mode`` as PX4 reports it for a multicopter
    (``get_mavlink_navigation_mode`` in PX4's mavlink module).

    CUSTOM_MODE_ENABLED always, SAFETY_ARMED when armed, and by main mode: MANUAL,
    STABILIZED and ALTCTL add MANUAL_INPUT | STABILIZE; POSCTL adds GUIDED too; ACRO adds
    MANUAL_INPUT only; every AUTO mode and OFFBOARD add AUTO | STABILIZE | GUIDED.
    """
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    main, _ = px4_split(custom_mode)
    if main in (Px4MainMode.MANUAL, Px4MainMode.STABILIZED, Px4MainMode.ALTCTL):
        flags |= PX4_MANUAL_FLAGS
    elif main == Px4MainMode.POSCTL:
        flags |= PX4_MANUAL_FLAGS | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    elif main == Px4MainMode.ACRO:
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    elif main in (Px4MainMode.AUTO, Px4MainMode.OFFBOARD):
        flags |= PX4_AUTO_FLAGS
    return flags


def is_armed(base_mode_flags: int) -> bool:
    """Whether a HEARTBEAT's ``base_mode`` says armed."""
    return bool(base_mode_flags & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


class Autopilot(Enum):
    """The autopilot families a controller knows how to command."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"

    @classmethod
    def from_heartbeat(cls, autopilot: int) -> Autopilot:
        """From HEARTBEAT.autopilot; ValueError for families we do not command."""
        if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return cls.ARDUPILOT
        if autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return cls.PX4
        raise ValueError(f"unsupported autopilot type {autopilot} (need ArduPilot or PX4)")

    @property
    def mav_autopilot(self) -> int:
        if self is Autopilot.ARDUPILOT:
            return mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        return mavlink.MAV_AUTOPILOT_PX4


@dataclass(frozen=True)
class ModeTable:
    """The ``custom_mode`` numbers of the modes a tracker uses, for one autopilot."""

    autopilot: Autopilot
    offboard: int
    """Where velocity setpoints are flown: GUIDED (ArduPilot) or OFFBOARD (PX4)."""
    hold: int
    """Hover in place: LOITER (ArduPilot) or HOLD (PX4)."""
    land: int
    rtl: int

    def name(self, custom_mode: int) -> str:
        """``"GUIDED"``, ``"OFFBOARD"``, ...; ``"MODE(n)"`` for an unknown number."""
        if self.autopilot is Autopilot.ARDUPILOT:
            try:
                return CopterMode(custom_mode).name
            except ValueError:
                return f"MODE({custom_mode})"
        return PX4_MODE_NAMES.get(int(custom_mode), f"MODE({custom_mode})")

    def parse(self, name_or_number: str | int) -> int:
        """A ``custom_mode`` from a mode name (case-insensitive) or number; ValueError."""
        text = str(name_or_number).strip()
        if text.isdigit():
            return int(text)
        wanted = text.upper()
        names = (
            {m.name: int(m) for m in CopterMode}
            if self.autopilot is Autopilot.ARDUPILOT
            else {v: k for k, v in PX4_MODE_NAMES.items()}
        )
        if wanted not in names:
            known = ", ".join(sorted(names))
            raise ValueError(f"unknown {self.autopilot.value} mode {text!r} (known: {known})")
        return names[wanted]

    def set_mode_params(self, custom_mode: int) -> tuple[float, float, float]:
        """MAV_CMD_DO_SET_MODE params 1-3 for ``custom_mode`` (as MAVSDK sends them)."""
        flag = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.autopilot is Autopilot.ARDUPILOT:
            return flag, float(custom_mode), 0.0
        main, sub = px4_split(custom_mode)
        return flag, float(main), float(sub)

    def from_set_mode_params(self, p2: float, p3: float) -> int:
        """The ``custom_mode`` a DO_SET_MODE asks for (inverse of :meth:`set_mode_params`)."""
        if self.autopilot is Autopilot.ARDUPILOT:
            return int(p2)
        return px4_custom_mode(int(p2), int(p3))


ARDUPILOT_MODES = ModeTable(
    Autopilot.ARDUPILOT,
    offboard=CopterMode.GUIDED,
    hold=CopterMode.LOITER,
    land=CopterMode.LAND,
    rtl=CopterMode.RTL,
)
PX4_MODES = ModeTable(
    Autopilot.PX4,
    offboard=px4_custom_mode(Px4MainMode.OFFBOARD),
    hold=px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.LOITER),
    land=px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.LAND),
    rtl=px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.RTL),
)


def mode_table(autopilot: Autopilot) -> ModeTable:
    """The :class:`ModeTable` of ``autopilot``."""
    return ARDUPILOT_MODES if autopilot is Autopilot.ARDUPILOT else PX4_MODES
