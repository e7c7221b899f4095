"""ArduPilot Copter flight modes and the HEARTBEAT fields derived from them.

Values follow ``ArduCopter/mode.h`` and ``GCS_MAVLink_Copter.cpp``: the mode number goes
in ``custom_mode``; ``base_mode`` is CUSTOM_MODE_ENABLED | STABILIZE | MANUAL_INPUT, plus
GUIDED_ENABLED in guided modes and SAFETY_ARMED when armed.
"""

from __future__ import annotations

from enum import IntEnum

from sim.mavlink.dialect import mavlink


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


SUPPORTED_MODES: frozenset[CopterMode] = frozenset(
    {CopterMode.STABILIZE, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL, CopterMode.LAND}
)
"""Modes the simulator flies; DO_SET_MODE to any other fails, as for an unknown mode."""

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


def base_mode(mode: CopterMode, armed: bool) -> int:
    """HEARTBEAT ``base_mode`` for a Copter in ``mode``."""
    flags = BASE_MODE_ALWAYS
    if mode in GUIDED_MODES:
        flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def mode_name(custom_mode: int) -> str:
    """``"GUIDED"`` for 4; ``"MODE(42)"`` for numbers ArduPilot Copter does not define."""
    try:
        return CopterMode(custom_mode).name
    except ValueError:
        return f"MODE({custom_mode})"


def parse_mode(name_or_number: str | int) -> CopterMode:
    """A mode from its name (case-insensitive) or number; ``ValueError`` if unknown."""
    if isinstance(name_or_number, int) or str(name_or_number).isdigit():
        return CopterMode(int(name_or_number))
    try:
        return CopterMode[str(name_or_number).upper()]
    except KeyError:
        raise ValueError(f"unknown Copter mode {name_or_number!r}") from None


def is_armed(base_mode_flags: int) -> bool:
    """Whether a HEARTBEAT's ``base_mode`` says armed."""
    return bool(base_mode_flags & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
