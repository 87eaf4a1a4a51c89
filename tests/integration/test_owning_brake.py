"""A failure while the companion streams its own take-off setpoints must still brake.

During a PX4 offboard take-off (STREAMING -> MODE_SWITCH -> ARMING -> TAKEOFF) the companion
owns the vehicle: it is the one sending setpoints. A broken position sample (NaN down
position) then makes the setpoint unusable; whatever the tick does about it, the vehicle
must get a zero-velocity setpoint and a hold-mode request.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import pytest
from conftest import free_port
from flight_link import FlightLink, corrupted

from apf_mav.companion import service
from apf_mav.companion.config import config_from_dict
from apf_mav.companion.service import Companion
from apf_mav.io.codec import encode_track
from apf_mav.io.zenoh_io import TrackPublisher, key_goal, loopback_settings, open_session

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


class BrokenInTakeoff(FlightLink):
    """Position samples turn NaN once the vehicle climbs on the companion's setpoints."""

    def telemetry(self) -> Any:
        tel = super().telemetry()
        if tel is not None and tel.armed and -tel.pos_ned_m[2] > 0.5:
            self.broken_at = getattr(self, "broken_at", None) or time.monotonic()
            return corrupted(tel)
        return tel


@pytest.mark.xfail(strict=True, reason="bug: service._OWNING omits the streaming engage "
                   "steps, so the emergency release sends no brake")
def test_broken_position_in_streaming_takeoff_brakes(monkeypatch: pytest.MonkeyPatch) -> None:
    zport = free_port()
    cfg = config_from_dict({
        "vehicle": {"name": "uav1"},
        "zenoh": {"connect": [f"tcp/127.0.0.1:{zport}"], "listen": []},
        "engage": {"mode": "auto", "takeoff_altitude_m": 20.0, "stream_before_mode_s": 0.3},
        "status": {"fleet_publish": False},
    }, env={})
    link = BrokenInTakeoff(time.monotonic)
    monkeypatch.setattr(service, "connect_link", lambda settings: link)
    stop = threading.Event()
    with open_session(loopback_settings(listen=str(zport))) as session:
        goal = TrackPublisher(session, key_goal("apf", "uav1"))

        def feed() -> None:
            while not stop.wait(0.05):
                goal.put(encode_track(id="g", role="goal", position=[5.0, 0.0, 0.0],
                                      stamp=time.time()))
                if any(k == "set_mode" and a == "LOITER" for _, k, a in link.commands):
                    companion.request_stop()

        companion = Companion(cfg)
        feeder = threading.Thread(target=feed, daemon=True)
        feeder.start()
        try:
            with companion:
                companion.run()
        except ValueError:
            pass  # the old tick lets the non-finite setpoint escape
        finally:
            stop.set()
            feeder.join(2.0)
            goal.close()
    broken = getattr(link, "broken_at", None)
    assert broken is not None, "the take-off never climbed"
    after = [v for t, v, _ in link.sent if t >= broken]
    assert after and np.all(after[-1] == 0.0), "no zero-velocity setpoint after the failure"
    assert any(k == "set_mode" and a == "LOITER" for _, k, a in link.commands)

