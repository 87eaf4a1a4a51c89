"""The companion config's ``[geodetic]`` and ``[yaw]`` sections (typed, frozen, checked).

``[geodetic]``: how global (WGS84) tracks are placed in the local NED frame (the frame's
origin comes from the autopilot: :mod:`apf_mav.estimation.geodetic`). ``[yaw]``: where the
vehicle points while the companion flies it (:mod:`apf_mav.companion.yaw`).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from apf_mav.companion.sections import Strict
from apf_mav.estimation.geodetic import GEOID_HEIGHT_RANGE_M


class GeodeticSection(Strict):
    """``[geodetic]``.

    ``geoid_height_m``: the geoid's height above the WGS84 ellipsoid at the vehicle's
    origin (N; e.g. +48 at Zurich, -30 in Florida; look it up once for the site). Needed
    only for tracks with ``altitude_ref = "ellipsoid"`` (no geoid model is available
    offline, so it cannot be computed); without it such tracks are refused with that
    reason. ``amsl`` and ``relative_home`` tracks need nothing.
    """

    geoid_height_m: Annotated[float, Field(ge=GEOID_HEIGHT_RANGE_M[0],
                                           le=GEOID_HEIGHT_RANGE_M[1])] | None = None


class YawSection(Strict):
    """``[yaw]``: the heading sent with each setpoint (multicopters; rovers ignore it).

    ``mode``: ``off`` (no yaw in the setpoint: the autopilot keeps its own heading; the
    default), ``hold`` (the heading when the companion took the vehicle, from ATTITUDE),
    ``face_goal`` (towards the goal's position), ``face_velocity`` (along the commanded
    horizontal velocity; below ``min_speed_m_s`` the last heading is kept), ``fixed``
    (``fixed_deg`` from north, clockwise). The commanded heading turns at most
    ``max_rate_deg_s`` (the companion rate-limits its own target; the autopilot's own
    limit applies on top). ``face_goal`` keeps the last heading within
    ``min_distance_m`` of the goal (where its bearing is noise).
    """

    mode: Literal["off", "hold", "face_goal", "face_velocity", "fixed"] = "off"
    fixed_deg: Annotated[float, Field(ge=-360.0, le=360.0)] = 0.0
    max_rate_deg_s: Annotated[float, Field(gt=0.0, le=720.0)] = 45.0
    min_speed_m_s: Annotated[float, Field(ge=0.0, le=10.0)] = 0.3
    min_distance_m: Annotated[float, Field(ge=0.0, le=100.0)] = 1.0
