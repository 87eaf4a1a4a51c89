"""The link's seams, one small Protocol per capability.

- :class:`TelemetrySource`: what the autopilot says (never blocks, except
  ``wait_autopilot``).
- :class:`SetpointSink`: what the loop streams every tick (never waits on the network).
- :class:`Commander`: mode, arming, takeoff and land requests: ``*_async`` forms return a
  :class:`concurrent.futures.Future` that always resolves to a :class:`CommandResult`
  (never raises: a lost ACK is a result with ``result=None``), so the loop keeps
  streaming while a command is in flight; the plain forms block on that future.
- :class:`VehicleLink`: all three, plus ``stats`` and ``close`` (a context manager).

A backend subclasses :class:`VehicleLink` explicitly and so inherits the blocking command
forms written here once. All methods of a backend are thread-safe.
"""

from __future__ import annotations

from concurrent.futures import Future
from typing import Protocol, Self, runtime_checkable

import numpy as np

from apf_mav.io.mavlink.settings import LinkSettings
from apf_mav.io.mavlink.types import CommandResult, LinkStats, Telemetry, YawTarget


@runtime_checkable
class TelemetrySource(Protocol):
    """The pinned autopilot's state as the link last heard it."""

    def telemetry(self) -> Telemetry | None:
        """The latest accepted state, or None before the first heartbeat and position.
        Non-blocking."""
        ...

    def autopilot_alive(self) -> bool:
        """True while the last accepted heartbeat is younger than heartbeat_timeout_s."""
        ...

    def wait_autopilot(self, timeout_s: float) -> bool:
        """Block until the pinned autopilot's heartbeat and a position have been heard."""
        ...


@runtime_checkable
class SetpointSink(Protocol):
    """Setpoints and the companion's heartbeat, sent from the control loop itself."""

    def send_velocity(self, vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray | None = None,
                      yaw: YawTarget | None = None) -> None:
        """Send one local-NED velocity setpoint (m/s), with acceleration feed-forward
        (m/s^2) where the dialect takes it (never to an ArduPilot rover) and a yaw or yaw
        rate where the vehicle honours it (not to rovers: PX4 ignores it, ArduPilot
        steers along the velocity). type_mask from
        :func:`~apf_mav.io.mavlink.protocol.velocity_mask` (3527 velocity only, 3079 with
        acceleration, 2503 / 1479 with yaw / yaw rate, ...). ValueError on a non-finite
        value or a shape other than (3,); nothing is sent then."""
        ...

    def stop_setpoints(self) -> None:
        """Stop any setpoint re-sending the backend does by itself (MAVSDK re-sends the
        last one at 20 Hz), without changing the mode; no-op for pymavlink. Call it when
        someone else took the mode: after it nothing leaves until the next send_velocity."""
        ...

    def send_heartbeat(self, state_ok: bool) -> None:
        """One HEARTBEAT as MAV_TYPE_ONBOARD_CONTROLLER (MAV_STATE_ACTIVE if state_ok,
        else MAV_STATE_CRITICAL). Call it from the control loop, about 1 Hz."""
        ...


@runtime_checkable
class Commander(Protocol):
    """Commands to the pinned autopilot; ``*_async`` never raise for a lost ACK."""

    def send_command_async(self, command: int, params: tuple[float, ...] = (),
                           ) -> Future[CommandResult]:
        """COMMAND_LONG with up to 7 params (ValueError otherwise), retried."""
        ...

    def arm_async(self, force: bool = False) -> Future[CommandResult]: ...
    def disarm_async(self, force: bool = False) -> Future[CommandResult]: ...

    def set_mode_async(self, name: str) -> Future[CommandResult]:
        """DO_SET_MODE for a mode name of the autopilot's dialect and vehicle
        (:mod:`apf_mav.io.mavlink.protocol`); ValueError for a name it has not."""
        ...

    def takeoff_async(self, alt_m: float) -> Future[CommandResult]:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m`` above home (PX4: sent AMSL)."""
        ...

    def land_async(self) -> Future[CommandResult]:
        """The LAND mode (a rover holds instead)."""
        ...

    def offboard_start_async(self) -> Future[CommandResult]:
        """OFFBOARD (PX4; setpoints must be streaming) or GUIDED (ArduPilot)."""
        ...

    def offboard_stop_async(self) -> Future[CommandResult]:
        """Hand over to the hold mode (PX4 LOITER, Copter BRAKE, Rover HOLD)."""
        ...

    # Blocking forms: each waits on the future its async form returns, which always
    # resolves (ACK, timeout after the retries, or the link closing): none can hang.
    def command(self, command: int, params: tuple[float, ...] = ()) -> CommandResult:
        return self.send_command_async(command, params).result()

    def arm(self, force: bool = False) -> CommandResult:
        return self.arm_async(force).result()

    def disarm(self, force: bool = False) -> CommandResult:
        return self.disarm_async(force).result()

    def set_mode(self, name: str) -> CommandResult:
        return self.set_mode_async(name).result()

    def takeoff(self, alt_m: float) -> CommandResult:
        return self.takeoff_async(alt_m).result()

    def land(self) -> CommandResult:
        return self.land_async().result()

    def offboard_start(self) -> CommandResult:
        return self.offboard_start_async().result()

    def offboard_stop(self) -> CommandResult:
        return self.offboard_stop_async().result()


@runtime_checkable
class VehicleLink(TelemetrySource, SetpointSink, Commander, Protocol):
    """A link to one pinned autopilot: telemetry, setpoints, commands, counters."""

    settings: LinkSettings

    @property
    def stats(self) -> LinkStats:
        """A snapshot of the counters."""
        ...

    def close(self) -> None:
        """Stop the link's threads, resolve pending commands ("link closed"), close the
        transport. Idempotent."""
        ...

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
