"""The flight log of the real daemon: the companion in-process with its own Zenoh session
and MAVLink link over UDP flies the mock PX4 multicopter through the paper's Fig. 12
world (the SITL world simulator over real Zenoh), in real time, with the flight log on
as the daemon runs it. The file reads back through the ``mcap`` package's reader,
``apf-mav log replay`` reproduces every setpoint bit for bit, ``log info`` summarises it
and ``log plot`` draws it over the range the log holds."""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import free_port, free_udp_port
from flightlog_checks import png_size, read_back

from apf_mav.cli import main
from apf_mav.companion.config import config_from_dict
from apf_mav.companion.engagement import State
from apf_mav.companion.record import MemoryRecorder, Tee
from apf_mav.companion.service import Companion
from apf_mav.demo.configs import DemoOptions, companion_config
from apf_mav.io.zenoh_io import loopback_settings, open_session
from apf_mav.log import files
from apf_mav.log.writer import FlightLog
from apf_mav.scenario import load_scenario
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig
from sitl.config import WorldConfig
from sitl.world import World, initial_position_ned, plan_vehicles

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

FLIGHT_S = 6.0  # scenario seconds flown


@pytest.fixture(autouse=True)
def _root_logging() -> Iterator[None]:
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)


def test_the_daemons_flight_log_replays_and_plots(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    sc = load_scenario("yin2009_fig12")
    zport, uport = free_port(), free_udp_port()
    opts = DemoOptions("yin2009_fig12", tmp_path, "pymavlink", "px4", "multicopter", 0.0,
                       0.0, FLIGHT_S, 2.5, 0)
    zenoh = {"mode": "peer", "listen": [f"tcp/127.0.0.1:{free_port()}"],
             "connect": [f"tcp/127.0.0.1:{zport}"], "multicast_scouting": False}
    raw = companion_config(opts, sc, "uav1", 0, zenoh, uport)
    raw["log"] = {"dir": str(tmp_path / "flightlog")}
    cfg = config_from_dict(raw, env={})
    memory = MemoryRecorder()
    flog = FlightLog(cfg)  # as `apf-mav run` does, with the default queue and bounds
    plan = plan_vehicles(sc, ["uav1"])[0]
    ap_cfg = AutopilotConfig(links=[f"udpout://127.0.0.1:{uport}"])
    with open_session(loopback_settings(listen=str(zport))) as session, \
            MockAutopilot(ap_cfg, initial_position_ned=initial_position_ned(plan)) as ap:
        world_cfg = WorldConfig(zenoh=loopback_settings(), start_on="armed",
                                duration_s=FLIGHT_S, status_rate_hz=0.0)
        with World(sc, session, ap.truth, world_cfg) as world:
            companion = Companion(cfg, recorder=Tee(memory, flog))
            with companion:
                runner = threading.Thread(target=companion.run, daemon=True)
                runner.start()
                try:
                    assert world.done.wait(120.0), "the world never finished its run"
                finally:
                    companion.request_stop()
                    runner.join(10.0)
            assert not runner.is_alive()
    stats = flog.close()
    assert companion.state == State.STOPPED
    records = memory.records
    assert stats.disabled is None and stats.dropped == 0 and stats.written == len(records)
    path = files.log_files(tmp_path / "flightlog")[0]

    # read back by the mcap package's indexed reader: every tick, every setpoint sent
    msgs = read_back(path)
    assert [m["index"] for _, m in msgs["/apf/tick"]] == list(range(len(records)))
    assert len(msgs["/apf/setpoint"]) == sum(r.outputs.setpoint is not None for r in records)
    engaged = [r for r in records if r.outputs.decision.state == State.ENGAGED]
    assert len(engaged) >= FLIGHT_S / 2 * cfg.loop.rate_hz
    assert len(msgs["/apf/field"]) >= len(engaged)
    assert {o["id"] for _, m in msgs["/apf/estimates"] for o in m["obstacles"]} == {
        o.id for o in sc.obstacles}

    # replay: the planner included, every setpoint bit for bit
    assert main(["log", "replay", str(path)]) == 0
    assert "identical" in capsys.readouterr().out

    # info: what the companion went through
    assert main(["log", "info", "--json", str(path)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["ticks"] == len(records) and info["dropped_ticks"] == [] and info["complete"]
    assert "ENGAGED" in [s["state"] for s in info["states"]]
    field_min = min(m["min_clearance_m"] for _, m in msgs["/apf/field"]
                    if m["min_clearance_m"] is not None)
    assert info["min_clearance"]["m"] == pytest.approx(field_min, abs=1e-3)

    # plot: a PNG over the flight the log holds
    png = tmp_path / "flight.png"
    assert main(["log", "plot", str(path), "--out", str(png)]) == 0
    width, height = png_size(png)
    assert width >= 900 and height >= 1200 and png.stat().st_size > 50_000
    line = capsys.readouterr().out
    drawn = [float(x) for x in line.split(": north ")[1].replace(" m, east ", "..")
             .split(" m, t ")[0].split("..")]
    assert drawn == pytest.approx(_expected_limits(msgs), abs=0.006)  # printed to 0.01


def _expected_limits(msgs: dict[str, list[tuple[int, dict]]]) -> list[float]:  # type: ignore[type-arg]
    """The plotter's x-y limits, derived from the log itself: the flight's ticks (first
    ENGAGED to the last one flown), the robot's telemetry, the goal and every obstacle
    estimate; the paper's 0..50 x 0..30 when everything fits, else the range padded by 8 %
    of the larger span."""
    states = [m["state"] for _, m in msgs["/apf/decision"]]
    first = states.index("ENGAGED")
    last = max(i for i, s in enumerate(states) if s in ("ENGAGED", "BRAKE", "HANDOVER"))
    flight = set(range(first, last + 1))
    xs, ys = [], []
    for _, m in msgs["/apf/telemetry"]:
        if m["tick"] in flight:
            xs.append(m["pos_ned_m"]["x"])
            ys.append(m["pos_ned_m"]["y"])
    for _, m in msgs["/apf/estimates"]:
        if m["tick"] in flight:
            points = ([m["goal"]["pos_m"]] if m["goal"] else []) + [
                o["pos_m"] for o in m["obstacles"]]
            xs += [p[0] for p in points]
            ys += [p[1] for p in points]
    x, y = np.array(xs), np.array(ys)
    if x.min() >= 0 and x.max() <= 50 and y.min() >= 0 and y.max() <= 30:
        return [0.0, 50.0, 0.0, 30.0]
    pad = 0.08 * max(float(np.ptp(x)), float(np.ptp(y)), 1.0)
    return [x.min() - pad, x.max() + pad, y.min() - pad, y.max() + pad]
