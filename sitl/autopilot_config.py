"""Configuration of the mock autopilot: the ``[autopilot]`` table of ``config/sitl.toml``.

Every model refuses unknown keys (``extra='forbid'``) so a misspelt key is an error that
names the key, never a silently ignored setting. ``sitl/config.py`` nests
:class:`AutopilotConfig` under ``[autopilot]``; a test can build one directly::

    AutopilotConfig(dialect="ardupilot", links=["udpout://127.0.0.1:14540"])
"""

from __future__ import annotations

import logging
import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from sitl.params import ParamStore

log = logging.getLogger(__name__)

# Telemetry streams the autopilot can produce, and their default rates (Hz).
DEFAULT_STREAM_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "SYSTEM_TIME": 1.0,
    "EXTENDED_SYS_STATE": 2.0,
    "HOME_POSITION": 0.5,
    "LOCAL_POSITION_NED": 30.0,
    "ATTITUDE": 30.0,
    "GLOBAL_POSITION_INT": 10.0,
    "GPS_GLOBAL_ORIGIN": 1.0,  # checked at this rate, sent on change (rules.on_change_streams)
}

_LINK_SCHEMES = ("udpout", "udpin", "tcpin", "tcpout")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Probability = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]


class HomeConfig(_Strict):
    """Home position: origin of the local NED frame (flat-earth conversion around it)."""

    lat_deg: Annotated[float, Field(ge=-89.0, le=89.0)] = 47.397742
    lon_deg: Annotated[float, Field(ge=-180.0, le=180.0)] = 8.545594
    alt_m: Annotated[float, Field(ge=-500.0, le=9000.0)] = 488.0


class LinkFaults(_Strict):
    """Faults on one direction of the MAVLink link (applied per UDP/TCP packet)."""

    loss_probability: Probability = 0.0
    delay_ms: Annotated[float, Field(ge=0.0, le=10_000.0)] = 0.0
    jitter_ms: Annotated[float, Field(ge=0.0, le=10_000.0)] = 0.0
    duplicate_probability: Probability = 0.0

    @property
    def active(self) -> bool:
        return bool(self.loss_probability or self.delay_ms or self.jitter_ms
                    or self.duplicate_probability)


class FaultsConfig(_Strict):
    """Fault injection: ``inbound`` = packets to the autopilot, ``outbound`` = from it.

    ``both`` applies to the directions that are not given explicitly.
    """

    seed: int = 0
    both: LinkFaults | None = None
    inbound: LinkFaults | None = None
    outbound: LinkFaults | None = None

    def for_inbound(self) -> LinkFaults:
        return self.inbound or self.both or LinkFaults()

    def for_outbound(self) -> LinkFaults:
        return self.outbound or self.both or LinkFaults()


class WindConfig(_Strict):
    """Gusts as an Ornstein-Uhlenbeck wind velocity felt through the velocity loop."""

    enabled: bool = False
    gust_std_m_s: NonNegFloat = 0.5
    gust_time_constant_s: PosFloat = 2.0


class DynamicsConfig(_Strict):
    """Vehicle dynamics. Speed and acceleration limits and the velocity-loop gains live in
    the parameters (MPC_XY_VEL_MAX, MPC_XY_VEL_P_ACC, WPNAV_ACCEL, PSC_JERK_XY, ...) so a
    client can read and change them.

    ``model``: a multicopter's velocity response: ``first_order`` (default) is a
    first-order lag with ``velocity_time_constant_s`` and the acceleration limits (rovers
    always use it); ``autopilot`` models the autopilot's own loop from its source (PX4's
    velocity PID, ArduCopter's jerk-limited shaping; ``sitl/vehicle_loops.py``), slower
    than the default (63 % of a step in 0.66-1.8 s, not 0.3 s): the default stays the
    first-order lag until the companion's safety margins are set from those responses."""

    model: Literal["autopilot", "first_order"] = "first_order"
    velocity_time_constant_s: PosFloat = 0.3
    rover_model: Literal["holonomic", "heading_speed"] = "heading_speed"
    position_gain_1_s: PosFloat = 1.0
    wind: WindConfig = WindConfig()


PX4_UNSIGNED_OK = ["HEARTBEAT", "RADIO_STATUS", "ADSB_VEHICLE", "COLLISION"]


class SigningConfig(_Strict):
    """MAVLink 2 message signing: outgoing packets signed, incoming ones checked.

    ``accept_unsigned`` lists the messages taken unsigned (PX4's list by default), so an
    unsigned client is heard (its HEARTBEAT) but cannot command.
    """

    key_hex: Annotated[str, Field(pattern=r"^[0-9a-fA-F]{64}$")]
    link_id: Annotated[int, Field(ge=0, le=255)] = 0
    accept_unsigned: list[str] = Field(default_factory=lambda: list(PX4_UNSIGNED_OK))

    @field_validator("accept_unsigned")
    @classmethod
    def _check_names(cls, names: list[str]) -> list[str]:
        from pymavlink.dialects.v20 import common

        unknown = [n for n in names if not hasattr(common, f"MAVLINK_MSG_ID_{n}")]
        if unknown:
            raise ValueError(f"not MAVLink message names: {unknown} (e.g. RADIO_STATUS)")
        return names

    @property
    def key(self) -> bytes:
        return bytes.fromhex(self.key_hex)


class AutopilotConfig(_Strict):
    """The mock autopilot.

    Attributes
    ----------
    dialect, vehicle
        ``px4`` (default) or ``ardupilot``; ``multicopter`` or ``rover``.
    system_id, component_id
        Its MAVLink ids (component 1 = MAV_COMP_ID_AUTOPILOT1, what MAVSDK expects).
    links
        Endpoints, MAVSDK/MAVProxy spelling: ``udpout://HOST:PORT`` (send there from an
        ephemeral port, answer whoever talks back: PX4 SITL's 14540/14550 links),
        ``udpin://HOST:PORT`` (bind, answer every sender), ``tcpin://HOST:PORT`` (listen,
        several clients), ``tcpout://HOST:PORT`` (connect, retried).
    rate_hz
        Physics and telemetry scheduler rate.
    stream_rates_hz
        Initial rates of the telemetry streams (0 = off), changed at run time by
        MAV_CMD_SET_MESSAGE_INTERVAL.
    params
        Overrides of the dialect's parameters (``sitl/params.py``), e.g.
        ``{COM_OF_LOSS_T = 0.5}``; unknown names are refused.
    signing
        MAVLink 2 signing (key as 64 hex digits); none by default.
    """

    dialect: Literal["px4", "ardupilot"] = "px4"
    vehicle: Literal["multicopter", "rover"] = "multicopter"
    system_id: Annotated[int, Field(ge=1, le=255)] = 1
    component_id: Annotated[int, Field(ge=1, le=255)] = 1
    links: list[str] = Field(default_factory=lambda: ["udpout://127.0.0.1:14540",
                                                      "udpout://127.0.0.1:14550"])
    rate_hz: Annotated[float, Field(ge=10.0, le=400.0)] = 50.0
    stream_rates_hz: dict[str, NonNegFloat] = Field(default_factory=dict)
    home: HomeConfig = HomeConfig()
    params: dict[str, float] = Field(default_factory=dict)
    dynamics: DynamicsConfig = DynamicsConfig()
    faults: FaultsConfig = FaultsConfig()
    signing: SigningConfig | None = None

    @model_validator(mode="before")
    @classmethod
    def _drop_removed_keys(cls, data: object) -> object:
        if isinstance(data, dict) and "offboard_stream_required_s" in data:
            data = {k: v for k, v in data.items() if k != "offboard_stream_required_s"}
            log.warning("autopilot: offboard_stream_required_s is no longer used: like PX4 "
                        "(offboardCheck.cpp) the mock accepts OFFBOARD while the newest "
                        "setpoint is younger than COM_OF_LOSS_T; remove the key")
        return data

    @field_validator("links")
    @classmethod
    def _check_links(cls, links: list[str]) -> list[str]:
        for link in links:
            parse_link(link)
        return links

    @field_validator("stream_rates_hz")
    @classmethod
    def _check_streams(cls, rates: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(rates) - set(DEFAULT_STREAM_RATES_HZ))
        if unknown:
            raise ValueError(f"unknown stream(s) {unknown}: known are "
                             f"{sorted(DEFAULT_STREAM_RATES_HZ)}")
        return rates

    @field_validator("params")
    @classmethod
    def _check_params_finite(cls, params: dict[str, float]) -> dict[str, float]:
        bad = sorted(k for k, v in params.items() if not math.isfinite(v))
        if bad:
            raise ValueError(f"parameter(s) {bad} must be finite numbers")
        return params

    @model_validator(mode="after")
    def _check_param_names(self) -> AutopilotConfig:
        ParamStore(self.dialect, self.vehicle, self.params)  # unknown or out of range: error
        return self

    def initial_stream_rates_hz(self) -> dict[str, float]:
        return {**DEFAULT_STREAM_RATES_HZ, **self.stream_rates_hz}


def parse_link(link: str) -> tuple[str, str, int]:
    """``'udpout://127.0.0.1:14540'`` -> ``('udpout', '127.0.0.1', 14540)``.

    Raises
    ------
    ValueError
        Naming the link and the expected form.
    """
    scheme, sep, rest = link.partition("://")
    host, colon, port_s = rest.rpartition(":")
    if not sep or scheme not in _LINK_SCHEMES or not colon or not host:
        raise ValueError(f"link {link!r}: expected SCHEME://HOST:PORT with SCHEME one of "
                         f"{', '.join(_LINK_SCHEMES)}, e.g. udpout://127.0.0.1:14540")
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"link {link!r}: port {port_s!r} is not a number") from None
    if not 0 <= port <= 65535 or (port == 0 and scheme in ("udpout", "tcpout")):
        raise ValueError(f"link {link!r}: port {port} out of range")
    return scheme, host, port
