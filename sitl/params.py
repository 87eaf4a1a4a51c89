"""The mock autopilot's parameters, per dialect and vehicle, and their wire encoding.

Names, defaults and units follow the real autopilots (PX4's parameter reference,
ArduPilot's Copter/Rover parameter lists); only the ones the mock acts on exist. PX4
sends integer parameters byte-wise (the int32 bits in the float field,
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); ArduPilot casts them to float
(PARAM_ENCODE_C_CAST). Both are reproduced so clients meet what they meet in the field.
"""

from __future__ import annotations

import math
import struct
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: ``kind`` ``'float'`` or ``'int'``, inclusive range, unit text."""

    name: str
    default: float
    kind: Literal["float", "int"]
    minimum: float
    maximum: float
    unit: str
    doc: str

    @property
    def mav_type(self) -> int:
        return MAV_PARAM_TYPE_INT32 if self.kind == "int" else MAV_PARAM_TYPE_REAL32


def _f(name: str, default: float, lo: float, hi: float, unit: str, doc: str) -> ParamSpec:
    return ParamSpec(name, default, "float", lo, hi, unit, doc)


def _i(name: str, default: int, lo: int, hi: int, unit: str, doc: str) -> ParamSpec:
    return ParamSpec(name, float(default), "int", float(lo), float(hi), unit, doc)


_PX4_COMMON = (
    _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "offboard setpoints older than this: lost"),
    _i("COM_OBL_RC_ACT", 0, 0, 7, "", "offboard-loss action: 0 Position, 1 Altitude, "
       "2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    _f("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "s", "auto-disarm if no takeoff (<= 0 off)"),
    _f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "auto-disarm after landing (<= 0 off)"),
)
_PX4_MC = (
    _f("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s", "horizontal speed limit"),
    _f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", "climb speed limit"),
    _f("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", "descent speed limit"),
    _f("MPC_ACC_HOR_MAX", 5.0, 2.0, 15.0, "m/s^2", "horizontal acceleration limit of the "
       "mock's guidance and first-order model; PX4's OFFBOARD velocity loop "
       "(dynamics.model = autopilot) is limited by MPC_TILTMAX_AIR only"),
    _f("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg", "maximum tilt: limits the horizontal "
       "acceleration of the velocity loop to g tan(tilt)"),
    _f("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "1/s", "horizontal velocity loop P gain"),
    _f("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "1/s^2", "horizontal velocity loop I gain"),
    _f("MPC_XY_VEL_D_ACC", 0.2, 0.1, 2.0, "", "horizontal velocity loop D gain"),
    _f("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "1/s", "vertical velocity loop P gain"),
    _f("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0, "1/s^2", "vertical velocity loop I gain"),
    _f("MC_ROLL_P", 6.5, 0.0, 12.0, "1/s", "attitude P gain (the tilt follows with 1/P)"),
    _f("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "deg/s", "yaw rate limit (turning to a "
       "setpoint's yaw)"),
    _f("MPC_ACC_UP_MAX", 4.0, 1.0, 15.0, "m/s^2", "upward acceleration limit"),
    _f("MPC_ACC_DOWN_MAX", 3.0, 1.0, 15.0, "m/s^2", "downward acceleration limit"),
    _f("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "m/s", "takeoff climb speed"),
    _f("MIS_TAKEOFF_ALT", 2.5, 0.0, 100.0, "m", "takeoff altitude above home"),
    _f("MPC_LAND_SPEED", 0.7, 0.6, 3.0, "m/s", "landing descent speed"),
    _f("RTL_RETURN_ALT", 30.0, 0.0, 150.0, "m", "return altitude above home"),
)
_PX4_ROVER = (
    _f("RO_SPEED_LIM", 2.0, 0.0, 100.0, "m/s", "rover speed limit"),
    _f("RO_ACCEL_LIM", 1.0, 0.0, 100.0, "m/s^2", "rover acceleration limit"),
    _f("RO_YAW_RATE_LIM", 90.0, 0.0, 10000.0, "deg/s", "rover yaw rate limit"),
)
_AP_COMMON = (
    _f("GUID_TIMEOUT", 3.0, 0.1, 5.0, "s", "guided velocity/accel target timeout"),
    _i("DISARM_DELAY", 10, 0, 127, "s", "auto-disarm after this long landed (0 off)"),
)
_AP_COPTER = (
    _f("WPNAV_SPEED", 1000.0, 10.0, 2000.0, "cm/s", "horizontal speed limit"),
    _f("WPNAV_SPEED_UP", 250.0, 10.0, 1000.0, "cm/s", "climb speed limit"),
    _f("WPNAV_SPEED_DN", 150.0, 10.0, 500.0, "cm/s", "descent speed limit"),
    _f("WPNAV_ACCEL", 250.0, 50.0, 500.0, "cm/s^2", "horizontal acceleration limit"),
    _f("WPNAV_ACCEL_Z", 100.0, 50.0, 500.0, "cm/s^2", "vertical acceleration limit"),
    _f("PSC_JERK_XY", 5.0, 1.0, 20.0, "m/s^3", "horizontal jerk of the velocity shaping"),
    _f("PSC_JERK_Z", 5.0, 5.0, 50.0, "m/s^3", "vertical jerk of the velocity shaping"),
    _f("PSC_VELXY_P", 2.0, 0.1, 6.0, "1/s", "horizontal velocity loop P gain"),
    _f("PSC_VELZ_P", 5.0, 1.0, 8.0, "1/s", "vertical velocity loop P gain"),
    _f("ANGLE_MAX", 3000.0, 1000.0, 8000.0, "cdeg", "maximum lean angle"),
    _f("ATC_INPUT_TC", 0.15, 0.0, 1.0, "s", "attitude input time constant"),
    _f("ATC_SLEW_YAW", 6000.0, 500.0, 18000.0, "cdeg/s", "yaw target slew rate limit"),
    _f("LAND_SPEED", 50.0, 30.0, 200.0, "cm/s", "final landing descent speed"),
    _f("RTL_ALT", 1500.0, 200.0, 300000.0, "cm", "return altitude above home"),
)
_AP_ROVER = (
    _f("WP_SPEED", 2.0, 0.0, 100.0, "m/s", "rover speed limit"),
    _f("ATC_ACCEL_MAX", 1.0, 0.0, 10.0, "m/s^2", "rover acceleration limit"),
    _f("ACRO_TURN_RATE", 90.0, 0.0, 360.0, "deg/s", "rover turn rate limit"),
)


def param_specs(dialect: str, vehicle: str) -> tuple[ParamSpec, ...]:
    """The parameters of ``dialect`` (px4|ardupilot) on ``vehicle`` (multicopter|rover)."""
    if dialect == "px4":
        return _PX4_COMMON + (_PX4_MC if vehicle == "multicopter" else _PX4_ROVER)
    if dialect == "ardupilot":
        return _AP_COMMON + (_AP_COPTER if vehicle == "multicopter" else _AP_ROVER)
    raise ValueError(f"unknown dialect {dialect!r}: expected 'px4' or 'ardupilot'")


@dataclass(frozen=True, slots=True)
class VehicleLimits:
    """Limits in SI units, derived from the parameters (ArduPilot's cm become m).

    ``max_accel_xy_m_s2`` is the acceleration the mock's guidance (takeoff, hold, land,
    return) plans with and the first-order model clips to: PX4 ``MPC_ACC_HOR_MAX``,
    ArduPilot ``WPNAV_ACCEL`` (which also shapes ArduCopter's GUIDED velocity targets), the
    rovers' acceleration limit."""

    max_speed_xy_m_s: float
    max_speed_up_m_s: float
    max_speed_down_m_s: float
    max_accel_xy_m_s2: float
    max_accel_up_m_s2: float
    max_accel_down_m_s2: float
    takeoff_speed_m_s: float
    land_speed_m_s: float
    max_turn_rate_rad_s: float
    rtl_alt_m: float


class ParamStore:
    """Thread-safe parameter values with range checks and MAVLink encoding.

    Parameters
    ----------
    dialect, vehicle
        Choose the parameter table.
    overrides
        Initial values replacing the defaults; unknown names raise ``ValueError``.
    """

    def __init__(self, dialect: str, vehicle: str,
                 overrides: Mapping[str, float] | None = None) -> None:
        self.dialect = dialect
        # PX4 sends int32 parameters byte-wise; ArduPilot casts them to float
        self._bytewise = dialect == "px4"
        self._specs = {s.name: s for s in param_specs(dialect, vehicle)}
        self._order = list(self._specs)
        self._values = {s.name: s.default for s in self._specs.values()}
        self._lock = threading.Lock()
        self.version = 0  # bumped by every set(): derived values may be cached on it
        self._limits: tuple[int, VehicleLimits] | None = None
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(self._order)

    def names(self) -> list[str]:
        return list(self._order)

    def index(self, name: str) -> int:
        return self._order.index(name)

    def spec(self, name: str) -> ParamSpec:
        try:
            return self._specs[name]
        except KeyError:
            raise ValueError(f"unknown parameter {name!r} for {self.dialect}: known are "
                             f"{', '.join(self._order)}") from None

    def get(self, name: str) -> float:
        self.spec(name)
        with self._lock:
            return self._values[name]

    def set(self, name: str, value: float) -> float:
        """Set ``name`` (rounded for int parameters); returns the stored value.

        Raises
        ------
        ValueError
            Unknown name, non-finite value or value out of the parameter's range.
        """
        spec = self.spec(name)
        if not math.isfinite(value):
            raise ValueError(f"parameter {name}: {value!r} is not a finite number")
        if spec.kind == "int":
            value = float(round(value))
        if not spec.minimum <= value <= spec.maximum:
            raise ValueError(f"parameter {name}: {value:g} {spec.unit} outside "
                             f"[{spec.minimum:g}, {spec.maximum:g}]")
        with self._lock:
            self._values[name] = value
            self.version += 1
        return value

    def encode(self, name: str) -> tuple[float, int]:
        """(param_value field, param_type) for PARAM_VALUE."""
        spec = self.spec(name)
        value = self.get(name)
        if spec.kind == "int" and self._bytewise:
            return struct.unpack("<f", struct.pack("<i", int(value)))[0], spec.mav_type
        return value, spec.mav_type

    def decode(self, name: str, wire_value: float, wire_type: int) -> float:
        """The value a PARAM_SET means (PX4 int32 parameters arrive byte-wise)."""
        spec = self.spec(name)
        if spec.kind == "int" and self._bytewise and wire_type == MAV_PARAM_TYPE_INT32:
            return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        return float(wire_value)

    def limits(self) -> VehicleLimits:
        """The speed/acceleration/turn limits the dynamics use, in SI units."""
        cached = self._limits
        if cached is not None and cached[0] == self.version:
            return cached[1]
        version = self.version
        lim = self._make_limits()
        self._limits = (version, lim)
        return lim

    def _make_limits(self) -> VehicleLimits:
        g = self.get
        names = set(self._order)
        if "MPC_XY_VEL_MAX" in names:
            return VehicleLimits(g("MPC_XY_VEL_MAX"), g("MPC_Z_VEL_MAX_UP"),
                                 g("MPC_Z_VEL_MAX_DN"), g("MPC_ACC_HOR_MAX"),
                                 g("MPC_ACC_UP_MAX"), g("MPC_ACC_DOWN_MAX"),
                                 g("MPC_TKO_SPEED"), g("MPC_LAND_SPEED"),
                                 math.radians(g("MC_YAWRATE_MAX")), g("RTL_RETURN_ALT"))
        if "WPNAV_SPEED" in names:
            return VehicleLimits(g("WPNAV_SPEED") / 100, g("WPNAV_SPEED_UP") / 100,
                                 g("WPNAV_SPEED_DN") / 100, g("WPNAV_ACCEL") / 100,
                                 g("WPNAV_ACCEL_Z") / 100, g("WPNAV_ACCEL_Z") / 100,
                                 g("WPNAV_SPEED_UP") / 100, g("LAND_SPEED") / 100,
                                 math.radians(g("ATC_SLEW_YAW") / 100), g("RTL_ALT") / 100)
        speed, accel, turn = (("RO_SPEED_LIM", "RO_ACCEL_LIM", "RO_YAW_RATE_LIM")
                              if "RO_SPEED_LIM" in names
                              else ("WP_SPEED", "ATC_ACCEL_MAX", "ACRO_TURN_RATE"))
        return VehicleLimits(g(speed), 0.0, 0.0, g(accel), 0.0, 0.0, 0.0, 0.0,
                             math.radians(g(turn)), 0.0)
