"""A client nobody here wrote flies the mock autopilot: MAVSDK (the native 4.x wheel).

The autopilot's ``udpout`` link sends to the port MAVSDK listens on with
``udpin://0.0.0.0:PORT``, exactly like PX4 SITL and port 14540. MAVSDK connects, sees a
healthy autopilot (global position, home, armable), arms, takes off, starts offboard and
flies a velocity NED leg. The velocity loop is the first-order model (``dynamics.model =
"first_order"``, 0.3 s) so the tolerances below hold after 1.6 s. Tolerances: velocity
within 0.05 m/s of the command in steady state; displacement over a wall-clock-timed
interval within 5 % + 0.1 m of v * dt (telemetry is 30 Hz, so each sample may be up to ~35 ms old).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import mavsdk  # a required dependency: a missing wheel must fail, not skip
import pytest
from conftest import free_udp_port
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = pytest.mark.integration


def _until(pred: Callable[[], Any], timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


@pytest.fixture
def mavsdk_px4() -> Iterator[tuple[MockAutopilot, Any]]:
    yield from _connected("px4")


@pytest.fixture
def mavsdk_ardupilot() -> Iterator[tuple[MockAutopilot, Any]]:
    yield from _connected("ardupilot")


def _connected(dialect: str) -> Iterator[tuple[MockAutopilot, Any]]:
    port = free_udp_port()
    quick = ({"MPC_TKO_SPEED": 3.0, "MPC_LAND_SPEED": 2.0} if dialect == "px4"
             else {"WPNAV_SPEED_UP": 500.0})
    ap = MockAutopilot(AutopilotConfig(dialect=dialect,  # type: ignore[arg-type]
                                       links=[f"udpout://127.0.0.1:{port}"], params=quick,
                                       dynamics={"model": "first_order"}))
    ap.start()
    m = None
    try:
        m = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(
            mavsdk.ComponentType.COMPANION_COMPUTER))
        assert m.add_any_connection(f"udpin://0.0.0.0:{port}") == \
            mavsdk.ConnectionResult.SUCCESS
        system = m.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the mock autopilot"
        yield ap, system
    finally:
        if m is not None:
            m.destroy()
        ap.stop()


def test_mavsdk_arms_takes_off_and_flies_an_offboard_velocity_leg(
        mavsdk_px4: tuple[MockAutopilot, Any]) -> None:
    ap, system = mavsdk_px4
    tel, action, offboard = Telemetry(system), Action(system), Offboard(system)
    health = _until(lambda: (h := tel.health()).is_global_position_ok
                    and h.is_home_position_ok and h.is_armable and h, 10.0, "healthy")
    assert health.is_local_position_ok
    assert tel.flight_mode() == FlightMode.POSCTL
    assert tel.landed_state() == LandedState.ON_GROUND

    action.set_takeoff_altitude(2.0)
    action.arm()
    _until(tel.armed, 5.0, "armed")
    action.takeoff()
    _until(lambda: tel.flight_mode() == FlightMode.HOLD, 15.0, "takeoff done (HOLD)")
    assert tel.in_air()
    assert -tel.position_velocity_ned().position.down_m == pytest.approx(2.0, abs=0.15)

    offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    offboard.start()  # at once, as PX4 takes it (offboardCheck.cpp: a recent setpoint)
    _until(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 5.0, "OFFBOARD")

    _fly_leg(tel, offboard, (1.0, -0.5, -0.3))  # north, east, down (0.3 m/s up)
    truth = ap.truth()
    assert truth.mode == "OFFBOARD" and truth.armed and not truth.landed

    offboard.stop()  # MAVSDK puts PX4 into Hold
    _until(lambda: tel.flight_mode() == FlightMode.HOLD, 5.0, "HOLD after offboard stop")
    action.land()
    _until(lambda: tel.landed_state() == LandedState.ON_GROUND, 20.0, "landed")


def _fly_leg(tel: Any, offboard: Any, vel: tuple[float, float, float]) -> None:
    """Command ``vel`` and check the velocity and the displacement MAVSDK reports."""
    offboard.set_velocity_ned(VelocityNedYaw(*vel, 0.0))
    time.sleep(1.6)  # > 5 time constants
    t1, pv1 = time.monotonic(), tel.position_velocity_ned()
    time.sleep(1.5)
    t2, pv2 = time.monotonic(), tel.position_velocity_ned()
    got_v = (pv2.velocity.north_m_s, pv2.velocity.east_m_s, pv2.velocity.down_m_s)
    for got, want in zip(got_v, vel, strict=True):
        assert got == pytest.approx(want, abs=0.05)
    p1 = (pv1.position.north_m, pv1.position.east_m, pv1.position.down_m)
    p2 = (pv2.position.north_m, pv2.position.east_m, pv2.position.down_m)
    for a, b, want in zip(p1, p2, vel, strict=True):
        assert b - a == pytest.approx(want * (t2 - t1), rel=0.05, abs=0.1)


def test_mavsdk_flies_the_ardupilot_copter_in_guided(
        mavsdk_ardupilot: tuple[MockAutopilot, Any]) -> None:
    ap, system = mavsdk_ardupilot
    tel, action, offboard = Telemetry(system), Action(system), Offboard(system)
    _until(lambda: (h := tel.health()).is_global_position_ok and h.is_home_position_ok
           and h.is_armable, 10.0, "healthy")
    assert tel.flight_mode() == FlightMode.STABILIZED  # MAVSDK's name for STABILIZE
    action.set_takeoff_altitude(2.0)
    action.arm()
    action.takeoff()  # MAVSDK switches to GUIDED, then MAV_CMD_NAV_TAKEOFF
    _until(lambda: -tel.position_velocity_ned().position.down_m > 1.9, 15.0, "at 2 m")
    assert ap.truth().mode == "GUIDED"
    offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    offboard.start()  # GUIDED needs no prior stream
    _fly_leg(tel, offboard, (-0.8, 0.6, 0.0))
    truth = ap.truth()
    assert truth.mode == "GUIDED" and truth.armed and not truth.landed
