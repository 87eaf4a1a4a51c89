"""The daemon's offline chain (:mod:`apf_mav.sim.chain`) flying through
``sitl.simlink.SimulatedVehicleLink`` on the chain's own manual clock: the paper's Fig. 12
with the demo's companion config, on the PX4 and the ArduPilot multicopter. The link
answers commands over its simulated wire (ACKs on a later tick), hears the autopilot
through the mock's telemetry schedule and goes through the same failsafes, so this is
the online flight's timing, offline. Captured with 0 collisions, with the world's tracks in
local NED and as WGS84 global tracks (message v2) placed with the simulated autopilot's
GPS_GLOBAL_ORIGIN; the speed-up is printed (speed is measured in the bench, not asserted
here)."""

from __future__ import annotations

from pathlib import Path

import pytest

from apf_mav.companion.clock import ManualClock
from apf_mav.companion.config import config_from_dict
from apf_mav.companion.engagement import State
from apf_mav.demo.configs import VEHICLE_PARAMS, DemoOptions, companion_config
from apf_mav.scenario import load_scenario
from apf_mav.sim.chain import Chain
from sitl.autopilot_config import AutopilotConfig
from sitl.monitor import Monitor, TruthSample
from sitl.sensor import SensorSettings
from sitl.simlink import SimulatedVehicleLink
from sitl.world import initial_position_ned, plan_vehicles

pytestmark = pytest.mark.unit

DURATION_S = 10.0


@pytest.mark.parametrize(("dialect", "frame"), [("px4", "local_ned"), ("ardupilot", "local_ned"),
                                               ("px4", "global"), ("ardupilot", "global")])
def test_fig12_offline_through_the_simulated_link(dialect: str, frame: str) -> None:
    sc = load_scenario("yin2009_fig12")
    opts = DemoOptions("yin2009_fig12", Path("unused"), "pymavlink", dialect, "multicopter",
                       0.0, 0.0, DURATION_S, 2.5, 0)
    zenoh = {"mode": "peer", "listen": [], "connect": [], "multicast_scouting": False}
    cfg = config_from_dict(companion_config(opts, sc, "uav1", 0, zenoh, 1), env={})
    plan = plan_vehicles(sc, ["uav1"])[0]
    apc = AutopilotConfig(dialect=dialect,  # type: ignore[arg-type]
                          params=VEHICLE_PARAMS.get((dialect, "multicopter"), {}))
    links: list[SimulatedVehicleLink] = []

    def make_link(clock: ManualClock) -> SimulatedVehicleLink:
        links.append(SimulatedVehicleLink(apc, initial_position_ned=initial_position_ned(plan),
                                          clock=clock))
        return links[-1]

    chain = Chain(cfg, sc, make_link, sensor=SensorSettings(rate_hz=20.0),
                  duration_s=DURATION_S, global_home=apc.home if frame == "global" else None)
    monitor = Monitor(sc, [plan], record_rows=False)

    def watch(c: Chain) -> None:
        t = c.world.scenario_time_s()
        if t is not None and t <= DURATION_S:
            tr = links[0].truth()
            monitor.step(t, {"uav1": TruthSample(tr.pos_ned_m, tr.vel_ned_m_s,
                                                 tr.acc_ned_m_s2)})

    chain.every_tick(watch)
    result = chain.run()
    summary = monitor.summary("yin2009", DURATION_S)
    print(f"{dialect}: captured at {summary['time_to_capture_s']} s, min clearance "
          f"{summary['min_clearance_m']:.2f} m, {result.sim_s:.1f} s simulated, "
          f"{result.speedup:.0f}x real time ({result.cpu_speedup:.0f}x per CPU second)")
    assert result.exit_code == 0
    assert summary["collisions"] == 0 and summary["captured"] is True
    intake = chain.companion.tick.intake
    assert intake.rejected["codec"] == 0 and intake.rejected["role"] == 0
    if frame == "global":  # placed with the origin the link heard (the mock's home)
        assert intake.geo is not None and intake.geo.origin.lat_deg == apc.home.lat_deg
    assert result.records[-1].outputs.decision.state == State.STOPPED
    assert links[0].truth().mode == chain.companion.tick.machine.params.hold_mode
