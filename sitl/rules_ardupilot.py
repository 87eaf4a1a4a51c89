"""ArduPilot's rules: Copter and Rover.

- No setpoint stream is needed before GUIDED; a target is followed only in GUIDED
  (entering GUIDED starts from a position hold where the vehicle is).
- Copter takes off only on MAV_CMD_NAV_TAKEOFF in GUIDED, armed, landed (param7 =
  altitude above home); velocity setpoints never lift it, and a target that arrives
  during the takeoff ends it (mode_guided.cpp: ``set_velaccel`` switches the submode
  from TakeOff at once). Arming is refused in LAND/RTL.
- Velocity/acceleration targets older than ``GUID_TIMEOUT`` are zeroed
  (ArduCopter/mode_guided.cpp ``velaccel_control_run``: "set velocity to zero ... if no
  updates received"): the vehicle stops and stays in GUIDED; Rover says "target not
  received last N secs, stopping". Position targets never time out.
- Copter's type_mask is coarse: one ignore bit of a vector ignores the whole vector.
  Rover refuses a setpoint whose acceleration bits are not all "ignore".
- Frames: LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED. Refused commands FAIL.
- Disarm: ``DISARM_DELAY`` landed; after a landing in LAND/RTL, one second.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from apf_mav.io.mavlink import protocol as modes
from sitl.params import ParamStore
from sitl.rules import (
    ACCEPTED,
    FAILED,
    SEV_CRITICAL,
    SEV_WARNING,
    AutopilotRules,
    Behaviour,
)
from sitl.vehicle_loops import ArduCopterVelocityLoop, VelocityLoop

if TYPE_CHECKING:
    from sitl.flight import FlightLogic

_COPTER = {"GUIDED": Behaviour.OFFBOARD, "LAND": Behaviour.LAND, "RTL": Behaviour.RTL}
_ROVER = {"GUIDED": Behaviour.OFFBOARD, "RTL": Behaviour.RTL, "SMART_RTL": Behaviour.RTL,
          "LOITER": Behaviour.HOLD}
_VECTOR_BITS = (modes.POSITION_IGNORE_BITS, modes.VELOCITY_IGNORE_BITS, modes.ACCEL_IGNORE_BITS)


class ArduPilotRules(AutopilotRules):
    """ArduPilot Copter / Rover (see the module docstring)."""

    autopilot_id = modes.MAV_AUTOPILOT_ARDUPILOTMEGA
    refusal = FAILED
    frames = frozenset({modes.MAV_FRAME_LOCAL_NED, modes.MAV_FRAME_LOCAL_OFFSET_NED,
                        modes.MAV_FRAME_BODY_NED, modes.MAV_FRAME_BODY_OFFSET_NED})
    offboard_mode = "GUIDED"
    firmware_version = (4, 5)
    param_encoding_capability = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    # AP_AHRS::set_home sends MSG_HOME and MSG_ORIGIN when they are set; neither is in a
    # periodic stream group (GCS_Common.cpp); both answer MAV_CMD_REQUEST_MESSAGE
    on_change_streams = frozenset({"GPS_GLOBAL_ORIGIN", "HOME_POSITION"})
    home_local_xyz = False  # GCS_MAVLINK::send_home_position sends 0, 0, 0
    origin_reset_allowed = False

    def __init__(self, vehicle: str, params: ParamStore) -> None:
        super().__init__("ardupilot", vehicle, params)

    def initial_mode(self) -> str:
        return "STABILIZE" if self.is_copter else "HOLD"

    def behaviour(self, mode: str) -> Behaviour:
        table = _COPTER if self.is_copter else _ROVER
        found = table.get(mode)
        if found is not None:
            return found
        if self.is_copter or mode == "HOLD":
            return Behaviour.HOLD
        return Behaviour.IDLE

    def custom_mode(self, main: int, sub: int) -> int:
        del sub
        return main

    def mode_entered(self, logic: FlightLogic, name: str) -> None:
        del name
        logic.setpoint = None  # GUIDED starts from a position hold where it is

    def refuse_arm(self, logic: FlightLogic) -> int | None:
        if self.behaviour(logic.mode) in (Behaviour.LAND, Behaviour.RTL):
            logic.say(SEV_CRITICAL, f"Arm: Mode not armable: {logic.mode}")
            return FAILED
        return None

    def nav_takeoff(self, logic: FlightLogic, param7: float, now_s: float) -> int:
        del now_s
        if logic.mode != "GUIDED" or not logic.armed or not logic.landed() \
                or not math.isfinite(param7) or param7 <= 0.0:
            logic.say(SEV_WARNING, "Takeoff refused: need GUIDED, armed, landed, alt > 0")
            return FAILED
        logic.start_takeoff(param7)
        logic.setpoint = None
        return ACCEPTED

    def target_mask(self, type_mask: int) -> int:
        if not self.is_copter:
            return type_mask
        for group in _VECTOR_BITS:  # ArduCopter: one ignore bit ignores the whole vector
            if type_mask & group:
                type_mask |= group
        return type_mask

    def refuse_target(self, logic: FlightLogic, accel_used: bool) -> str | None:
        if not self.is_copter and accel_used:
            logic.say(SEV_WARNING, "Guided: accel target not supported, ignored")
            return "rover: acceleration targets not supported"
        return None

    def follows_targets(self, mode: str) -> bool:
        return mode == "GUIDED"

    def target_taken(self, logic: FlightLogic) -> None:
        """A target ends a GUIDED takeoff: ``ModeGuided::set_velaccel`` (and the position
        setters) leave SubMode::TakeOff for the target's submode at once."""
        logic.takeoff_alt_m = None

    def leaves_ground_on_velocity(self) -> bool:
        return False

    def failsafes(self, logic: FlightLogic, now_s: float) -> None:
        sp = logic.setpoint
        timeout = self.params.get("GUID_TIMEOUT")
        if logic.mode != "GUIDED" or sp is None or not sp.has_vel_or_acc or not sp.expires \
                or now_s - sp.received_s <= timeout:
            return
        logic.stop_in_place(now_s)
        logic.failsafe_events.append((now_s, "guided_timeout", logic.mode))
        if not self.is_copter:
            logic.say(SEV_WARNING, f"target not received last {timeout:g}secs, stopping")

    def takeoff_done(self, logic: FlightLogic, now_s: float, alt_m: float) -> None:
        if logic.setpoint is None:  # no target arrived during the climb: hold there
            logic.hold_position_target(alt_m, now_s)

    def auto_disarm(self, logic: FlightLogic, now_s: float, landed_for_s: float) -> None:
        del now_s
        limit = self.params.get("DISARM_DELAY")
        if self.behaviour(logic.mode) in (Behaviour.LAND, Behaviour.RTL) and logic.took_off \
                and landed_for_s > 1.0:
            logic.disarm("land complete")
        elif limit > 0 and landed_for_s > limit:
            logic.disarm("auto disarm")

    def velocity_loop(self) -> VelocityLoop:
        return ArduCopterVelocityLoop(self.params)
