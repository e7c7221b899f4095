"""The MAVLink dialect: pymavlink's generated ``ardupilotmega`` module, MAVLink 2.

Importing the v2.0 module directly (rather than through ``mavutil``) makes the simulator
independent of the ``MAVLINK20`` environment variable that ``mavutil`` reads at import.
"""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAVLink = mavlink.MAVLink
MAVLinkSigning = mavlink.MAVLinkSigning

SIGNING_EPOCH_UNIX_S = 1420070400.0
"""MAVLink 2 signing timestamps count 10 us units since 2015-01-01 00:00 UTC."""


def signing_timestamp_now(wall_s: float | None = None) -> int:
    """The current signing timestamp (10 us units since 2015), as pymavlink computes it."""
    wall_s = time.time() if wall_s is None else wall_s
    return int((wall_s - SIGNING_EPOCH_UNIX_S) * 100_000)


def parse_signing_key(text: str) -> bytes:
    """A 32-byte signing key from 64 hex digits; ``ValueError`` otherwise."""
    text = text.strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise ValueError("signing key must be hexadecimal") from None
    if len(key) != 32:
        raise ValueError(f"signing key must be 32 bytes (64 hex digits), got {len(key)} bytes")
    return key


def new_signing(key: bytes | None, sign_outgoing: bool = True) -> MAVLinkSigning:
    """A signing state to share between every encoder and the parser of one link."""
    signing = MAVLinkSigning()
    if key is not None:
        signing.secret_key = key
        signing.sign_outgoing = sign_outgoing
        signing.timestamp = signing_timestamp_now()
    return signing


def new_mav(src_system: int, src_component: int, signing: MAVLinkSigning | None = None) -> MAVLink:
    """A pymavlink encoder/parser with our ids, robust parsing, and a shared signing state."""
    mav = MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    mav.robust_parsing = True
    if signing is not None:
        mav.signing = signing
    return mav


def command_name(cmd: int) -> str:
    """``"NAV_TAKEOFF"`` for 22; ``"CMD_n"`` for numbers the dialect does not know."""
    entry = mavlink.enums["MAV_CMD"].get(cmd)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"CMD_{cmd}"


def result_name(result: int) -> str:
    """``"DENIED"`` for 2: a MAV_RESULT without its prefix."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(result)
