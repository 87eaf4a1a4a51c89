"""The companion in-process against real parts: a real Zenoh session on loopback (the
test's), the mock PX4 autopilot over real MAVLink/UDP. Operator engagement over Zenoh,
bad tracks refused and counted without stopping the loop, the fleet state it publishes,
the status it reports, the heartbeat from the loop."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from conftest import free_port, free_udp_port
from waiting import Feed

from apf_mav.companion.config import config_from_dict
from apf_mav.companion.service import Companion
from apf_mav.io.codec import decode
from apf_mav.io.encode import encode_track
from apf_mav.io.zenoh_io import (
    TrackPublisher,
    key_command,
    key_fleet_state,
    key_goal,
    key_obstacle,
    key_status,
    loopback_settings,
    open_session,
)
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


@dataclass
class Rig:
    companion: Companion
    ap: MockAutopilot
    session: Any
    statuses: Feed[dict[str, Any]] = field(default_factory=Feed)
    fleet: Feed[bytes] = field(default_factory=Feed)

    def wait(self, pred: Callable[[dict[str, Any]], bool], timeout_s: float) -> dict[str, Any]:
        return self.statuses.wait_for(pred, timeout_s, "companion status")

    def wait_ticks(self, ticks: int, timeout_s: float) -> dict[str, Any]:
        """A status from ``ticks`` loop ticks after the latest one seen."""
        last = self.statuses.last()
        base = last["loop"]["ticks"] if last else 0
        return self.wait(lambda s: s["loop"]["ticks"] >= base + ticks, timeout_s)

    def command(self, payload: bytes) -> None:
        self.session.put(key_command("apf", "uav1"), payload)


@pytest.fixture
def rig() -> Iterator[Rig]:
    zport, uport = free_port(), free_udp_port()
    cfg = config_from_dict({
        "vehicle": {"name": "uav1"},
        "mavlink": {"url": f"udpin://127.0.0.1:{uport}"},
        "zenoh": {"connect": [f"tcp/127.0.0.1:{zport}"]},
        "engage": {"mode": "operator", "takeoff_altitude_m": 1.5},
        "commands": {"operators": [{"interfaces": ["lo"]}]},  # the test, over loopback
        "failsafe": {"brake_s": 0.3},
        "status": {"rate_hz": 10.0, "fleet_rate_hz": 10.0},
    }, env={})
    with open_session(loopback_settings(listen=str(zport))) as session, \
            MockAutopilot(AutopilotConfig(links=[f"udpout://127.0.0.1:{uport}"]),
                          initial_position_ned=(1.0, 2.0, 0.0)) as ap:
        goal = TrackPublisher(session, key_goal("apf", "uav1"))
        companion = Companion(cfg)
        r = Rig(companion, ap, session)
        # the callbacks only append (never block Zenoh's thread)
        status_sub = session.declare_subscriber(
            key_status("apf", "uav1"), lambda smp: r.statuses.put(
                json.loads(smp.payload.to_bytes())))
        fleet_sub = session.declare_subscriber(
            key_fleet_state("apf", "uav1"), lambda smp: r.fleet.put(smp.payload.to_bytes()))
        stop = threading.Event()

        def feed() -> None:  # the goal, 2 m north of the start, at 20 Hz
            while not stop.wait(0.05):
                goal.put(encode_track(id="g", role="goal", position=[3.0, 2.0, 0.0],
                                      velocity=[0.0, 0.0, 0.0], stamp=time.time()))

        feeder = threading.Thread(target=feed, daemon=True)
        with companion:
            runner = threading.Thread(target=companion.run, daemon=True)
            runner.start()
            feeder.start()
            try:
                yield r
            finally:
                companion.request_stop()
                runner.join(5.0)
                stop.set()
                feeder.join(2.0)
        assert not runner.is_alive()
        status_sub.undeclare()
        fleet_sub.undeclare()
        goal.close()


def test_operator_engage_and_disengage_over_zenoh(rig: Rig) -> None:
    ready = rig.wait(lambda s: s["state"] == "READY" and s["goal_age_s"] is not None, 20.0)
    # operator mode: no engagement without a command, for a second of the loop's ticks
    later = rig.wait_ticks(20, 20.0)
    assert later["state"] == "READY" and not rig.ap.truth().armed
    assert ready["mode"] is not None
    rig.command(b'{"command": "engage"}')
    engaged = rig.wait(lambda s: s["state"] == "ENGAGED", 30.0)
    assert engaged["armed"] and engaged["mode"] == "OFFBOARD"
    near = rig.wait(lambda s: s["state"] == "ENGAGED" and s["distance_to_goal_m"] < 0.5, 20.0)
    assert near["planner_mode"] == "field"
    truth = rig.ap.truth()
    assert np.hypot(truth.pos_ned_m[0] - 3.0, truth.pos_ned_m[1] - 2.0) < 0.7
    assert -truth.pos_ned_m[2] == pytest.approx(1.5, abs=0.4)  # 2-D plan at the altitude
    rig.command(b"disengage")
    brake = rig.wait(lambda s: s["state"] == "BRAKE", 5.0)
    assert brake["failsafe_reason"] == "operator"
    rig.wait(lambda s: s["state"] == "HOLD", 5.0)
    assert rig.ap.truth().mode == "LOITER"


def test_bad_tracks_are_counted_and_the_loop_goes_on(rig: Rig) -> None:
    rig.wait(lambda s: s["state"] == "READY", 20.0)
    bad = [b"{not json", b'{"schema": "apf-mav/track/1"}',
           json.dumps({"schema": "apf-mav/track/1", "id": "x", "role": "obstacle",
                       "position": [float("nan"), 0, 0]}).encode()]
    for payload in bad:
        rig.session.put(key_goal("apf", "uav1"), payload)
    # a goal on an obstacle key is not this vehicle's goal
    rig.session.put(key_obstacle("apf", "decoy"),
                    encode_track(id="d", role="goal", position=[50.0, 0.0, 0.0]))
    s = rig.wait(lambda s: s["rejected"]["codec"] >= 3 and s["rejected"]["role"] >= 1, 5.0)
    assert s["rejected"]["codec"] == 3 and s["rejected"]["role"] == 1
    rig.command(b'{"command": "fly-away"}')
    s = rig.wait(lambda s: s["rejected"].get("command") == 1, 5.0)
    assert s["state"] == "READY" and s["tracks"]["goal"] == 1
    ticks = s["loop"]["ticks"]
    later = rig.wait(lambda s: s["loop"]["ticks"] > ticks + 10, 5.0)
    assert later["loop"]["measured_rate_hz"] == pytest.approx(20.0, rel=0.2)


def test_fleet_state_and_heartbeat(rig: Rig) -> None:
    s = rig.wait(lambda s: s["state"] == "READY" and (s["link"] or {}).get(
        "heartbeats_sent", 0) >= 2, 20.0)
    assert s["link"]["received"] > 0
    rig.fleet.wait_for(lambda p: True, 10.0, "fleet state")
    payload = rig.fleet.last()
    assert payload is not None
    (d,) = decode(payload, time.time())
    m = d.measurement
    assert m is not None, d.reason
    assert m.track_id == "uav1" and m.role == "obstacle"
    assert m.shape == ("sphere", pytest.approx(0.7))
    truth = rig.ap.truth()
    assert np.allclose(m.pos_ned_m[:2], truth.pos_ned_m[:2], atol=0.05)
    assert abs(time.time() - m.stamp_s) < 1.0
