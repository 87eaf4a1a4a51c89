"""The companion config's own sections: ``[vehicle]``, ``[loop]``, ``[engage]``,
``[failsafe]``, ``[status]``, ``[log]`` (typed, frozen, range checked, unknown keys refused).

Light on purpose (pydantic only): the engagement machine takes :class:`EngageSection` and
:class:`FailsafeSection` as its parameters, so it imports this module, never the whole
config (which pulls in Zenoh and MAVLink settings).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class VehicleSection(Strict):
    """``[vehicle]``: who we are and what we expect to fly.

    ``name`` appears in the Zenoh keys (``apf/<name>/goal``, ``apf/fleet/<name>/state``),
    so it is limited to letters, digits, ``_`` and ``-``. ``dialect`` and ``type`` are
    expectations: the companion stays in WAIT_AUTOPILOT if the autopilot's HEARTBEAT says
    otherwise. ``ndim``: 2 plans in the (north, east) plane (a multicopter holds
    ``engage.takeoff_altitude_m``); 3 plans in NED (multicopter only).
    """

    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-]+$")]
    dialect: Literal["px4", "ardupilot"] = "px4"
    type: Literal["multicopter", "rover"] = "multicopter"
    ndim: Literal[2, 3] = 2

    @model_validator(mode="after")
    def _rover_is_2d(self) -> VehicleSection:
        if self.type == "rover" and self.ndim != 2:
            raise ValueError("ndim must be 2 for type = 'rover' (a rover plans in 2-D)")
        return self


class LoopSection(Strict):
    """``[loop]``: the fixed-rate control loop.

    ``rate_hz`` 1..100 (deadline scheduled). ``accel_feedforward``: send the planner's
    acceleration with the velocity (PX4 and ArduPilot copters; never to an ArduPilot
    rover, whatever this says). In 2-D a multicopter's vertical velocity holds the
    take-off altitude: ``vz = altitude_gain_1_s * (z_ref - z)``, clipped to
    ``max_climb_m_s``. ``planner_dt_s``: the planner's moving interval (the paper's
    dt): each tick commands ``v + acc dt`` (eq. 5's acceleration over one interval);
    about the vehicle's velocity time constant, so the vehicle realises the field's
    acceleration.
    """

    rate_hz: Annotated[float, Field(ge=1.0, le=100.0)] = 20.0
    accel_feedforward: bool = True
    altitude_gain_1_s: Annotated[float, Field(gt=0.0, le=10.0)] = 1.0
    max_climb_m_s: Annotated[float, Field(gt=0.0, le=10.0)] = 1.0
    heartbeat_hz: Annotated[float, Field(ge=1.0, le=10.0)] = 1.0
    planner_dt_s: Annotated[float, Field(gt=0.0, le=2.0)] = 0.3
    wake_on_sample: bool = True
    min_spacing_s: Annotated[float, Field(ge=0.001, le=0.1)] = 0.003
    max_rate_hz: Annotated[float, Field(ge=1.0, le=200.0)] = 100.0

    @model_validator(mode="after")
    def _max_rate(self) -> LoopSection:
        if self.max_rate_hz < self.rate_hz:
            raise ValueError(f"max_rate_hz = {self.max_rate_hz:g} is below rate_hz = "
                             f"{self.rate_hz:g} (it bounds the deadlines' ticks plus the "
                             "early ones)")
        return self


class EngageSection(Strict):
    """``[engage]``: how the companion takes the vehicle.

    ``mode``: ``auto`` engages once, as soon as the autopilot and a goal are seen;
    ``operator`` waits for ``{"command": "engage"}`` on ``apf/<vehicle>/command``.
    ``px4_takeoff``: ``offboard`` (stream, OFFBOARD, arm, climb on our own velocity
    setpoints; PX4 reads NAV_TAKEOFF's altitude as AMSL) or ``nav_takeoff`` (arm,
    NAV_TAKEOFF, then stream and OFFBOARD). ArduPilot copters always use NAV_TAKEOFF.
    """

    mode: Literal["auto", "operator"] = "operator"
    takeoff_altitude_m: Annotated[float, Field(ge=0.5, le=120.0)] = 5.0
    takeoff_tolerance_m: Annotated[float, Field(gt=0.0, le=10.0)] = 0.5
    stream_before_mode_s: Annotated[float, Field(ge=0.0, le=10.0)] = 1.0
    step_timeout_s: Annotated[float, Field(gt=0.0, le=120.0)] = 15.0
    command_retry_s: Annotated[float, Field(ge=0.1, le=10.0)] = 1.0
    px4_takeoff: Literal["offboard", "nav_takeoff"] = "offboard"


class FailsafeSection(Strict):
    """``[failsafe]``: what makes the companion let go, and how.

    ``goal_stale_s``: no accepted goal measurement for this long -> brake.
    ``telemetry_stale_s``: no position telemetry for this long -> brake.
    ``brake_s``: zero velocity setpoints this long, then the hold mode (or land, with
    ``after_brake = "land"``) is requested; ``hold_confirm_timeout_s`` bounds the wait for
    the autopilot to show it. ``on_mode_change = "release"``: a mode changed by someone
    else stops the setpoints within one tick and the mode is never taken back until an
    operator engages again (the only policy: a companion must not fight the pilot).
    ``shutdown_brake_s`` + ``shutdown_hold_timeout_s`` (at most 1.5 s) bound the exit on
    SIGTERM/SIGINT, which must finish within 2 s.
    """

    goal_stale_s: Annotated[float, Field(ge=0.05, le=60.0)] = 1.0
    telemetry_stale_s: Annotated[float, Field(ge=0.05, le=10.0)] = 0.5
    brake_s: Annotated[float, Field(ge=0.0, le=30.0)] = 1.0
    hold_confirm_timeout_s: Annotated[float, Field(gt=0.0, le=30.0)] = 3.0
    after_brake: Literal["hold", "land"] = "hold"
    on_mode_change: Literal["release"] = "release"
    shutdown_brake_s: Annotated[float, Field(ge=0.0, le=1.0)] = 0.3
    shutdown_hold_timeout_s: Annotated[float, Field(gt=0.0, le=1.5)] = 1.0

    @model_validator(mode="after")
    def _bounded_exit(self) -> FailsafeSection:
        total = self.shutdown_brake_s + self.shutdown_hold_timeout_s
        if total > 1.5:
            raise ValueError(f"shutdown_brake_s + shutdown_hold_timeout_s = {total:g} s; "
                             "allowed at most 1.5 s (the process must exit within 2 s)")
        return self


class StatusSection(Strict):
    """``[status]``: the status message on ``apf/<vehicle>/status`` and the fleet track.

    ``rate_hz`` of the status JSON (0.1..10). ``fleet_publish``: publish our own state as
    a track on ``apf/fleet/<vehicle>/state`` at ``fleet_rate_hz``; ``fleet_subscribe``:
    avoid the other vehicles' published states as obstacles.
    """

    rate_hz: Annotated[float, Field(ge=0.1, le=10.0)] = 1.0
    fleet_publish: bool = True
    fleet_subscribe: bool = True
    fleet_rate_hz: Annotated[float, Field(ge=1.0, le=100.0)] = 10.0
    subscriber_capacity: Annotated[int, Field(ge=8, le=100_000)] = 1024


class LogSection(Strict):
    """``[log]``: the flight log, one MCAP file set per run (:mod:`apf_mav.log`).

    On by default, as flight stacks do (PX4 logs every flight): the flight worth studying
    is the one nobody planned to log. ``dir``: where the files go; unset, the service's
    state directory (``$STATE_DIRECTORY/flightlogs``, systemd's ``StateDirectory=``), else
    ``$XDG_STATE_HOME/apf-mav/flightlogs`` (``~/.local/state/apf-mav/flightlogs``).
    A file is closed and the next one begun past ``max_file_mb``; the oldest files in
    ``dir`` are deleted to keep at most ``max_files`` files, ``max_total_mb`` in all and
    ``min_free_mb`` free on the disk. ``queue_ticks``: ticks buffered for the writer
    thread (a slow disk drops ticks beyond it, counted, never stalls the loop);
    ``flush_s``: how often the file is flushed and synced (what a power loss can cost);
    ``scene_hz``: how often the Foxglove 3-D scene (``/viz/*``) is written (0: never;
    every other channel has every tick).
    """

    enabled: bool = True
    dir: Path | None = None
    max_file_mb: Annotated[float, Field(ge=0.05, le=4096.0)] = 128.0
    max_files: Annotated[int, Field(ge=1, le=100_000)] = 200
    max_total_mb: Annotated[float, Field(ge=0.05, le=1_000_000.0)] = 2048.0
    min_free_mb: Annotated[float, Field(ge=0.0, le=1_000_000.0)] = 256.0
    queue_ticks: Annotated[int, Field(ge=16, le=1_000_000)] = 600
    flush_s: Annotated[float, Field(ge=0.05, le=60.0)] = 1.0
    scene_hz: Annotated[float, Field(ge=0.0, le=100.0)] = 10.0

    def resolved_dir(self, env: Mapping[str, str] | None = None) -> Path:
        """``dir``, or the default above (``env``: the environment, ``os.environ``)."""
        if self.dir is not None:
            return self.dir.expanduser()
        env = os.environ if env is None else env
        state = env.get("STATE_DIRECTORY", "").split(":")[0]
        if state:
            return Path(state) / "flightlogs"
        xdg = env.get("XDG_STATE_HOME", "")
        base = Path(xdg) if xdg else Path(env.get("HOME") or Path.home()) / ".local" / "state"
        return base / "apf-mav" / "flightlogs"

    @model_validator(mode="after")
    def _file_fits(self) -> LogSection:
        if self.max_file_mb > self.max_total_mb:
            raise ValueError(f"max_file_mb ({self.max_file_mb:g}) must be at most "
                             f"max_total_mb ({self.max_total_mb:g})")
        return self
