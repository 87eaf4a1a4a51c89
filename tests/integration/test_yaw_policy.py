"""Each ``[yaw]`` policy seen in the mock autopilot's ATTITUDE telemetry over real UDP.

The companion runs in-process (its real tick, pymavlink link and loop) against the mock
PX4 multicopter; a ground-station client on the mock's second link reads ATTITUDE.yaw
(radians from north, clockwise). The vehicle starts heading 60 deg and flies to a goal
6 m east (bearing 90 deg). ``hold`` keeps 60 deg; ``face_goal`` turns to the goal's
bearing; ``face_velocity`` to the direction the vehicle moves; ``fixed`` to 200 deg,
never faster than ``max_rate_deg_s`` (40 deg/s here, below the mock's own limit, so the
companion's rate limit is the one that shows)."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
from autopilot_client import ApClient
from conftest import free_udp_port

from apf_mav.companion.config import config_from_dict
from apf_mav.companion.service import Companion, Parts
from apf_mav.companion.sources import Drained
from apf_mav.io.encode import encode_track
from apf_mav.io.mavlink import connect_link
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

START_YAW = math.radians(60.0)
GOAL = (0.0, 6.0, 0.0)
RATE_DEG_S = 40.0


class GoalSource:
    """A goal 6 m east, fresh at every drain (the track source seam; no Zenoh needed)."""

    def drain(self) -> Drained:
        now = time.time()
        return Drained(((("apf/uav1/goal"), encode_track("g", "goal", GOAL,
                                                           velocity=[0.0, 0.0, 0.0],
                                                           stamp=now), now),))

    def close(self) -> None:
        pass


class Sink:
    def put(self, payload: bytes) -> None:
        del payload


def wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


@pytest.fixture
def flight(request: pytest.FixtureRequest) -> Iterator[tuple[ApClient, MockAutopilot]]:
    yaw = request.param
    port, gcs = free_udp_port(), free_udp_port()
    cfg = config_from_dict({
        "vehicle": {"name": "uav1"},
        "mavlink": {"url": f"udpin://127.0.0.1:{port}"},
        "engage": {"mode": "auto", "takeoff_altitude_m": 1.5},
        "planner": {"vehicle": {"max_speed_m_s": 1.0}},
        "yaw": {"max_rate_deg_s": RATE_DEG_S, **yaw},
    }, env={})
    ap = MockAutopilot(AutopilotConfig(links=[f"udpout://127.0.0.1:{port}",
                                              f"udpout://127.0.0.1:{gcs}"]),
                       initial_yaw_rad=START_YAW)
    ap.start()
    link = connect_link(cfg.mavlink)
    companion = Companion(cfg, parts=Parts(GoalSource(), link, Sink()))
    client: ApClient | None = None
    runner: threading.Thread | None = None
    try:
        client = ApClient(gcs)
        with companion:
            runner = threading.Thread(target=companion.run, daemon=True)
            runner.start()
            yield client, ap
            companion.request_stop()
            runner.join(5.0)
    finally:
        if client is not None:
            client.close()
        link.close()
        ap.stop()
    assert runner is not None and not runner.is_alive()


def attitude_while_flying(client: ApClient, ap: MockAutopilot, seconds: float,
                          ) -> list[tuple[float, float, Any]]:
    """(autopilot time s, yaw deg, truth) from ATTITUDE, from the first OFFBOARD sample on
    (timed by the message's time_boot_ms: the reader may take queued samples in a burst)."""
    client.wait("HEARTBEAT", lambda m: m.custom_mode == 393216, timeout=40.0)  # OFFBOARD
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = client.wait("ATTITUDE", timeout=2.0)
        out.append((msg.time_boot_ms / 1000.0, math.degrees(msg.yaw), ap.truth()))
    return out


@pytest.mark.parametrize("flight", [{"mode": "hold"}], indirect=True)
def test_hold_keeps_the_heading_it_found(flight) -> None:  # type: ignore[no-untyped-def]
    client, ap = flight
    samples = attitude_while_flying(client, ap, 6.0)
    moved = max(math.hypot(t.pos_ned_m[0], t.pos_ned_m[1]) for _, _, t in samples)
    assert moved > 2.0  # it flew toward the goal meanwhile
    assert all(abs(wrap_deg(y - 60.0)) < 1.0 for _, y, _ in samples)


@pytest.mark.parametrize("flight", [{"mode": "face_goal"}], indirect=True)
def test_face_goal_turns_to_the_goals_bearing(flight) -> None:  # type: ignore[no-untyped-def]
    client, ap = flight
    samples = attitude_while_flying(client, ap, 5.0)
    _, y, truth = samples[-1]
    bearing = math.degrees(math.atan2(GOAL[1] - truth.pos_ned_m[1],
                                      GOAL[0] - truth.pos_ned_m[0]))
    assert abs(wrap_deg(y - bearing)) < 3.0


@pytest.mark.parametrize("flight", [{"mode": "face_velocity"}], indirect=True)
def test_face_velocity_turns_along_the_motion(flight) -> None:  # type: ignore[no-untyped-def]
    client, ap = flight
    samples = attitude_while_flying(client, ap, 5.0)
    moving = [(y, tr) for _, y, tr in samples[len(samples) // 2:]
              if math.hypot(tr.vel_ned_m_s[0], tr.vel_ned_m_s[1]) > 0.5]
    assert moving, "the vehicle never moved at 0.5 m/s"
    for y, tr in moving:
        course = math.degrees(math.atan2(tr.vel_ned_m_s[1], tr.vel_ned_m_s[0]))
        assert abs(wrap_deg(y - course)) < 10.0


@pytest.mark.parametrize("flight", [{"mode": "fixed", "fixed_deg": 200.0}], indirect=True)
def test_fixed_heading_reached_at_the_rate_limit(flight) -> None:  # type: ignore[no-untyped-def]
    client, ap = flight
    samples = attitude_while_flying(client, ap, 6.0)
    assert abs(wrap_deg(samples[-1][1] - 200.0)) < 1.0
    # 140 deg from 60 to 200 the short way (clockwise) at 40 deg/s: 3.5 s. Over any 0.5 s
    # of the turn the vehicle turned at most the limit (20 % for the telemetry's timing:
    # ATTITUDE at 30 Hz, stamped in whole ms) and, while turning, not much less
    turn = [(t, y) for t, y, _ in samples if abs(wrap_deg(y - 200.0)) > 5.0]
    rates = []
    for i, (t1, y1) in enumerate(turn):
        later = [(t2, y2) for t2, y2 in turn[i:] if t2 - t1 >= 0.5]
        if later:
            t2, y2 = later[0]
            rates.append(abs(wrap_deg(y2 - y1)) / (t2 - t1))
    assert rates, "the turn was over before OFFBOARD was seen"
    assert max(rates) < RATE_DEG_S * 1.2
    assert min(rates) > RATE_DEG_S * 0.6
