"""The link's local origin against the mock over real UDP: GPS_GLOBAL_ORIGIN (asked for with
MAV_CMD_REQUEST_MESSAGE, since both autopilots send it only when it changes), HOME_POSITION
in full, and a PX4 EKF origin reset (SET_GPS_GLOBAL_ORIGIN from a ground station) that the
link sees as a new origin with the local position jumping by home's new local position."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pymap3d
import pytest
from autopilot_client import ApClient
from conftest import free_udp_port
from waiting import wait_until

from apf_mav.io.mavlink import LinkSettings, VehicleLink, connect_link
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]


@pytest.fixture
def rig(request: pytest.FixtureRequest) -> Iterator[tuple[VehicleLink, MockAutopilot, ApClient]]:
    backend, dialect = request.param
    port, gcs = free_udp_port(), free_udp_port()
    link = connect_link(LinkSettings(backend=backend, url=f"udpin://127.0.0.1:{port}",
                                     origin_request_s=0.5))
    ap = MockAutopilot(AutopilotConfig(dialect=dialect, links=[
        f"udpout://127.0.0.1:{port}", f"udpout://127.0.0.1:{gcs}"]),
        initial_position_ned=(12.0, -7.0, 0.0))
    ap.start()
    client = None
    try:
        client = ApClient(gcs)
        yield link, ap, client
    finally:
        if client is not None:
            client.close()
        link.close()
        ap.stop()


def _origin(link: VehicleLink):  # type: ignore[no-untyped-def]
    tel = link.telemetry()
    return None if tel is None else tel.origin


CASES = [("pymavlink", "px4"), ("pymavlink", "ardupilot"), ("mavsdk", "px4")]


@pytest.mark.parametrize("rig", CASES, indirect=True, ids=["-".join(c) for c in CASES])
def test_link_learns_the_origin_and_follows_a_reset(rig) -> None:  # type: ignore[no-untyped-def]
    link, ap, gcs = rig
    home = ap.config.home
    assert link.wait_autopilot(15.0)
    # the mock sent GPS_GLOBAL_ORIGIN once at boot, before the link listened: the link
    # must have asked for it
    wait_until(lambda: _origin(link) is not None
               and _origin(link).source == "gps_global_origin", 15.0, "the origin")
    o = _origin(link)
    assert (o.lat_deg, o.lon_deg) == (round(home.lat_deg * 1e7) / 1e7,
                                      round(home.lon_deg * 1e7) / 1e7)
    assert o.alt_amsl_m == pytest.approx(home.alt_m)
    assert link.telemetry().home_alt_amsl_m == pytest.approx(home.alt_m)
    # an EKF origin reset 150 m north-west of home, 10 m lower
    lat, lon, alt = pymap3d.ned2geodetic(150.0, -150.0, 10.0, home.lat_deg, home.lon_deg,
                                         home.alt_m)
    gcs.send("set_gps_global_origin_send", 1, round(lat * 1e7), round(lon * 1e7),
             round(alt * 1000), 0)
    if ap.config.dialect == "ardupilot":  # its origin is set: ArduPilot keeps it
        gcs.wait("HEARTBEAT")
        gcs.wait("HEARTBEAT")
        assert _origin(link).lat_deg == o.lat_deg
        return
    wait_until(lambda: _origin(link).lat_deg != o.lat_deg, 10.0, "the new origin")
    new = _origin(link)
    assert new.lat_deg == pytest.approx(round(lat * 1e7) / 1e7, abs=1e-9)
    # the vehicle did not move: its local position is now home's new local position
    # (the mock's exact offset) plus where it stood relative to home
    offset = np.array(pymap3d.geodetic2ned(home.lat_deg, home.lon_deg, home.alt_m,
                                           new.lat_deg, new.lon_deg, new.alt_amsl_m))
    want = offset + np.array([12.0, -7.0, 0.0])
    wait_until(lambda: np.allclose(link.telemetry().pos_ned_m, want, atol=0.05), 10.0,
               "the local position in the new frame")
    hp = gcs.wait("HOME_POSITION", timeout=5.0)  # PX4 reports home's local position
    np.testing.assert_allclose([hp.x, hp.y, hp.z], offset, atol=1e-3)


def test_px4_sends_gps_global_origin_only_when_it_changes() -> None:
    gcs_port = free_udp_port()
    ap = MockAutopilot(AutopilotConfig(dialect="px4", links=[f"udpout://127.0.0.1:{gcs_port}"]))
    ap.start()
    client = ApClient(gcs_port)
    try:
        # (the one sent at boot went out before this client listened)
        assert client.command(512, 49) == 0  # MAV_CMD_REQUEST_MESSAGE: sent on request
        first = client.wait("GPS_GLOBAL_ORIGIN", timeout=5.0)
        assert first.altitude == round(ap.config.home.alt_m * 1000)
        t_end = time.monotonic() + 3.0
        seen = 0
        while time.monotonic() < t_end:  # 3 s of its 1 Hz check: nothing changed
            msg = client._recv(0.2)
            seen += msg is not None and msg.get_type() == "GPS_GLOBAL_ORIGIN"
        assert seen == 0
    finally:
        client.close()
        ap.stop()
