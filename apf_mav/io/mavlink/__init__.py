"""The companion's MAVLink link: small interfaces, two backends, one factory.

The daemon codes to :class:`VehicleLink` (or the smaller :class:`TelemetrySource`,
:class:`SetpointSink`, :class:`Commander` it is made of) and opens a link with
:func:`connect_link` from a validated :class:`LinkSettings`.

Modules: :mod:`~apf_mav.io.mavlink.protocol` (MAVLink numbers, mode tables; shared with
``sitl/``), :mod:`~apf_mav.io.mavlink.settings`, :mod:`~apf_mav.io.mavlink.types`,
:mod:`~apf_mav.io.mavlink.interfaces`, :mod:`~apf_mav.io.mavlink.state` (telemetry
checked where it enters), :mod:`~apf_mav.io.mavlink.clock` (the autopilot's time),
:mod:`~apf_mav.io.mavlink.transport` (UDP pinned to the autopilot, TCP, serial),
:mod:`~apf_mav.io.mavlink.signing`, and one module per backend
(:mod:`~apf_mav.io.mavlink.pymavlink_backend`, :mod:`~apf_mav.io.mavlink.mavsdk_backend`),
imported only when chosen (MAVSDK loads a native library).

Safety contracts (both backends)
--------------------------------
- ``send_velocity`` refuses non-finite values and wrong shapes with ``ValueError`` and
  sends nothing; it never sends acceleration to an ArduPilot rover.
- The autopilot is pinned by ``target_sysid``/``target_compid``: traffic from any other
  system never updates telemetry nor resolves a command. On UDP (pymavlink) the link also
  pins the autopilot's *address* and talks to no one else.
- Telemetry is checked where it enters: non-finite, out-of-range and stale samples are
  dropped and counted (:class:`LinkStats`), never reach :class:`Telemetry`; ages are on
  the autopilot's own clock.
- With a signing key (pymavlink only) everything sent is signed and only correctly
  signed traffic from the pinned autopilot counts for telemetry, liveness and ACKs.
"""

from __future__ import annotations

from apf_mav.io.mavlink.interfaces import Commander, SetpointSink, TelemetrySource, VehicleLink
from apf_mav.io.mavlink.settings import ConnectionSpec, LinkSettings, parse_connection_string
from apf_mav.io.mavlink.types import CommandResult, LinkError, LinkStats, Telemetry, YawTarget

__all__ = ["CommandResult", "Commander", "ConnectionSpec", "LinkError", "LinkSettings",
           "LinkStats", "SetpointSink", "Telemetry", "TelemetrySource", "VehicleLink",
           "YawTarget", "connect_link", "parse_connection_string"]


def connect_link(settings: LinkSettings) -> VehicleLink:
    """Open the link ``settings`` describe (backend chosen there).

    Returns at once; use :meth:`VehicleLink.wait_autopilot` to wait for the autopilot.

    Raises
    ------
    LinkError
        If the transport cannot be opened (port in use, device missing, TCP refused), or
        the signing key cannot be loaded; the message says what to fix.
    """
    if settings.backend == "mavsdk":
        from apf_mav.io.mavlink.mavsdk_backend import MavsdkLink

        return MavsdkLink(settings)
    from apf_mav.io.mavlink.pymavlink_backend import PymavlinkLink

    return PymavlinkLink(settings)
