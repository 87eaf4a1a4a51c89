"""What crosses the engagement machine's boundary: states, setpoint kinds, actions, the
parameters, the observation in, the memory, the decision out (see
:mod:`apf_mav.companion.engagement` for the rules)."""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from apf_mav.companion.sections import EngageSection, FailsafeSection
from apf_mav.io.mavlink.protocol import HOLD_MODE, LAND_MODE, OFFBOARD_MODE

if TYPE_CHECKING:
    from apf_mav.companion.config import CompanionConfig


class State(enum.StrEnum):
    WAIT_AUTOPILOT = "WAIT_AUTOPILOT"
    READY = "READY"
    MODE_SWITCH = "MODE_SWITCH"
    ARMING = "ARMING"
    TAKEOFF = "TAKEOFF"
    STREAMING = "STREAMING"
    ENGAGED = "ENGAGED"
    BRAKE = "BRAKE"
    HANDOVER = "HANDOVER"
    HOLD = "HOLD"
    LANDING = "LANDING"
    PREEMPTED = "PREEMPTED"
    STOPPED = "STOPPED"


class Setpoint(enum.StrEnum):
    """What the loop streams this tick."""

    NONE = "none"  # nothing: the companion does not own the vehicle
    ZERO = "zero"  # zero velocity (brake)
    CLIMB = "climb"  # zero horizontal velocity, a multicopter climbs to / holds the
    #                  take-off altitude (the engage stream before and after the switch)
    FIELD = "field"  # the planner's velocity (and acceleration feed-forward)


ENGAGE_STEPS = (State.MODE_SWITCH, State.ARMING, State.TAKEOFF, State.STREAMING)
IDLE_STATES = (State.READY, State.HOLD, State.LANDING, State.PREEMPTED)

Command = Literal["engage", "disengage", "hold", "land"]
COMMANDS: tuple[str, ...] = ("engage", "disengage", "hold", "land")


@dataclass(frozen=True, slots=True)
class Action:
    """A MAVLink command for the link to send (non-blocking).

    ``kind`` is ``arm``, ``set_mode`` (with ``mode``), ``takeoff`` (with ``altitude_m``,
    metres above home) or ``land``.
    """

    kind: Literal["arm", "set_mode", "takeoff", "land"]
    mode: str | None = None
    altitude_m: float | None = None


@dataclass(frozen=True, slots=True)
class EngageParams:
    """The machine's parameters: the config's ``[engage]`` and ``[failsafe]`` sections as
    they are (seconds and metres), for the configured dialect and vehicle type.

    :meth:`from_config` is the one mapping from a :class:`CompanionConfig`; the mode
    names follow from the dialect and type (:mod:`apf_mav.io.mavlink.protocol` spelling).
    """

    dialect: Literal["px4", "ardupilot"]
    vehicle_type: Literal["multicopter", "rover"]
    engage: EngageSection = dataclasses.field(default_factory=EngageSection)
    failsafe: FailsafeSection = dataclasses.field(default_factory=FailsafeSection)

    @classmethod
    def from_config(cls, cfg: CompanionConfig) -> EngageParams:
        return cls(cfg.vehicle.dialect, cfg.vehicle.type, cfg.engage, cfg.failsafe)

    @property
    def auto_engage(self) -> bool:
        return self.engage.mode == "auto"

    @property
    def px4_offboard_takeoff(self) -> bool:
        return self.engage.px4_takeoff == "offboard"

    @property
    def offboard_mode(self) -> str:
        return OFFBOARD_MODE[self.dialect]

    @property
    def hold_mode(self) -> str:
        return HOLD_MODE[(self.dialect, self.vehicle_type)]

    @property
    def land_mode(self) -> str:
        return LAND_MODE[self.dialect]

    def engage_sequence(self) -> tuple[State, ...]:
        if self.vehicle_type == "rover":
            return (State.ARMING, State.STREAMING, State.MODE_SWITCH)
        if self.dialect == "px4" and self.px4_offboard_takeoff:
            return (State.STREAMING, State.MODE_SWITCH, State.ARMING, State.TAKEOFF)
        if self.dialect == "px4":
            return (State.ARMING, State.TAKEOFF, State.STREAMING, State.MODE_SWITCH)
        return (State.MODE_SWITCH, State.ARMING, State.TAKEOFF)


@dataclass(frozen=True, slots=True)
class Observation:
    """What the loop knows at one tick.

    Attributes
    ----------
    now_s : float
        Monotonic time of the tick, seconds.
    telemetry_age_s : float or None
        Age of the newest telemetry from the pinned autopilot; ``None`` if never seen.
    dialect, vehicle_type : str or None
        As the autopilot's HEARTBEAT says; must match the config to leave WAIT_AUTOPILOT.
    armed : bool
    mode : str or None
        Current mode name (``apf_mav.io.mavlink.protocol`` spelling).
    landed : bool or None
    altitude_m : float or None
        Height above home, metres (minus the NED down coordinate).
    goal_age_s : float or None
        Time since the last accepted goal measurement; ``None`` if there is none.
    planner_error : str or None
        Set when this tick's planner step raised or gave a non-finite value.
    command : str or None
        An operator command received this tick (``engage|disengage|hold|land``).
    shutdown : bool
        SIGTERM/SIGINT seen.
    stalled : bool
        This tick started more than ``failsafe.telemetry_stale_s`` after the previous one
        (the process was stopped or starved): a companion that owns the vehicle brakes.
    """

    now_s: float
    telemetry_age_s: float | None = None
    dialect: str | None = None
    vehicle_type: str | None = None
    armed: bool = False
    mode: str | None = None
    landed: bool | None = None
    altitude_m: float | None = None
    goal_age_s: float | None = None
    planner_error: str | None = None
    command: str | None = None
    shutdown: bool = False
    stalled: bool = False


@dataclass(frozen=True, slots=True)
class MachineState:
    """The machine's memory between ticks (immutable; each tick returns a new one)."""

    state: State = State.WAIT_AUTOPILOT
    since_s: float = 0.0
    steps: tuple[State, ...] = ()  # engage steps still to do after the current one
    last_command_s: float | None = None
    streaming: bool = False  # the pre-switch stream has started (engage sequence)
    owned: bool = False  # the engage sequence has seen OFFBOARD/GUIDED
    reason: str | None = None  # failsafe / refusal reason shown in the status
    auto_pending: bool = True  # config ``auto``: engage once, at the first chance
    shutting_down: bool = False
    handover_mode: str | None = None


@dataclass(frozen=True, slots=True)
class Decision:
    """What the loop does this tick."""

    state: State
    setpoint: Setpoint
    actions: tuple[Action, ...] = ()
    reason: str | None = None
    done: bool = False


def owns_vehicle(ms: MachineState) -> bool:
    """True while the companion is the one sending setpoints: ENGAGED, BRAKE, HANDOVER,
    and an engage step once its stream has started (e.g. PX4's take-off on our own
    setpoints). The one definition: the shutdown and the emergency release use it."""
    return ms.state in (State.ENGAGED, State.BRAKE, State.HANDOVER) or (
        ms.state in ENGAGE_STEPS and ms.streaming)
