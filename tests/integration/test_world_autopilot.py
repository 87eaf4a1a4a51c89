"""The world with the real mock autopilot in the same process (as ``apf-mav sitl`` runs
them): the vehicle starts at the scenario's robot position (shared local NED origin), the
world's clock starts when a pymavlink client has it armed in OFFBOARD (``start_on =
"armed"``), and the monitor's trajectory and summary follow the vehicle's true flight.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import pytest
from autopilot_client import ApClient
from conftest import free_udp_port

from apf_mav.io.mavlink import protocol as modes
from apf_mav.io.zenoh_io import loopback_settings, open_session
from apf_mav.scenario import Scenario
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig
from sitl.config import WorldConfig
from sitl.world import World, initial_position_ned, plan_vehicles

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

ACCEPTED = 0
WAIT_S = 30.0


def test_world_starts_when_armed_in_offboard_and_monitors_the_flight(tmp_path: Path) -> None:
    sc = Scenario.from_dict({
        "name": "world_ap", "ndim": 2, "duration_s": 2.0, "dt_s": 0.1,
        "capture_radius_m": 0.5, "capture_speed_m_s": 0.5,
        "robot": {"position": [3.0, 4.0], "radius_m": 0.5},
        "goal": {"motion": "constant_acceleration", "position": [10.0, 4.0]}})
    plan = plan_vehicles(sc, ["uav1"])[0]
    assert initial_position_ned(plan) == (3.0, 4.0, 0.0)
    port = free_udp_port()
    ap_cfg = AutopilotConfig.model_validate({
        "links": [f"udpout://127.0.0.1:{port}"]})
    vel = (1.0, 0.0, -0.5)   # north 1 m/s while climbing (PX4 climbs from offboard)
    with MockAutopilot(ap_cfg, initial_position_ned=initial_position_ned(plan)) as ap, \
            open_session(loopback_settings()) as session:
        cfg = WorldConfig(zenoh=loopback_settings(), start_on="armed", out_dir=str(tmp_path))
        with World(sc, session, ap.truth, cfg) as world:
            client = ApClient(port)
            try:
                assert client.arm() == ACCEPTED
                assert not world.started.is_set()      # armed is not enough: not OFFBOARD
                with client.stream(vel):
                    end = time.monotonic() + WAIT_S
                    while client.set_mode_px4(modes.Px4Main.OFFBOARD) != ACCEPTED:
                        assert time.monotonic() < end   # retried until the stream is long
                        time.sleep(0.1)                  # enough (PX4's rule)
                    assert world.started.wait(WAIT_S)
                    assert world.done.wait(WAIT_S)
                    final = ap.truth()
            finally:
                client.close()
    summary = json.loads((tmp_path / "summary.json").read_text())
    with (tmp_path / "trajectory.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    first, last = rows[0], rows[-1]
    # Shared origin: the world sees the vehicle where the scenario starts it.
    assert float(first["robot_x"]) == pytest.approx(3.0, abs=0.3)
    assert float(first["robot_y"]) == pytest.approx(4.0, abs=1e-6)
    assert float(last["robot_x"]) > float(first["robot_x"]) + 1.0   # flew ~2 s north
    assert float(last["robot_z"]) < float(first["robot_z"])          # and climbed
    assert abs(float(last["robot_x"]) - final.pos_ned_m[0]) < 0.2
    # Horizontal (2-D) measures: error to the goal at (10, 4), speed, path length.
    assert summary["final_position_error_m"] == pytest.approx(
        math.hypot(10.0 - float(last["robot_x"]), 4.0 - float(last["robot_y"])), abs=1e-9)
    assert summary["max_speed_m_s"] == pytest.approx(1.0, abs=0.1)
    assert summary["path_length_m"] == pytest.approx(
        float(last["robot_x"]) - float(first["robot_x"]), rel=0.02)
    assert summary["collisions"] == 0 and summary["captured"] is False
