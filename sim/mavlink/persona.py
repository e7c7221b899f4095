"""Autopilot personas: what makes the one simulated vehicle answer as ArduPilot Copter or
as PX4, in one place.

The vehicle model (:mod:`sim.mavlink.vehicle`) is the same for both. A :class:`Persona`
tells it which flight modes exist and what each does (a :class:`Behaviour`), which modes
it may enter and arm in, how a refusal is ACKed, what the HEARTBEAT says, which
parameters tune it, and what the autopilot does by itself each tick (PX4: offboard loss,
the end of a takeoff, arming in AUTO.TAKEOFF).

Sources: ArduPilot ``ArduCopter/mode.cpp``, ``GCS_MAVLink_Copter.cpp``; PX4
``Commander.cpp`` (``handle_command``: DO_SET_MODE, ARM_DISARM, NAV_TAKEOFF),
``mavlink_messages.cpp`` (``get_mavlink_navigation_mode``), ``UserModeIntention.hpp``,
``failsafe.cpp`` (``fromOffboardLossActParam``), ``navigator/takeoff.cpp``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import TYPE_CHECKING

from sim.mavlink import firmware_model as fm
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.modes import (
    ARDUPILOT_MODES,
    ARMABLE_MODES,
    PX4_MODES,
    SUPPORTED_MODES,
    Autopilot,
    CopterMode,
    ModeTable,
    Px4AutoMode,
    Px4MainMode,
    Px4Mode,
    base_mode,
    px4_base_mode,
)

if TYPE_CHECKING:
    from sim.mavlink.vehicle import Vehicle


class Result(IntEnum):
    """Outcome of a vehicle action, with the MAV_RESULT number it is ACKed with."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Behaviour(Enum):
    """What the vehicle does in a mode (the simulator flies behaviours, not mode numbers)."""

    PILOT = "pilot"
    """A pilot's mode (STABILIZE, POSCTL, ...). No sticks are simulated: it hovers."""
    HOLD = "hold"
    """LOITER / HOLD: brake to a stop and hover (firmware model: ArduCopter LOITER also
    climbs or sinks with the RC throttle stick)."""
    BRAKE = "brake"
    """ArduCopter BRAKE (``mode_brake.cpp``): stop and hold position and height, no
    pilot input."""
    OFFBOARD = "offboard"
    """GUIDED / OFFBOARD: velocity setpoints are flown."""
    TAKEOFF = "takeoff"
    """PX4 AUTO.TAKEOFF: climb when armed, then HOLD."""
    LAND = "land"
    RTL = "rtl"


@dataclass(frozen=True)
class ParamBinding:
    """A parameter of the persona and the :class:`VehicleParams` field it sets."""

    name: str
    field: str
    """Attribute of :class:`sim.mavlink.vehicle.VehicleParams`."""
    scale: float
    """field = value x scale (ArduPilot speeds are in cm/s)."""
    min: float
    max: float
    unit: str
    description: str
    integer: bool = False


class Persona(ABC):
    """One autopilot's modes, rules, heartbeat and parameters."""

    autopilot: Autopilot
    modes: ModeTable
    mode_enum: type[IntEnum]
    behaviours: Mapping[int, Behaviour]
    """Every mode the simulator flies, by ``custom_mode``."""
    boot_mode: int
    refusal: Result
    """How a refused mode change, arming or disarming is ACKed."""
    set_mode_ack_command: int
    """The ``command`` of the COMMAND_ACK that answers a SET_MODE message."""
    keeps_setpoints: bool
    """Whether setpoints received outside the offboard mode are kept (and count as a
    stream): PX4 yes, ArduPilot ignores them."""
    mode_after_landing: int | None
    sysid_param: str
    firmware_version: int
    """AUTOPILOT_VERSION.flight_sw_version (major << 24 | minor << 16 | patch << 8 | type)."""
    params: tuple[ParamBinding, ...]
    vehicle_defaults: Mapping[str, float]
    """:class:`VehicleParams` fields that differ from its defaults."""
    yaw_follows_velocity: bool
    """A setpoint without yaw or yaw rate turns the nose to the velocity (ArduPilot's
    auto-yaw default, WP_YAW_BEHAVIOR 2) or leaves it (PX4 holds the yaw)."""
    request_data_stream: bool
    """REQUEST_DATA_STREAM sets the stream rates (ArduPilot) or is ignored (PX4)."""
    unsigned_accepted: frozenset[int]
    """Message ids taken unsigned on a signed link."""

    @property
    def name(self) -> str:
        return self.autopilot.value

    def mode(self, custom_mode: int) -> IntEnum | None:
        """The mode enum member of a ``custom_mode`` the simulator flies, else None."""
        if int(custom_mode) not in self.behaviours:
            return None
        return self.mode_enum(int(custom_mode))

    def behaviour(self, custom_mode: int) -> Behaviour:
        return self.behaviours[int(custom_mode)]

    def mode_name(self, custom_mode: int) -> str:
        return self.modes.name(int(custom_mode))

    def binding(self, name: str) -> ParamBinding | None:
        return next((b for b in self.params if b.name == name), None)

    # --- the firmware model -------------------------------------------------------------

    @abstractmethod
    def track_velocity(
        self, vehicle: Vehicle, vel_sp: tuple[float, float], dt: float
    ) -> tuple[float, float]:
        """The horizontal acceleration (north, east) this tick toward ``vel_sp``."""

    @abstractmethod
    def yaw_limits(self, vehicle: Vehicle) -> tuple[float, float]:
        """(yaw rate limit rad/s, P gain or 0 for a pure slew) in the present mode."""

    def pilot_climb_rate(self, vehicle: Vehicle) -> float:
        """Climb rate the pilot's sticks ask for in the present mode (0: no stick)."""
        return 0.0

    @abstractmethod
    def position_speed(self, vehicle: Vehicle, distance_m: float, dt: float) -> float:
        """Speed toward a position target ``distance_m`` away."""

    # --- rules --------------------------------------------------------------------------

    @abstractmethod
    def may_enter(self, vehicle: Vehicle, mode: int) -> Result:
        """Whether a commanded switch to ``mode`` (one the simulator flies) is accepted."""

    @abstractmethod
    def may_arm(self, vehicle: Vehicle) -> Result:
        """Whether arming is accepted in the vehicle's present mode and state."""

    @abstractmethod
    def unknown_mode(self) -> Result:
        """The answer to a mode the simulator does not fly."""

    @abstractmethod
    def mode_from_do_set_mode(self, p1: float, p2: float, p3: float) -> int | Result:
        """The ``custom_mode`` a DO_SET_MODE asks for, or the Result to answer at once."""

    @abstractmethod
    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> int | Result:
        """The ``custom_mode`` a SET_MODE message asks for, or the Result to answer."""

    @abstractmethod
    def takeoff(self, vehicle: Vehicle, param7: float, home_alt_m: float) -> Result:
        """MAV_CMD_NAV_TAKEOFF with altitude ``param7``."""

    @abstractmethod
    def on_tick(self, vehicle: Vehicle) -> None:
        """What the autopilot does by itself after each physics tick."""

    @abstractmethod
    def heartbeat_fields(self, vehicle: Vehicle) -> tuple[int, int, int, int, int]:
        """HEARTBEAT (type, autopilot, base_mode, custom_mode, system_status)."""


class ArduPilotPersona(Persona):
    """ArduPilot Copter: GUIDED flies setpoints (with GUID_TIMEOUT), refusals are FAILED."""

    autopilot = Autopilot.ARDUPILOT
    modes = ARDUPILOT_MODES
    mode_enum = CopterMode
    behaviours = {
        CopterMode.STABILIZE: Behaviour.PILOT,
        CopterMode.GUIDED: Behaviour.OFFBOARD,
        CopterMode.LOITER: Behaviour.HOLD,
        CopterMode.RTL: Behaviour.RTL,
        CopterMode.LAND: Behaviour.LAND,
        CopterMode.BRAKE: Behaviour.BRAKE,
    }
    boot_mode = CopterMode.STABILIZE
    refusal = Result.FAILED
    set_mode_ack_command = mavlink.MAVLINK_MSG_ID_SET_MODE
    keeps_setpoints = False
    mode_after_landing = None
    sysid_param = "SYSID_THISMAV"
    firmware_version = (4 << 24) | (5 << 16) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL
    params = (
        ParamBinding(
            "GUID_TIMEOUT", "guid_timeout_s", 1.0, 0.1, 60.0, "s",
            "brake after this long without a setpoint",
        ),
        ParamBinding(
            "WPNAV_SPEED_UP", "climb_m_s", 0.01, 10.0, 1000.0, "cm/s", "takeoff climb rate"
        ),
        ParamBinding(
            "WPNAV_SPEED_DN", "descent_m_s", 0.01, 10.0, 500.0, "cm/s", "landing descent rate"
        ),
        ParamBinding("LAND_SPEED", "land_m_s", 0.01, 10.0, 200.0, "cm/s", "final descent rate"),
        ParamBinding(
            "RTL_SPEED", "rtl_speed_m_s", 0.01, 50.0, 2000.0, "cm/s", "RTL horizontal speed"
        ),
        ParamBinding(
            "WPNAV_ACCEL", "accel_m_s2", 0.01, 50.0, 500.0, "cm/s/s",
            "GUIDED horizontal acceleration limit (firmware model)",
        ),
        ParamBinding(
            "WPNAV_SPEED", "wpnav_speed_m_s", 0.01, 20.0, 2000.0, "cm/s",
            "speed to a GUIDED position target (firmware model)",
        ),
        ParamBinding(
            "PSC_JERK_XY", "jerk_m_s3", 1.0, 1.0, 20.0, "m/s/s/s",
            "horizontal jerk limit (firmware model)",
        ),
        ParamBinding(
            "ATC_SLEW_YAW", "yaw_slew_rad_s", math.pi / 18000.0, 500.0, 18000.0, "cdeg/s",
            "yaw slew rate limit (firmware model)",
        ),
        ParamBinding(
            "ATC_RATE_Y_MAX", "yaw_rate_max_rad_s", math.pi / 180.0, 0.0, 1080.0, "deg/s",
            "yaw rate limit, 0 = none (firmware model)",
        ),
        ParamBinding(
            "PILOT_SPEED_UP", "pilot_speed_up_m_s", 0.01, 50.0, 500.0, "cm/s",
            "LOITER climb rate at full stick (firmware model)",
        ),
        ParamBinding(
            "PILOT_SPEED_DN", "pilot_speed_dn_m_s", 0.01, 0.0, 500.0, "cm/s",
            "LOITER descent rate at zero stick, 0 = PILOT_SPEED_UP (firmware model)",
        ),
        ParamBinding(
            "THR_DZ", "thr_dz", 1.0, 0.0, 300.0, "",
            "throttle deadzone around mid stick (firmware model)", integer=True,
        ),
        ParamBinding(
            "DISARM_DELAY", "disarm_delay_s", 1.0, 0.0, 127.0, "s",
            "disarm this long after landing with the stick low (firmware model)",
            integer=True,
        ),
    )  # fmt: skip
    vehicle_defaults: Mapping[str, float] = {}
    yaw_follows_velocity = True
    request_data_stream = True
    unsigned_accepted = frozenset(
        {mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO}
    )
    """``GCS_Signing.cpp`` ``accept_unsigned_callback``'s accept list. Its other
    exception, channel 0 (USB; SITL's SERIAL0 TCP port), is not simulated: every link of
    ``mavtrack sim`` is a telemetry channel."""
    BRAKE_DECEL_M_S2 = 7.5
    """BRAKE_MODE_DECEL_RATE, 750 cm/s/s (``ArduCopter/defines.h``)."""
    LOITER_BRAKE_M_S2 = 2.5
    """LOIT_BRK_ACCEL default, 250 cm/s/s (``AC_Loiter.cpp``)."""
    LOITER_BRAKE_JERK_M_S3 = 5.0
    """LOIT_BRK_JERK default, 500 cm/s/s/s."""

    def __init__(self) -> None:
        assert set(self.behaviours) == set(SUPPORTED_MODES)

    def may_enter(self, vehicle: Vehicle, mode: int) -> Result:
        return Result.ACCEPTED

    def may_arm(self, vehicle: Vehicle) -> Result:
        return Result.ACCEPTED if vehicle.mode in ARMABLE_MODES else Result.FAILED

    def unknown_mode(self) -> Result:
        return Result.FAILED

    def mode_from_do_set_mode(self, p1: float, p2: float, p3: float) -> int | Result:
        if not int(p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Result.DENIED
        return int(p2)

    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> int | Result:
        return int(custom_mode)

    def takeoff(self, vehicle: Vehicle, param7: float, home_alt_m: float) -> Result:
        """param7 is the altitude above home; needs GUIDED, armed and on the ground."""
        if not (math.isfinite(param7) and 0.0 < param7 <= 10_000.0):
            return Result.DENIED
        if vehicle.behaviour is not Behaviour.OFFBOARD or not vehicle.armed or vehicle.flying:
            return Result.FAILED
        vehicle.start_climb(param7)
        return Result.ACCEPTED

    def track_velocity(
        self, vehicle: Vehicle, vel_sp: tuple[float, float], dt: float
    ) -> tuple[float, float]:
        """``AC_PosControl::input_vel_accel_NE_cm`` -> ``shape_vel_accel_xy``: WPNAV_ACCEL
        and PSC_JERK_XY in GUIDED and RTL (no speed cap: ``ModeGuided::set_velaccel``
        passes the velocity on as given; ``sane_vel_or_acc_vector`` only refuses NaN and
        > 1000 m/s); LOIT_BRK_ACCEL / LOIT_BRK_JERK in LOITER; BRAKE_MODE_DECEL_RATE in
        BRAKE (``mode_brake.cpp``)."""
        p, b = vehicle.params, vehicle.behaviour
        accel, jerk = p.accel_m_s2, p.jerk_m_s3
        if b is Behaviour.BRAKE:
            accel = self.BRAKE_DECEL_M_S2
        elif b is Behaviour.HOLD:
            accel, jerk = self.LOITER_BRAKE_M_S2, self.LOITER_BRAKE_JERK_M_S3
        vel = (vehicle.vel_ne[0], vehicle.vel_ne[1])
        return fm.shape_vel_accel_xy(vel_sp, vel, tuple(vehicle.acc_ne), accel, jerk, dt)

    def position_speed(self, vehicle: Vehicle, distance_m: float, dt: float) -> float:
        """``AC_PosControl``: ``sqrt_controller`` on the position error (PSC_POSXY_P 1,
        WPNAV_ACCEL), at most WPNAV_SPEED (``ModeGuided::pva_control_start``)."""
        p = vehicle.params
        return min(fm.sqrt_controller(distance_m, 1.0, p.accel_m_s2, dt), p.wpnav_speed_m_s)

    def yaw_limits(self, vehicle: Vehicle) -> tuple[float, float]:
        """``AC_AttitudeControl::get_slew_yaw_max_degs``: ATC_SLEW_YAW, or ATC_RATE_Y_MAX
        when that is set and lower; the auto-yaw target is slewed at that rate."""
        p = vehicle.params
        rate = p.yaw_slew_rad_s
        if p.yaw_rate_max_rad_s > 0.0:
            rate = min(rate, p.yaw_rate_max_rad_s)
        return rate, 0.0

    def pilot_climb_rate(self, vehicle: Vehicle) -> float:
        """LOITER: ``ModeLoiter::run`` takes the climb rate from the throttle stick
        (``get_pilot_desired_climb_rate``); SITL's stick rests at 1000 µs, so it sinks at
        PILOT_SPEED_DN. No radio failsafe is simulated (it would zero the rate)."""
        if vehicle.behaviour is not Behaviour.HOLD:
            return 0.0
        p = vehicle.params
        control_in = fm.rc_control_in(p.rc_throttle_us)
        return fm.pilot_climb_rate(control_in, p.pilot_speed_up_m_s, p.pilot_speed_dn_m_s, p.thr_dz)

    def on_tick(self, vehicle: Vehicle) -> None:
        """GUID_TIMEOUT brakes inside GUIDED (the vehicle model does it). Firmware model:
        landed by the stick in LOITER, the motors disarm after DISARM_DELAY
        (``motors.cpp`` ``auto_disarm_check``: landed with the throttle low)."""
        if (
            vehicle.firmware
            and vehicle.armed
            and vehicle.landed_at_s is not None
            and vehicle.time_s - vehicle.landed_at_s >= vehicle.params.disarm_delay_s - 1e-9
        ):
            vehicle.armed = False
            vehicle.landed_at_s = None

    def heartbeat_fields(self, vehicle: Vehicle) -> tuple[int, int, int, int, int]:
        status = mavlink.MAV_STATE_ACTIVE if vehicle.flying else mavlink.MAV_STATE_STANDBY
        return (
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode(vehicle.behaviour is Behaviour.OFFBOARD, vehicle.armed),
            int(vehicle.mode),
            status,
        )


OFFBOARD_LOSS_ACTIONS: dict[int, Px4Mode] = {
    0: Px4Mode.POSCTL,
    1: Px4Mode.ALTCTL,
    2: Px4Mode.STABILIZED,
    3: Px4Mode.RTL,
    4: Px4Mode.LAND,
    5: Px4Mode.HOLD,
}
"""COM_OBL_RC_ACT -> the mode PX4 switches to on offboard loss (``fromOffboardLossActParam``;
6 terminate and 7 disarm are not emulated)."""

SIM_OFFBOARD_LOSS_ACTION = 5
"""The simulator's COM_OBL_RC_ACT default: HOLD. PX4's own default is 0 (Position mode,
which needs an RC link; without one PX4 falls back further)."""

_PX4_AUTO_SUBS = {
    Px4AutoMode.TAKEOFF: Px4Mode.AUTO_TAKEOFF,
    Px4AutoMode.LOITER: Px4Mode.HOLD,
    Px4AutoMode.MISSION: Px4Mode.MISSION,
    Px4AutoMode.RTL: Px4Mode.RTL,
    Px4AutoMode.LAND: Px4Mode.LAND,
}
_PX4_MAINS = {
    Px4MainMode.MANUAL: Px4Mode.MANUAL,
    Px4MainMode.ALTCTL: Px4Mode.ALTCTL,
    Px4MainMode.POSCTL: Px4Mode.POSCTL,
    Px4MainMode.ACRO: Px4Mode.ACRO,
    Px4MainMode.OFFBOARD: Px4Mode.OFFBOARD,
    Px4MainMode.STABILIZED: Px4Mode.STABILIZED,
}


class Px4Persona(Persona):
    """PX4 multicopter: OFFBOARD needs a setpoint stream, offboard loss after
    COM_OF_LOSS_T switches to the COM_OBL_RC_ACT mode, NAV_TAKEOFF is AUTO.TAKEOFF then
    HOLD, refusals are TEMPORARILY_REJECTED."""

    autopilot = Autopilot.PX4
    modes = PX4_MODES
    mode_enum = Px4Mode
    behaviours = {
        Px4Mode.MANUAL: Behaviour.PILOT,
        Px4Mode.STABILIZED: Behaviour.PILOT,
        Px4Mode.ALTCTL: Behaviour.PILOT,
        Px4Mode.POSCTL: Behaviour.PILOT,
        Px4Mode.ACRO: Behaviour.PILOT,
        Px4Mode.OFFBOARD: Behaviour.OFFBOARD,
        Px4Mode.HOLD: Behaviour.HOLD,
        Px4Mode.AUTO_TAKEOFF: Behaviour.TAKEOFF,
        Px4Mode.LAND: Behaviour.LAND,
        Px4Mode.RTL: Behaviour.RTL,
    }
    boot_mode = Px4Mode.HOLD
    """PX4's initial user-intended mode is AUTO_LOITER (``UserModeIntention.hpp``)."""
    refusal = Result.TEMPORARILY_REJECTED
    set_mode_ack_command = mavlink.MAV_CMD_DO_SET_MODE
    """PX4 turns SET_MODE into a DO_SET_MODE vehicle command and ACKs that."""
    keeps_setpoints = True
    mode_after_landing = Px4Mode.HOLD
    sysid_param = "MAV_SYS_ID"
    firmware_version = (1 << 24) | (14 << 16) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL
    params = (
        ParamBinding(
            "COM_OF_LOSS_T", "offboard_loss_s", 1.0, 0.0, 60.0, "s",
            "offboard loss after this long without a setpoint",
        ),
        ParamBinding(
            "COM_OBL_RC_ACT", "offboard_loss_action", 1.0, 0.0, 5.0, "",
            "mode after offboard loss: 0 POSCTL 1 ALTCTL 2 STAB 3 RTL 4 LAND 5 HOLD",
            integer=True,
        ),
        ParamBinding(
            "MIS_TAKEOFF_ALT", "takeoff_alt_m", 1.0, 0.5, 1000.0, "m",
            "takeoff altitude above home (minimum for NAV_TAKEOFF)",
        ),
        ParamBinding("MPC_TKO_SPEED", "climb_m_s", 1.0, 0.1, 10.0, "m/s", "takeoff climb rate"),
        ParamBinding(
            "MPC_Z_VEL_MAX_DN", "descent_m_s", 1.0, 0.1, 5.0, "m/s", "landing descent rate"
        ),
        ParamBinding("MPC_LAND_SPEED", "land_m_s", 1.0, 0.1, 2.0, "m/s", "final descent rate"),
        ParamBinding(
            "MPC_XY_CRUISE", "rtl_speed_m_s", 1.0, 0.5, 20.0, "m/s", "RTL horizontal speed"
        ),
        ParamBinding(
            "MPC_XY_VEL_MAX", "xy_vel_max_m_s", 1.0, 0.0, 20.0, "m/s",
            "OFFBOARD horizontal speed cap (firmware model)",
        ),
        ParamBinding(
            "MPC_ACC_HOR", "accel_m_s2", 1.0, 2.0, 15.0, "m/s/s",
            "horizontal acceleration in HOLD and RTL (firmware model)",
        ),
        ParamBinding(
            "MPC_JERK_AUTO", "jerk_m_s3", 1.0, 1.0, 80.0, "m/s/s/s",
            "jerk limit in HOLD and RTL (firmware model)",
        ),
        ParamBinding(
            "MPC_TILTMAX_AIR", "tilt_max_rad", math.pi / 180.0, 20.0, 89.0, "deg",
            "tilt limit: OFFBOARD acceleration <= g tan(tilt) (firmware model)",
        ),
        ParamBinding(
            "MPC_XY_VEL_P_ACC", "vel_p", 1.0, 1.2, 5.0, "1/s",
            "horizontal velocity P gain (firmware model)",
        ),
        ParamBinding(
            "MPC_XY_VEL_D_ACC", "vel_d", 1.0, 0.1, 2.0, "",
            "horizontal velocity D gain (firmware model)",
        ),
        ParamBinding(
            "MPC_YAWRAUTO_MAX", "yaw_slew_rad_s", math.pi / 180.0, 5.0, 360.0, "deg/s",
            "yaw rate limit in HOLD and RTL (firmware model)",
        ),
        ParamBinding(
            "MC_YAWRATE_MAX", "yaw_rate_max_rad_s", math.pi / 180.0, 0.0, 1800.0, "deg/s",
            "yaw rate limit in OFFBOARD (firmware model)",
        ),
        ParamBinding("MC_YAW_P", "yaw_p", 1.0, 0.0, 5.0, "1/s", "yaw P gain (firmware model)"),
    )  # fmt: skip
    vehicle_defaults: Mapping[str, float] = {
        "guid_timeout_s": math.inf,  # no GUID_TIMEOUT brake: offboard loss changes the mode
        "climb_m_s": 1.5,
        "descent_m_s": 1.5,
        "land_m_s": 0.7,
        "rtl_speed_m_s": 5.0,
        "offboard_loss_s": 1.0,
        "offboard_loss_action": SIM_OFFBOARD_LOSS_ACTION,
        "takeoff_alt_m": 2.5,
        "accel_m_s2": 3.0,  # MPC_ACC_HOR
        "jerk_m_s3": 4.0,  # MPC_JERK_AUTO
        "yaw_slew_rad_s": math.radians(45.0),  # MPC_YAWRAUTO_MAX
        "yaw_rate_max_rad_s": math.radians(200.0),  # MC_YAWRATE_MAX
        "yaw_p": 2.8,  # MC_YAW_P
        "xy_vel_max_m_s": 12.0,  # MPC_XY_VEL_MAX
        "tilt_max_rad": math.radians(45.0),  # MPC_TILTMAX_AIR
        "vel_p": 1.8,  # MPC_XY_VEL_P_ACC
        "vel_d": 0.2,  # MPC_XY_VEL_D_ACC
    }
    yaw_follows_velocity = False
    request_data_stream = False
    """PX4's ``MavlinkReceiver::handle_message`` has no REQUEST_DATA_STREAM case."""
    unsigned_accepted = frozenset()

    @staticmethod
    def offboard_signal(vehicle: Vehicle) -> bool:
        """PX4's offboard signal (``offboardCheck.cpp``): a setpoint arrived less than
        COM_OF_LOSS_T ago. It gates the switch to OFFBOARD and arming in it, and its loss
        in OFFBOARD is the offboard-loss failsafe. (PX4's docs ask for a stream above
        2 Hz; one setpoint within COM_OF_LOSS_T is what the code checks.)"""
        return vehicle.setpoint_fresh(vehicle.params.offboard_loss_s)

    def may_enter(self, vehicle: Vehicle, mode: int) -> Result:
        if mode == Px4Mode.OFFBOARD and not self.offboard_signal(vehicle):
            return Result.TEMPORARILY_REJECTED  # "Switching to Offboard is currently not available"
        return Result.ACCEPTED

    def may_arm(self, vehicle: Vehicle) -> Result:
        b = vehicle.behaviour
        if b in (Behaviour.LAND, Behaviour.RTL):
            return Result.TEMPORARILY_REJECTED  # mode_req_prevent_arming
        if b is Behaviour.OFFBOARD and not self.offboard_signal(vehicle):
            return Result.TEMPORARILY_REJECTED
        return Result.ACCEPTED

    def unknown_mode(self) -> Result:
        return Result.TEMPORARILY_REJECTED

    def mode_from_do_set_mode(self, p1: float, p2: float, p3: float) -> int | Result:
        """Commander's DO_SET_MODE: param1 base mode, param2 main mode, param3 sub mode.

        A main mode PX4 does not know leaves the mode as it is and is ACCEPTED (as PX4
        does); an AUTO sub mode it does not know is TEMPORARILY_REJECTED; AUTO with sub
        mode 0 is MISSION. Without CUSTOM_MODE_ENABLED the base-mode flags choose.
        """
        flags, main, sub = int(p1), int(p2), int(p3)
        if flags & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if main == Px4MainMode.AUTO:
                if sub == 0:
                    return Px4Mode.MISSION
                return _PX4_AUTO_SUBS.get(sub, Result.TEMPORARILY_REJECTED)
            return _PX4_MAINS.get(main, Result.ACCEPTED)
        if flags & mavlink.MAV_MODE_FLAG_AUTO_ENABLED:
            return Px4Mode.MISSION
        if flags & mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
            if flags & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED:
                return Px4Mode.POSCTL
            if flags & mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED:
                return Px4Mode.STABILIZED
            return Px4Mode.MANUAL
        return Result.ACCEPTED

    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> int | Result:
        main, sub = (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF
        return self.mode_from_do_set_mode(float(base_mode), float(main), float(sub))

    def takeoff(self, vehicle: Vehicle, param7: float, home_alt_m: float) -> Result:
        """AUTO.TAKEOFF (``navigator/takeoff.cpp`` ``Takeoff::set_takeoff_position``): a
        finite ``param7`` is the altitude **AMSL** as given; NaN is the present altitude
        + MIS_TAKEOFF_ALT; never below the present altitude ("Already higher than
        takeoff altitude").

        The climb starts when armed (also if armed later); at the altitude it switches to
        HOLD.
        """
        if math.isfinite(param7):
            alt = param7 - home_alt_m
        else:
            alt = vehicle.alt_m + vehicle.params.takeoff_alt_m
        vehicle.takeoff_alt_m = max(alt, vehicle.alt_m)
        vehicle.enter_mode(Px4Mode.AUTO_TAKEOFF, "command")
        if vehicle.flying and vehicle.takeoff_alt_m > vehicle.alt_m:
            vehicle.start_climb(vehicle.takeoff_alt_m)
        return Result.ACCEPTED

    def track_velocity(
        self, vehicle: Vehicle, vel_sp: tuple[float, float], dt: float
    ) -> tuple[float, float]:
        """OFFBOARD: the trajectory setpoint goes straight to ``PositionControl``
        (``MulticopterPositionControl::Run``: no smoothing), capped at MPC_XY_VEL_MAX
        (``setVelocityLimits``), a P-D velocity loop limited by MPC_TILTMAX_AIR. HOLD and
        RTL are auto modes (``FlightTaskAuto``): shaped with MPC_ACC_HOR, MPC_JERK_AUTO."""
        p = vehicle.params
        vel = (vehicle.vel_ne[0], vehicle.vel_ne[1])
        if vehicle.behaviour is Behaviour.OFFBOARD:
            vel_sp = fm.limit_length(vel_sp[0], vel_sp[1], p.xy_vel_max_m_s)
            return fm.velocity_p_step(vel_sp, vel, p.vel_p, p.vel_d, p.tilt_max_rad)
        return fm.shape_vel_accel_xy(
            vel_sp, vel, tuple(vehicle.acc_ne), p.accel_m_s2, p.jerk_m_s3, dt
        )

    POSITION_P = 0.95
    """MPC_XY_P default."""

    def position_speed(self, vehicle: Vehicle, distance_m: float, dt: float) -> float:
        """``PositionControl::_positionControl``: MPC_XY_P x the position error (the
        MPC_XY_VEL_MAX cap follows in :meth:`track_velocity`)."""
        return self.POSITION_P * distance_m

    def yaw_limits(self, vehicle: Vehicle) -> tuple[float, float]:
        """OFFBOARD: ``mc_att_control`` turns the yaw setpoint into a rate with MC_YAW_P,
        limited to MC_YAWRATE_MAX; auto modes slew at MPC_YAWRAUTO_MAX."""
        p = vehicle.params
        if vehicle.behaviour is Behaviour.OFFBOARD:
            return p.yaw_rate_max_rad_s, p.yaw_p
        return p.yaw_slew_rad_s, 0.0

    def on_tick(self, vehicle: Vehicle) -> None:
        b = vehicle.behaviour
        if b is Behaviour.OFFBOARD and not self.offboard_signal(vehicle):
            action = OFFBOARD_LOSS_ACTIONS[int(vehicle.params.offboard_loss_action)]
            vehicle.enter_mode(action, "offboard loss")
        elif b is Behaviour.TAKEOFF:
            if not vehicle.flying:
                if vehicle.armed and vehicle.takeoff_alt_m > 0.0:
                    vehicle.start_climb(vehicle.takeoff_alt_m)
                elif vehicle.armed:  # armed in AUTO.TAKEOFF without a takeoff command
                    vehicle.start_climb(vehicle.params.takeoff_alt_m)
            elif not vehicle.climbing:
                vehicle.enter_mode(Px4Mode.HOLD, "takeoff done")

    def heartbeat_fields(self, vehicle: Vehicle) -> tuple[int, int, int, int, int]:
        # PX4's system_status follows the arming state, not the landed state.
        status = mavlink.MAV_STATE_ACTIVE if vehicle.armed else mavlink.MAV_STATE_STANDBY
        return (
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_PX4,
            px4_base_mode(int(vehicle.mode), vehicle.armed),
            int(vehicle.mode),
            status,
        )


ARDUPILOT = ArduPilotPersona()
PX4 = Px4Persona()
PERSONAS: dict[str, Persona] = {p.name: p for p in (ARDUPILOT, PX4)}


def persona(name: str | Autopilot | Persona) -> Persona:
    """The persona for ``"ardupilot"`` / ``"px4"`` (or an :class:`Autopilot`); ValueError."""
    if isinstance(name, Persona):
        return name
    key = name.value if isinstance(name, Autopilot) else str(name).strip().lower()
    if key not in PERSONAS:
        raise ValueError(f"unknown autopilot {name!r} (choose {' or '.join(PERSONAS)})")
    return PERSONAS[key]


__all__ = [
    "ARDUPILOT",
    "PX4",
    "Behaviour",
    "ParamBinding",
    "Persona",
    "Result",
    "persona",
]
