"""MAV_CMD numbers the mock acts on, and the flight commands' dispatch to the flight logic.

Shared by the UDP mock (:mod:`sitl.autopilot`) and the simulated link
(:mod:`sitl.simlink`), so both answer a command with the same MAV_RESULT. The numbers are
``apf_mav.io.mavlink.protocol``'s.
"""

from __future__ import annotations

import math

from apf_mav.io.mavlink.protocol import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MavCmd
from sitl.flight import FORCE_DISARM_MAGIC, FlightLogic
from sitl.rules import UNSUPPORTED, AutopilotRules

MAV_CMD_NAV_RETURN_TO_LAUNCH = MavCmd.NAV_RETURN_TO_LAUNCH
MAV_CMD_NAV_LAND = MavCmd.NAV_LAND
MAV_CMD_NAV_TAKEOFF = MavCmd.NAV_TAKEOFF
MAV_CMD_DO_SET_MODE = MavCmd.DO_SET_MODE
MAV_CMD_COMPONENT_ARM_DISARM = MavCmd.COMPONENT_ARM_DISARM
MAV_CMD_GET_HOME_POSITION = MavCmd.GET_HOME_POSITION
MAV_CMD_SET_MESSAGE_INTERVAL = MavCmd.SET_MESSAGE_INTERVAL
MAV_CMD_REQUEST_MESSAGE = MavCmd.REQUEST_MESSAGE
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = MavCmd.REQUEST_AUTOPILOT_CAPABILITIES


def as_int(value: float) -> int:
    return int(value) if math.isfinite(value) else -1


def mode_from_params(rules: AutopilotRules, base: float, main: float,
                     sub: float) -> str | None:
    """The mode DO_SET_MODE's params name (param1 must carry CUSTOM_MODE_ENABLED)."""
    if not math.isfinite(base) or not int(base) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    return rules.mode_name(rules.custom_mode(as_int(main), as_int(sub)))


def flight_command(logic: FlightLogic, command: int, p: tuple[float, ...],
                   now_s: float) -> int:
    """Carry out one flight command (arm, mode, takeoff, land, return); a MAV_RESULT.

    ``p`` holds the 7 params of COMMAND_LONG (COMMAND_INT's x, y as floats)."""
    if command == MAV_CMD_COMPONENT_ARM_DISARM:
        return logic.arm(p[0] > 0.5, abs(p[1] - FORCE_DISARM_MAGIC) < 0.5, now_s)
    if command == MAV_CMD_DO_SET_MODE:
        name = mode_from_params(logic.rules, p[0], p[1], p[2])
        if name is None:
            return logic.rules.refusal
        return logic.set_mode(name, now_s)
    if command == MAV_CMD_NAV_TAKEOFF:
        return logic.nav_takeoff(p[6], now_s)
    if command == MAV_CMD_NAV_LAND:
        return logic.nav_land(now_s)
    if command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return logic.nav_rtl(now_s)
    return UNSUPPORTED
