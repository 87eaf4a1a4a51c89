"""PX4's rules (multicopter and rover), as its source has them.

- OFFBOARD is accepted while the newest setpoint is younger than ``COM_OF_LOSS_T``
  (src/modules/commander/HealthAndArmingChecks/checks/offboardCheck.cpp:
  ``data_is_recent = now < timestamp + COM_OF_LOSS_T``); there is no minimum streaming
  time, so MAVSDK's canonical start (one ``set_velocity_ned``, then ``offboard.start()``)
  is accepted. A refused switch is TEMPORARILY_REJECTED with "Switching to Offboard is
  currently not available".
- In OFFBOARD, a setpoint older than ``COM_OF_LOSS_T`` loses offboard: ``COM_OBL_RC_ACT``
  (0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate,
  7 Disarm; a rover takes the nearest mode it has).
- NAV_TAKEOFF (armed) switches to AUTO_TAKEOFF, param7 AMSL (NaN: ``MIS_TAKEOFF_ALT``);
  takeoff done, it holds in AUTO_LOITER. A multicopter also climbs from an offboard
  velocity setpoint.
- Auto-disarm: ``COM_DISARM_PRFLT`` after arming without takeoff, ``COM_DISARM_LAND``
  after landing. Refused commands are DENIED.
- SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED and BODY_NED only; each axis on
  its own ignore bit.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from apf_mav.io.mavlink import protocol as modes
from sitl.params import ParamStore
from sitl.rules import (
    ACCEPTED,
    DENIED,
    SEV_CRITICAL,
    SEV_WARNING,
    TEMPORARILY_REJECTED,
    AutopilotRules,
    Behaviour,
)
from sitl.vehicle_loops import Px4VelocityLoop, VelocityLoop

if TYPE_CHECKING:
    from sitl.flight import FlightLogic

_MANUAL = frozenset({"MANUAL", "ALTCTL", "POSCTL", "STABILIZED", "ACRO"})
_COPTER = {"OFFBOARD": Behaviour.OFFBOARD, "TAKEOFF": Behaviour.TAKEOFF,
           "LAND": Behaviour.LAND, "RTL": Behaviour.RTL}
_ROVER = {"OFFBOARD": Behaviour.OFFBOARD, "RTL": Behaviour.RTL, "LOITER": Behaviour.HOLD}
# COM_OBL_RC_ACT -> the mode a multicopter / a rover falls back to (6, 7 disarm)
_LOSS_COPTER = {0: "POSCTL", 1: "ALTCTL", 2: "STABILIZED", 3: "RTL", 4: "LAND", 5: "LOITER"}
_LOSS_ROVER = {0: "POSCTL", 1: "POSCTL", 2: "POSCTL", 3: "RTL", 4: "LOITER", 5: "LOITER"}


class Px4Rules(AutopilotRules):
    """PX4 (see the module docstring)."""

    autopilot_id = modes.MAV_AUTOPILOT_PX4
    refusal = DENIED
    frames = frozenset({modes.MAV_FRAME_LOCAL_NED, modes.MAV_FRAME_BODY_NED})
    offboard_mode = "OFFBOARD"
    firmware_version = (1, 15)
    param_encoding_capability = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    # GPS_GLOBAL_ORIGIN.hpp: sent when the EKF origin changed (or on request), checked at
    # the stream's rate (1 Hz in the onboard mode); HOME_POSITION streams at 0.5 Hz
    on_change_streams = frozenset({"GPS_GLOBAL_ORIGIN"})

    def __init__(self, vehicle: str, params: ParamStore) -> None:
        super().__init__("px4", vehicle, params)

    def initial_mode(self) -> str:
        return "POSCTL" if self.is_copter else "MANUAL"

    def behaviour(self, mode: str) -> Behaviour:
        table = _COPTER if self.is_copter else _ROVER
        found = table.get(mode)
        if found is not None:
            return found
        return Behaviour.HOLD if self.is_copter else Behaviour.IDLE

    def manual_input(self, mode: str) -> bool:
        return mode in _MANUAL

    def custom_mode(self, main: int, sub: int) -> int:
        return modes.px4_custom_mode(main, sub)

    def offboard_signal_ok(self, logic: FlightLogic, now_s: float) -> bool:
        """offboardCheck.cpp: the newest setpoint is younger than COM_OF_LOSS_T."""
        last = logic.last_setpoint_s
        return last is not None and now_s < last + self.params.get("COM_OF_LOSS_T")

    def refuse_mode(self, logic: FlightLogic, name: str, now_s: float) -> int | None:
        if name == "OFFBOARD" and logic.mode != "OFFBOARD" \
                and not self.offboard_signal_ok(logic, now_s):
            logic.say(SEV_CRITICAL, "Switching to Offboard is currently not available")
            return TEMPORARILY_REJECTED
        return None

    def mode_entered(self, logic: FlightLogic, name: str) -> None:
        if name == "TAKEOFF":
            logic.start_takeoff(self.params.get("MIS_TAKEOFF_ALT"))

    def nav_takeoff(self, logic: FlightLogic, param7: float, now_s: float) -> int:
        if not logic.armed:
            return DENIED
        alt = self.params.get("MIS_TAKEOFF_ALT") if not math.isfinite(param7) \
            else param7 - logic.config.home.alt_m
        logic.enter_mode("TAKEOFF", now_s)
        logic.start_takeoff(max(alt, 1.0))
        return ACCEPTED

    def failsafes(self, logic: FlightLogic, now_s: float) -> None:
        if logic.mode != "OFFBOARD" or self.offboard_signal_ok(logic, now_s):
            return
        action = int(self.params.get("COM_OBL_RC_ACT"))
        logic.say(SEV_WARNING, "Failsafe: offboard control lost")
        if action in (6, 7):
            logic.enter_mode("LOITER" if self.is_copter else "MANUAL", now_s)
            logic.disarm("offboard loss failsafe")
        else:
            logic.enter_mode((_LOSS_COPTER if self.is_copter else _LOSS_ROVER)[action], now_s)
        logic.failsafe_events.append((now_s, "offboard_loss", logic.mode))

    def takeoff_done(self, logic: FlightLogic, now_s: float, alt_m: float) -> None:
        logic.enter_mode("LOITER", now_s)
        logic.hold_at_altitude(alt_m)

    def auto_disarm(self, logic: FlightLogic, now_s: float, landed_for_s: float) -> None:
        if not logic.took_off:
            limit = self.params.get("COM_DISARM_PRFLT")
            if limit > 0 and now_s - logic.armed_at_s > limit:
                logic.disarm("auto preflight disarming")
            return
        limit = self.params.get("COM_DISARM_LAND")
        if limit > 0 and landed_for_s > limit:
            logic.disarm("landing")

    def velocity_loop(self) -> VelocityLoop:
        return Px4VelocityLoop(self.params)
