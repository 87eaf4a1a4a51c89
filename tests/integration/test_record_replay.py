"""Record online, replay offline, compare: the daemon's tick is the same function of its
inputs wherever it runs.

Online: the companion in-process with its real parts (its own Zenoh session and MAVLink
link over UDP) flies the mock PX4 multicopter through the paper's Fig. 12 world, published
by the SITL world simulator over real Zenoh, in real time, with a recorder at the tick's
seams. Offline: the recorded inputs (drained samples, telemetry snapshots, clock
readings) through a fresh tick with the same config, as fast as the CPU allows. Every
setpoint, command and state agrees bit for bit.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
from conftest import free_port, free_udp_port

from apf_mav.companion.config import config_from_dict
from apf_mav.companion.engagement import State
from apf_mav.companion.record import MemoryRecorder, replay, setpoint_differences
from apf_mav.companion.service import Companion
from apf_mav.demo.configs import DemoOptions, companion_config
from apf_mav.io.zenoh_io import loopback_settings, open_session
from apf_mav.scenario import load_scenario
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig
from sitl.config import WorldConfig
from sitl.world import World, initial_position_ned, plan_vehicles

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

FLIGHT_S = 4.0  # scenario seconds flown engaged


def test_online_setpoints_replay_offline_bit_for_bit(tmp_path: Path) -> None:
    sc = load_scenario("yin2009_fig12")
    zport, uport = free_port(), free_udp_port()
    opts = DemoOptions("yin2009_fig12", tmp_path, "pymavlink", "px4", "multicopter", 0.0,
                       0.0, FLIGHT_S, 2.5, 0)
    zenoh = {"mode": "peer", "listen": [f"tcp/127.0.0.1:{free_port()}"],
             "connect": [f"tcp/127.0.0.1:{zport}"], "multicast_scouting": False}
    raw = companion_config(opts, sc, "uav1", 0, zenoh, uport)
    cfg = config_from_dict(raw, env={})
    recorder = MemoryRecorder()
    plan = plan_vehicles(sc, ["uav1"])[0]
    ap_cfg = AutopilotConfig(links=[f"udpout://127.0.0.1:{uport}"])
    with open_session(loopback_settings(listen=str(zport))) as session, \
            MockAutopilot(ap_cfg, initial_position_ned=initial_position_ned(plan)) as ap:
        world_cfg = WorldConfig(zenoh=loopback_settings(), start_on="armed",
                                duration_s=FLIGHT_S, status_rate_hz=0.0)
        with World(sc, session, ap.truth, world_cfg) as world:
            companion = Companion(cfg, recorder=recorder)
            with companion:
                runner = threading.Thread(target=companion.run, daemon=True)
                t0 = time.monotonic()
                runner.start()
                try:
                    assert world.done.wait(90.0), "the world never finished its run"
                finally:
                    companion.request_stop()
                    runner.join(10.0)
                online_s = time.monotonic() - t0
            assert not runner.is_alive()
    records = recorder.records
    assert companion.state == State.STOPPED
    flown = [r for r in records if r.outputs.decision.state == State.ENGAGED]
    # the world's clock starts at OFFBOARD + armed, during the climb: most of it engaged
    assert len(flown) >= FLIGHT_S / 2 * cfg.loop.rate_hz
    assert any(r.inputs.drained.tracks for r in flown)  # the world's samples were in it

    t = time.perf_counter()
    offline = list(replay(cfg, [r.inputs for r in records]))
    offline_s = time.perf_counter() - t
    assert setpoint_differences([r.outputs for r in records], offline) == []
    sent = sum(1 for r in records if r.outputs.setpoint is not None)
    print(f"{len(records)} ticks ({sent} setpoints) online in {online_s:.1f} s, replayed "
          f"offline in {offline_s:.2f} s ({online_s / offline_s:.0f}x real time): identical")
