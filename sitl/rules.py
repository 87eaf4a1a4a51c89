"""What differs between the autopilots the mock imitates: one rules class per autopilot.

:class:`FlightLogic` (``sitl/flight.py``) holds the vehicle's state and the rules every
autopilot shares (setpoints in, dynamics stepped, landed detection); everything that
PX4 and ArduPilot do differently is asked of an :class:`AutopilotRules` object:
``sitl/rules_px4.py`` (:class:`~sitl.rules_px4.Px4Rules`) and ``sitl/rules_ardupilot.py``
(:class:`~sitl.rules_ardupilot.ArduPilotRules`), each covering its multicopter and rover.
:func:`rules_for` picks one. The rules never keep state of their own: they read and
change the :class:`FlightLogic` they are given, so one object serves the mock autopilot
over UDP and the simulated link (``sitl/simlink.py``) alike.

MAV_RESULT and MAV_LANDED_STATE come from ``apf_mav.io.mavlink.protocol``, MAV_SEVERITY
from pymavlink (common.xml).
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from apf_mav.io.mavlink import protocol as modes
from sitl.params import ParamStore
from sitl.vehicle_loops import VelocityLoop

if TYPE_CHECKING:
    from sitl.flight import FlightLogic

ACCEPTED = modes.MavResult.ACCEPTED
TEMPORARILY_REJECTED = modes.MavResult.TEMPORARILY_REJECTED
DENIED = modes.MavResult.DENIED
UNSUPPORTED = modes.MavResult.UNSUPPORTED
FAILED = modes.MavResult.FAILED

LANDED_ON_GROUND = modes.LandedState.ON_GROUND
LANDED_IN_AIR = modes.LandedState.IN_AIR
LANDED_TAKEOFF = modes.LandedState.TAKEOFF
LANDED_LANDING = modes.LandedState.LANDING

SEV_CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
SEV_WARNING = mavlink.MAV_SEVERITY_WARNING
SEV_INFO = mavlink.MAV_SEVERITY_INFO


class Behaviour(enum.Enum):
    """What the vehicle does in a mode (the mock's guidance, not a MAVLink value)."""

    IDLE = "idle"          # manual modes of a rover: stands still
    HOLD = "hold"          # hold position (PX4 LOITER, Copter LOITER/BRAKE, Rover HOLD)
    OFFBOARD = "offboard"  # follow the companion's setpoints (PX4 OFFBOARD, ArduPilot GUIDED)
    TAKEOFF = "takeoff"    # PX4 AUTO_TAKEOFF
    LAND = "land"
    RTL = "rtl"

    @property
    def guided(self) -> bool:
        """Modes HEARTBEAT flags as guided/auto (MAV_MODE_FLAG_GUIDED|AUTO_ENABLED)."""
        return self in (Behaviour.OFFBOARD, Behaviour.TAKEOFF, Behaviour.LAND, Behaviour.RTL)


class AutopilotRules(ABC):
    """The rules of one autopilot for one vehicle kind (``multicopter`` or ``rover``)."""

    #: ``HEARTBEAT.autopilot`` (MAV_AUTOPILOT_PX4 or MAV_AUTOPILOT_ARDUPILOTMEGA)
    autopilot_id: int
    #: the MAV_RESULT a refused command gets (PX4 DENIED, ArduPilot FAILED)
    refusal: int
    #: SET_POSITION_TARGET_LOCAL_NED frames taken; others are dropped
    frames: frozenset[int]
    #: the mode the companion flies in (PX4 OFFBOARD, ArduPilot GUIDED)
    offboard_mode: str
    #: AUTOPILOT_VERSION: (major, minor) and how integer parameters travel
    firmware_version: tuple[int, int]
    param_encoding_capability: int
    #: streams sent only when their content changed (and on request), not periodically
    on_change_streams: frozenset[str] = frozenset({"GPS_GLOBAL_ORIGIN"})
    #: HOME_POSITION.x/y/z carry home's local position (PX4) or zeros (ArduPilot)
    home_local_xyz = True
    #: SET_GPS_GLOBAL_ORIGIN moves an origin already set (PX4), or only sets a missing one
    #: (ArduPilot's set_ekf_origin; the mock's origin is set at boot)
    origin_reset_allowed = True

    def __init__(self, dialect: str, vehicle: str, params: ParamStore) -> None:
        self.dialect = dialect
        self.vehicle = vehicle
        self.is_copter = vehicle == "multicopter"
        self.params = params
        self.table: Mapping[str, int] = modes.mode_table(dialect, vehicle)

    # ------------------------------------------------------------------ modes
    @abstractmethod
    def initial_mode(self) -> str:
        """The mode at power-up on the ground."""

    def air_start_mode(self) -> str:
        """The mode of a multicopter started in the air (armed, holding)."""
        return "LOITER"

    @abstractmethod
    def behaviour(self, mode: str) -> Behaviour:
        """What the vehicle does in ``mode`` (a key of :attr:`table`)."""

    def manual_input(self, mode: str) -> bool:
        """Whether HEARTBEAT shows MAV_MODE_FLAG_MANUAL_INPUT_ENABLED in ``mode``."""
        del mode
        return False

    @abstractmethod
    def custom_mode(self, main: int, sub: int) -> int:
        """HEARTBEAT.custom_mode named by DO_SET_MODE's param2 (and param3 on PX4)."""

    def mode_name(self, custom_mode: int) -> str | None:
        """The mode with this custom_mode, or None."""
        for name, value in self.table.items():
            if value == custom_mode:
                return name
        return None

    def refuse_mode(self, logic: FlightLogic, name: str, now_s: float) -> int | None:
        """A MAV_RESULT if switching to ``name`` now is refused, else None."""
        del logic, name, now_s
        return None

    def mode_entered(self, logic: FlightLogic, name: str) -> None:
        """Side effects of entering ``name`` (after the hold point was set)."""
        del logic, name

    # ------------------------------------------------------------------ commands
    def refuse_arm(self, logic: FlightLogic) -> int | None:
        """A MAV_RESULT if arming in the current mode is refused, else None."""
        del logic
        return None

    @abstractmethod
    def nav_takeoff(self, logic: FlightLogic, param7: float, now_s: float) -> int:
        """MAV_CMD_NAV_TAKEOFF with its param7; returns a MAV_RESULT."""

    # ------------------------------------------------------------------ setpoints
    def target_mask(self, type_mask: int) -> int:
        """The type_mask as the autopilot reads it (ArduCopter's is coarse)."""
        return type_mask

    def refuse_target(self, logic: FlightLogic, accel_used: bool) -> str | None:
        """Why a setpoint of this kind is dropped (None: taken)."""
        del logic, accel_used
        return None

    def follows_targets(self, mode: str) -> bool:
        """Whether a setpoint received in ``mode`` becomes the vehicle's target."""
        del mode
        return True

    def target_taken(self, logic: FlightLogic) -> None:
        """Side effects of a setpoint becoming the target."""
        del logic

    def leaves_ground_on_velocity(self) -> bool:
        """Whether a climbing velocity setpoint takes a landed multicopter off."""
        return True

    # ------------------------------------------------------------------ time-driven
    @abstractmethod
    def failsafes(self, logic: FlightLogic, now_s: float) -> None:
        """The setpoint-stream failsafe (PX4 offboard loss, ArduPilot GUID_TIMEOUT)."""

    @abstractmethod
    def takeoff_done(self, logic: FlightLogic, now_s: float, alt_m: float) -> None:
        """What follows a completed takeoff to ``alt_m`` above home."""

    @abstractmethod
    def auto_disarm(self, logic: FlightLogic, now_s: float, landed_for_s: float) -> None:
        """Disarm a landed multicopter when the autopilot would."""

    # ------------------------------------------------------------------ dynamics
    @abstractmethod
    def velocity_loop(self) -> VelocityLoop:
        """A fresh model of this autopilot's velocity controller and vehicle response."""

