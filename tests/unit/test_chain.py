"""The daemon's real tick offline (:mod:`apf_mav.sim.chain`): the companion's own loop,
config and tick against the SITL world's sensor model and the mock autopilot's flight
rules on a manual clock.

The paper's Fig. 12 (two moving obstacles) with the demo's companion config is captured
without a collision on every vehicle the demo flies, with and without acceleration
feed-forward; the same seed gives the same setpoints bit for bit, and the run is faster
than real time (the speed-up is printed, not asserted: speed is measured in the bench)."""

from __future__ import annotations

from pathlib import Path

import pytest
from offline import make_chain, vehicle

from apf_mav.companion.config import config_from_dict
from apf_mav.companion.engagement import State
from apf_mav.companion.record import setpoint_differences
from apf_mav.demo.configs import VEHICLE_PARAMS, DemoOptions, companion_config
from apf_mav.scenario import load_scenario
from apf_mav.sim.chain import Chain
from sitl.monitor import Monitor, TruthSample
from sitl.sensor import SensorSettings
from sitl.world import plan_vehicles

pytestmark = pytest.mark.unit

DURATION_S = 10.0
SENSOR = SensorSettings(rate_hz=20.0, position_std_m=0.05, velocity_std_m_s=0.05)


def fig12_chain(dialect: str, vehicle_type: str, backend: str = "pymavlink",
                seed: int = 0) -> tuple[Chain, Monitor]:
    sc = load_scenario("yin2009_fig12")
    opts = DemoOptions("yin2009_fig12", Path("unused"), backend, dialect, vehicle_type, 0.0,
                       0.0, DURATION_S, 2.5, seed)
    unused_zenoh = {"mode": "peer", "listen": [], "connect": [], "multicast_scouting": False}
    cfg = config_from_dict(companion_config(opts, sc, "uav1", 0, unused_zenoh, 1), env={})
    chain = make_chain(cfg, sc, seed=seed, sensor=SENSOR, duration_s=DURATION_S,
                       params=VEHICLE_PARAMS.get((dialect, vehicle_type), {}))
    monitor = Monitor(sc, plan_vehicles(sc, ["uav1"]), record_rows=False)

    def watch(c: Chain) -> None:
        t = c.world.scenario_time_s()
        if t is not None and t <= DURATION_S:
            tr = vehicle(c).truth()
            monitor.step(t, {"uav1": TruthSample(tr.pos_ned_m, tr.vel_ned_m_s,
                                                 tr.acc_ned_m_s2)})

    chain.every_tick(watch)
    return chain, monitor


# the demo's matrix (MAVSDK sends no acceleration feed-forward: moving interval 0.6 s),
# and the ArduPilot copter (a GUIDED target ends its takeoff, as on the real one)
MATRIX = [("px4", "multicopter", "pymavlink"), ("px4", "multicopter", "mavsdk"),
          ("ardupilot", "rover", "pymavlink"), ("px4", "rover", "pymavlink"),
          ("ardupilot", "multicopter", "pymavlink")]


@pytest.mark.parametrize(("dialect", "vehicle_type", "backend"), MATRIX,
                         ids=["-".join(m) for m in MATRIX])
def test_fig12_captured_without_collision(dialect: str, vehicle_type: str,
                                          backend: str) -> None:
    chain, monitor = fig12_chain(dialect, vehicle_type, backend)
    if backend == "mavsdk":  # the config the demo writes for it
        assert chain.cfg.loop.planner_dt_s == pytest.approx(0.6)
    result = chain.run()
    summary = monitor.summary("yin2009", DURATION_S)
    print(f"{dialect} {vehicle_type} ({backend} config): captured {summary['captured']} at "
          f"{summary['time_to_capture_s']} s, min clearance {summary['min_clearance_m']} m, "
          f"{result.sim_s:.1f} s simulated in {result.wall_s:.2f} s wall, "
          f"{result.cpu_s:.2f} s CPU ({result.speedup:.0f}x real time, "
          f"{result.cpu_speedup:.0f}x per CPU second)")
    assert result.exit_code == 0
    assert summary["collisions"] == 0 and summary["min_clearance_m"] > 0.0
    assert summary["captured"] is True
    engaged = [r for r in result.records if r.outputs.decision.state == State.ENGAGED]
    assert engaged and all(r.outputs.setpoint is not None for r in engaged)
    # it let go as on SIGTERM: braked, the hold mode on the vehicle, stopped
    assert result.records[-1].outputs.decision.state == State.STOPPED
    assert vehicle(chain).logic.mode == chain.companion.tick.machine.params.hold_mode


def test_same_seed_same_setpoints_bit_for_bit() -> None:
    a, _ = fig12_chain("px4", "multicopter", seed=3)
    b, _ = fig12_chain("px4", "multicopter", seed=3)
    ra, rb = a.run(), b.run()
    assert setpoint_differences([r.outputs for r in ra.records],
                                [r.outputs for r in rb.records]) == []
    c, _ = fig12_chain("px4", "multicopter", seed=4)
    rc = c.run()  # another seed: other sensor noise, other setpoints
    assert setpoint_differences([r.outputs for r in ra.records],
                                [r.outputs for r in rc.records]) != []
