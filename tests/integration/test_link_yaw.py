"""The yaw target in the pymavlink link's SET_POSITION_TARGET_LOCAL_NED over real UDP: the
type mask says which of yaw / yaw rate is sent (PROTOCOL.md), and rovers get none."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import free_udp_port
from link_peer import PeerAutopilot, PeerConfig

from apf_mav.io.mavlink import LinkSettings, YawTarget, connect_link

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

VEL = np.array([1.0, 0.5, 0.0])
ACC = np.array([0.2, 0.0, 0.0])


@pytest.mark.parametrize(("dialect", "vehicle", "acc", "yaw", "mask", "yaw_sent", "rate_sent"), [
    ("px4", "multicopter", None, YawTarget(yaw_rad=1.25), 2503, 1.25, 0.0),
    ("px4", "multicopter", None, YawTarget(yaw_rate_rad_s=-0.4), 1479, 0.0, -0.4),
    ("px4", "multicopter", ACC, YawTarget(yaw_rad=-2.0), 2055, -2.0, 0.0),
    ("ardupilot", "multicopter", ACC, YawTarget(yaw_rate_rad_s=0.3), 1031, 0.0, 0.3),
    ("px4", "multicopter", None, None, 3527, 0.0, 0.0),
    ("px4", "rover", None, YawTarget(yaw_rad=1.25), 3527, 0.0, 0.0),
    ("ardupilot", "rover", ACC, YawTarget(yaw_rad=1.25), 3527, 0.0, 0.0),
])
def test_yaw_in_the_type_mask(dialect, vehicle, acc, yaw, mask, yaw_sent,  # type: ignore[no-untyped-def]
                              rate_sent) -> None:
    port = free_udp_port()
    link = connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}", origin_request_s=0.0))
    peer = PeerAutopilot(PeerConfig(port, dialect=dialect, vehicle=vehicle)).start()
    try:
        assert link.wait_autopilot(10.0)
        link.send_velocity(VEL, acc, yaw)
        assert peer.wait_for(lambda: peer.messages("SET_POSITION_TARGET_LOCAL_NED"))
        msg = peer.messages("SET_POSITION_TARGET_LOCAL_NED")[-1].msg
        assert msg.type_mask == mask
        assert math.isclose(msg.yaw, yaw_sent, abs_tol=1e-6)
        assert math.isclose(msg.yaw_rate, rate_sent, abs_tol=1e-6)
        assert [msg.vx, msg.vy, msg.vz] == pytest.approx(VEL.tolist())
    finally:
        link.close()
        peer.stop()
