"""Smoke test of ``apf-mav bench``: a tiny quick run writes a complete, well-formed bench.json.

No timing is asserted: only that every documented key is there, with the right type,
finite numbers (or null where the layout allows it), and that the table renders.
"""

from __future__ import annotations

import copy
import json
import math
import sys
from pathlib import Path
from typing import Any

import pytest

from apf_mav.bench import generator
from apf_mav.bench.families import FAMILY_NAMES
from apf_mav.bench.modes import ChainRunner
from apf_mav.bench.report import (
    MACHINE_KEYS,
    QUALITY_KEYS,
    TICK_SIZES,
    BenchFormatError,
    check_bench,
)
from apf_mav.cli import main
from apf_mav.outcome import Trajectory, summarize
from apf_mav.scenario import Scenario

# the module's fixture is built once: its tests on one xdist worker
pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("test_bench_smoke")]

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def bench_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bench")
    rc = main(["-q", "bench", "--out", str(out), "--quick", "--scenarios", "3",
               "--workers", "1", "--no-latency", "--modes", "exact,chain"])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def bench(bench_dir: Path) -> dict[str, Any]:
    return json.loads((bench_dir / "bench.json").read_text(encoding="utf-8"))


def _finite_or_none(value: Any) -> bool:
    return value is None or (isinstance(value, int | float) and not isinstance(value, bool)
                             and math.isfinite(value))


def test_every_planner_has_every_quality_key(bench: dict[str, Any]) -> None:
    for planner in ("yin2009", "ge_cui2002", "khatib1986"):
        entry = bench["modes"]["exact"]["quality"][planner]
        assert set(QUALITY_KEYS) <= set(entry)
        assert entry["n_runs"] == 3
        nullable = {"time_to_capture_s_median", "assumed_collision_rate",
                    "assumed_success_rate", "violated_collision_rate"}
        for key in QUALITY_KEYS:
            assert _finite_or_none(entry[key]) and (key in nullable or entry[key] is not None), key
        assert 0.0 <= entry["success_rate"] <= 1.0
        assert 0.0 <= entry["collision_rate"] <= 1.0
        # the split by the filter's assumptions adds up
        assert entry["assumed_runs"] <= entry["n_runs"]
        assert entry["assumed_collision_runs"] <= entry["collision_runs"]
        assert entry["collision_runs"] == round(entry["collision_rate"] * entry["n_runs"])


def test_both_modes_are_reported(bench: dict[str, Any]) -> None:
    modes = bench["modes"]
    assert set(modes) == {"exact", "chain"}
    assert modes["exact"]["ran"] and modes["exact"]["runs"] > 0
    chain = modes["chain"]
    if ChainRunner().status().available:
        assert chain["ran"] and set(chain["quality"]) >= {"yin2009", "ge_cui2002"}
        assert "orca" not in chain["quality"]           # ORCA is not the daemon's planner
    else:
        assert not chain["ran"] and chain["quality"] == {}
        assert "not available" in chain["detail"]
        assert any("mode chain" in n and "not available" in n for n in bench["notes"])


def test_suite_labels_every_family_it_ran(bench: dict[str, Any]) -> None:
    fams = bench["suite"]["families"]
    # the first three scenarios are the first three families of the cycle
    assert set(fams) == set(FAMILY_NAMES[:3])
    assert sum(f["scenarios"] for f in fams.values()) == 3
    assert set(bench["modes"]["exact"]["quality_by_family"]) == set(fams)
    assert bench["suite"]["tuning_seed"] != bench["suite"]["seed"]
    assert 0.0 < bench["suite"]["filter_assumptions"]["obstacle_accel_bound_m_s2"] < \
        bench["suite"]["filter_assumptions"]["robot_max_accel_m_s2"]


def test_compute_blocks_and_daemon_fields(bench: dict[str, Any]) -> None:
    compute = bench["compute"]
    for part in (compute, compute["naive"]):
        ticks = part["tick_us"]
        assert sorted(ticks, key=int) == list(TICK_SIZES)
        for block in [*ticks.values(), part["kf_update_us"], part["decode_us"]]:
            assert set(block) >= {"p50", "p99"}
            assert all(_finite_or_none(block[k]) for k in ("p50", "p99"))
    # every figure is also a ratio to the naive yardstick of the same run
    ratio = compute["ratio_p50"]
    for size in TICK_SIZES:
        mine, naive = compute["tick_us"][size]["p50"], compute["naive"]["tick_us"][size]["p50"]
        assert ratio["tick"][size] == pytest.approx(mine / naive)
    assert ratio["kf_update"] == pytest.approx(compute["kf_update_us"]["p50"]
                                               / compute["naive"]["kf_update_us"]["p50"])
    # the safety filter alone (issue 9's cost row), at 10 and 1000 obstacles
    assert sorted(compute["safety_filter_us"], key=int) == ["10", "1000"]
    assert all(b["p50"] is not None and 0.0 < b["p50"] <= b["p99"]
               for b in compute["safety_filter_us"].values())
    # --no-latency: the daemon fields are null and a note says why
    assert bench["latency_ms"] == {"p50": None, "p99": None}
    assert bench["jitter_ms"] == {"p50": None, "p99": None}
    assert bench["rss_mb"] is None
    assert any("latency" in n for n in bench["notes"])


def test_machine_and_config(bench: dict[str, Any]) -> None:
    assert set(MACHINE_KEYS) <= set(bench["machine"])
    assert isinstance(bench["machine"]["cores"], int)
    cfg = bench["config"]
    assert cfg["seed"] == 2009 and cfg["scenarios"] == 3 and cfg["quick"] is True
    assert cfg["modes"] == ["exact", "chain"]
    assert set(cfg["planners"]) >= {"yin2009", "ge_cui2002", "khatib1986"}


def test_the_layout_checker_passes_and_the_plot_exists(bench: dict[str, Any],
                                                       bench_dir: Path) -> None:
    check_bench(bench)
    png = bench_dir / "quality.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_table_tool_renders_the_file(bench_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import bench_table
    finally:
        sys.path.pop(0)
    data = json.loads((bench_dir / "bench.json").read_text(encoding="utf-8"))
    assert bench_table.main([str(bench_dir / "bench.json"), "--section", "quality"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 2 + len(data["modes"]["exact"]["quality"])
    assert "`yin2009`" in out
    assert bench_table.main([str(bench_dir / "bench.json"), "--section", "families"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 2 + len(data["suite"]["families"])
    assert bench_table.main([str(bench_dir / "bench.json"), "--section", "compute"]) == 0
    out = capsys.readouterr().out
    assert "ratio p50" in out and "safety filter alone, 1000 obstacles" in out


def _exact(d: dict[str, Any]) -> dict[str, Any]:
    return d["modes"]["exact"]["quality"]


@pytest.mark.parametrize("mutate, word", [
    (lambda d: _exact(d)["yin2009"].pop("success_rate"), "success_rate"),
    (lambda d: d["compute"]["tick_us"].pop("100"), "100"),
    (lambda d: d["compute"]["naive"]["tick_us"].pop("10"), "naive"),
    (lambda d: _exact(d)["ge_cui2002"].__setitem__("path_length_m_median", None),
     "path_length_m_median"),
    (lambda d: _exact(d)["khatib1986"].__setitem__("collision_rate", 1.5),
     "collision_rate"),
    (lambda d: _exact(d)["khatib1986"].__setitem__("assumed_collision_runs", -1),
     "assumed_collision_runs"),
    (lambda d: d["modes"].pop("chain"), "modes"),
    (lambda d: d.pop("machine"), "machine"),
])
def test_the_layout_checker_names_what_is_wrong(bench: dict[str, Any], mutate: Any,
                                                word: str) -> None:
    broken = copy.deepcopy(bench)
    mutate(broken)
    with pytest.raises(BenchFormatError, match=word):
        check_bench(broken)


def test_generator_is_reproducible_and_valid() -> None:
    first = [generator.generate_scenario(7, k) for k in range(2 * len(FAMILY_NAMES))]
    again = [generator.generate_scenario(7, k) for k in range(2 * len(FAMILY_NAMES))]
    assert first == again
    assert first[0] != generator.generate_scenario(8, 0)
    # the cycle: any prefix of 2 N scenarios has every family twice
    assert [generator.scenario_family(r) for r in first] == list(FAMILY_NAMES) * 2
    for raw in first:
        scen = Scenario.from_dict(generator.strip_private(raw, {"model": "yin2009"}))
        assert 1 <= len(scen.obstacles) <= 22
        assert scen.ndim in (2, 3)


def test_aimed_obstacles_reach_the_predicted_path() -> None:
    # each aimed obstacle is at its aim point at its aim time (q0 + v t + a t^2 / 2), and
    # the aim point lies within 0.8 m of the segment from the robot's start to the goal
    import numpy as np

    checked = 0
    for k in range(10 * len(FAMILY_NAMES)):
        raw = generator.generate_scenario(11, k)
        scen = Scenario.from_dict(generator.strip_private(raw, {"model": "yin2009"}))
        start = np.asarray(raw["robot"]["position"])
        for spec, obs in zip(raw["obstacles"], scen.obstacles, strict=True):
            if spec["_kind"] not in generator.KINDS:
                continue
            t_c, aim = spec["_aim_t_s"], np.asarray(spec["_aim_point"])
            assert np.allclose(obs.motion.at(t_c).pos, aim, atol=1e-2)
            g = scen.goal.at(t_c).pos
            u = np.clip((aim - start) @ (g - start) / max((g - start) @ (g - start), 1e-9),
                        0.0, 1.0)
            assert np.linalg.norm(aim - (start + u * (g - start))) <= 0.8 + 1e-3
            # and it stays below the robot's speed limit over the run
            assert np.linalg.norm(obs.motion.at(raw["duration_s"]).vel) < 4.0
            checked += 1
    assert checked > 100


def test_summarize_against_hand_values() -> None:
    import numpy as np

    t = np.array([0.0, 1.0, 2.0, 3.0])
    robot = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 0.0]])
    vel = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    goal = np.array([[2.0, 0.0]] * 4)
    traj = Trajectory(t, robot, vel, goal, np.zeros((4, 2)), np.zeros((4, 2)),
                      np.array([1.0, -0.1, 0.5, 2.0]))
    s = summarize(traj, capture_radius_m=0.5, capture_speed_m_s=0.5)
    assert s.collisions == 1
    assert s.min_clearance_m == pytest.approx(-0.1)
    assert s.captured is True and s.time_to_capture_s == 2.0
    assert s.path_length_m == pytest.approx(2.0)
    # one velocity change of 1 m/s over 1 s: |a|^2 dt = 1
    assert s.control_effort == pytest.approx(1.0)
    assert s.final_velocity_error_m_s == 0.0


def test_marker_latency_from_hand_made_streams() -> None:
    from apf_mav.bench.latency import marker_latencies

    # setpoints every 20 ms from 5 ms; afx -1 up to the one at 0.105 s, +1 from 0.125 s;
    # a marker to +1 at 0.093 s is answered by the setpoint at 0.125 s -> 32 ms
    setpoints = [(0.005 + 0.02 * k, -1.0 if k < 6 else 1.0, 0.0) for k in range(12)]
    lat, skipped = marker_latencies([(0.093, 1.0)], setpoints)
    assert lat == [pytest.approx(0.032)] and skipped == 0
    # a marker whose previous setpoint already had the new sign is not counted
    lat, skipped = marker_latencies([(0.15, 1.0)], setpoints)
    assert lat == [] and skipped == 1
    # nor one that is never answered
    lat, skipped = marker_latencies([(0.15, -1.0)], setpoints)
    assert lat == [] and skipped == 1


def test_relay_forwards_both_ways_and_stamps_setpoints(udp_port: int) -> None:
    import socket
    import time

    from pymavlink.dialects.v20 import common as mavlink2

    from apf_mav.bench.latency import Relay

    daemon = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    daemon.bind(("127.0.0.1", 0))
    autopilot.bind(("127.0.0.1", 0))
    daemon.settimeout(5.0)
    autopilot.settimeout(5.0)
    relay_port = udp_port
    try:
        with Relay(listen_port=relay_port, daemon_port=daemon.getsockname()[1]) as relay:
            autopilot.sendto(b"heartbeat-bytes", ("127.0.0.1", relay_port))
            data, relay_addr = daemon.recvfrom(2048)
            assert data == b"heartbeat-bytes"
            mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
            msg = mav.set_position_target_local_ned_encode(
                0, 1, 1, 1, 3079, 0, 0, 0, 1.5, 0.0, 0.0, -2.0, 0.0, 0.0, 0, 0)
            t0 = time.perf_counter()
            daemon.sendto(bytes(msg.pack(mav)), relay_addr)
            forwarded, _ = autopilot.recvfrom(2048)
            assert forwarded == bytes(msg.pack(mav))[:len(forwarded)]
            deadline = time.monotonic() + 5.0
            while not relay.setpoints and time.monotonic() < deadline:
                time.sleep(0.01)
            (t, afx, vx), = relay.setpoints
            assert t >= t0 and afx == pytest.approx(-2.0) and vx == pytest.approx(1.5)
    finally:
        daemon.close()
        autopilot.close()


def test_nulls_need_a_note(bench: dict[str, Any]) -> None:
    quiet = copy.deepcopy(bench)
    quiet["notes"] = [n for n in bench["notes"] if not n.startswith("latency")]
    with pytest.raises(BenchFormatError, match="latency_ms"):
        check_bench(quiet)
    if not bench["modes"]["chain"]["ran"]:
        quiet["notes"] = [n for n in bench["notes"] if "mode chain" not in n]
        with pytest.raises(BenchFormatError, match=r"modes\.chain did not run"):
            check_bench(quiet)


def test_orca_sidesteps_a_head_on_obstacle_and_captures() -> None:
    pytest.importorskip("pyrvo")
    from apf_mav.bench.orca import OrcaParams, run_orca

    scen = Scenario.from_dict({
        "name": "orca_head_on", "ndim": 2, "duration_s": 20.0, "dt_s": 0.1,
        "robot": {"position": [0.0, 0.0], "radius_m": 0.5},
        "goal": {"motion": "constant_acceleration", "position": [20.0, 0.0]},
        # 0.3 m off the line: an exactly symmetric head-on is ORCA's known deadlock (the
        # robot is pushed back ahead of the obstacle), not what this test is about
        "obstacles": [{"id": "o", "motion": "constant_acceleration", "position": [16.0, 0.3],
                       "velocity": [-1.5, 0.0], "shape": {"type": "sphere", "radius": 1.0}}]})
    out = run_orca(scen, OrcaParams(), max_speed_m_s=4.0, max_accel_m_s2=4.0)
    assert out.collisions == 0 and out.min_clearance_m is not None and out.min_clearance_m > 0
    assert out.captured is True
    # it had to leave the straight line: the path is longer than the 20 m to the goal
    assert out.path_length_m > 20.0


def test_orca_treats_a_still_polygon_as_its_own_shape() -> None:
    # a thin still wall 0.3 m off the straight line: as a circumscribed circle (radius 3 m)
    # it would block the way; as an RVO2 polygon ORCA passes beside it
    pytest.importorskip("pyrvo")
    from apf_mav.bench.orca import OrcaParams, run_orca

    wall = [[-3.0, -0.1], [3.0, -0.1], [3.0, 0.1], [-3.0, 0.1]]
    scen = Scenario.from_dict({
        "name": "orca_wall", "ndim": 2, "duration_s": 20.0, "dt_s": 0.1,
        "robot": {"position": [0.0, 0.0], "radius_m": 0.5},
        "goal": {"motion": "constant_acceleration", "position": [20.0, 0.0]},
        "obstacles": [{"id": "w", "motion": "constant_acceleration", "position": [10.0, 1.0],
                       "shape": {"type": "polygon", "vertices": wall}}]})
    out = run_orca(scen, OrcaParams(), max_speed_m_s=4.0, max_accel_m_s2=4.0)
    assert out.collisions == 0 and out.captured
    # the straight line passes 0.4 m from the wall's face (1 - 0.1 - 0.5); around the
    # circumscribed circle (radius 3.0 m about (10, 1)) the clearance would be >= 2.5 m
    assert out.min_clearance_m is not None and out.min_clearance_m < 1.0


def test_an_unknown_mode_is_refused_by_name(tmp_path: Path,
                                           capfd: pytest.CaptureFixture[str]) -> None:
    assert main(["-q", "bench", "--out", str(tmp_path), "--modes", "exact,fast"]) == 2
    err = capfd.readouterr().err
    assert "unknown bench mode 'fast'" in err and "exact, chain" in err
    assert not (tmp_path / "bench.json").exists()
