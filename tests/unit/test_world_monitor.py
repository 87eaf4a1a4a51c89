"""The world's referee and sensor model against hand-computed cases (no network)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.scenario import Kinematics, Scenario
from sitl.monitor import (
    Monitor,
    TruthSample,
    VehiclePlan,
    obstacle_clearance,
    signed_distance_to_polygon,
    vehicle_clearance,
)
from sitl.sensor import SensorSettings, TrackSensor

pytestmark = pytest.mark.unit

SQUARE = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]


def scenario(ndim: int = 2, obstacles: list[dict] | None = None, **extra: object) -> Scenario:
    z = [0.0] * ndim
    goal = [10.0] + [0.0] * (ndim - 1)
    data = {"name": "hand", "ndim": ndim, "duration_s": 10.0, "dt_s": 0.1,
            "capture_radius_m": 0.5, "capture_speed_m_s": 0.5,
            "robot": {"position": z, "radius_m": 0.5},
            "goal": {"motion": "constant_acceleration", "position": goal},
            "obstacles": obstacles or [], **extra}
    return Scenario.from_dict(data)


def sphere(ident: str, pos: list[float], r: float) -> dict:
    return {"id": ident, "motion": "constant_acceleration", "position": pos,
            "shape": {"type": "sphere", "radius": r}}


def truth(pos: list[float], vel: list[float] | None = None) -> TruthSample:
    p = np.zeros(3)
    p[: len(pos)] = pos
    v = np.zeros(3)
    if vel is not None:
        v[: len(vel)] = vel
    return TruthSample(p, v, np.zeros(3))


# ------------------------------------------------------------------ geometry


def test_sphere_clearance_2d_and_3d_hand_values() -> None:
    sc2 = scenario(2, [sphere("o", [3.0, 4.0], 1.0)])
    # |(3,4)| = 5; 5 - 0.5 - 1.0 = 3.5
    assert obstacle_clearance(np.zeros(2), 0.5, sc2.obstacles[0], np.array([3.0, 4.0])) \
        == pytest.approx(3.5)
    sc3 = scenario(3, [sphere("o", [0.0, 0.0, 0.0], 0.5)])
    # |(1,2,2)| = 3; 3 - 0.5 - 0.5 = 2
    assert obstacle_clearance(np.array([1.0, 2.0, 2.0]), 0.5, sc3.obstacles[0], np.zeros(3)) \
        == pytest.approx(2.0)
    # Overlap is negative: centres 1 m apart, radii 0.5 + 1.0 -> -0.5
    assert obstacle_clearance(np.array([1.0, 0.0]), 0.5, sc2.obstacles[0], np.zeros(2)) \
        == pytest.approx(-0.5)


@pytest.mark.parametrize("verts", [SQUARE, SQUARE[::-1]], ids=["ccw", "cw"])
@pytest.mark.parametrize(("point", "expected"), [
    ((3.0, 0.0), 2.0),                    # facing the edge x = 1
    ((3.0, 4.0), math.sqrt(4.0 + 9.0)),  # nearest the corner (1, 1)
    ((0.25, 0.0), -0.75),                 # inside: 0.75 to the edge x = 1
    ((1.0, 0.3), 0.0),                    # on the boundary
    ((0.0, -1.5), 0.5),
])
def test_polygon_signed_distance(verts: list[list[float]], point: tuple[float, float],
                                 expected: float) -> None:
    d = signed_distance_to_polygon(np.array(point), np.array(verts))
    assert d == pytest.approx(expected, abs=1e-12)


def test_polygon_clearance_relative_vertices_and_prism_in_3d() -> None:
    poly = {"id": "p", "motion": "constant_acceleration", "position": [10.0, 0.0],
            "shape": {"type": "polygon", "vertices": SQUARE}}
    sc = scenario(2, [poly])
    ob = sc.obstacles[0]
    # vertices are relative to the position (10, 0): edge at x = 11; 13 - 11 - 0.5 = 1.5
    assert obstacle_clearance(np.array([13.0, 0.0]), 0.5, ob, np.array([10.0, 0.0])) \
        == pytest.approx(1.5)
    assert obstacle_clearance(np.array([10.25, 0.0]), 0.5, ob, np.array([10.0, 0.0])) \
        == pytest.approx(-1.25)
    poly3 = dict(poly, position=[10.0, 0.0, 0.0])
    sc3 = scenario(3, [poly3])
    # A vertical prism: the height does not matter.
    assert obstacle_clearance(np.array([13.0, 0.0, -7.0]), 0.5, sc3.obstacles[0],
                              np.array([10.0, 0.0, 0.0])) == pytest.approx(1.5)


def test_vehicle_clearance() -> None:
    assert vehicle_clearance(np.zeros(2), 0.5, np.array([3.0, 0.0]), 0.7) == pytest.approx(1.8)
    assert vehicle_clearance(np.zeros(3), 0.5, np.array([0.0, 0.6, 0.0]), 0.5) == \
        pytest.approx(-0.4)


# ------------------------------------------------------------------ monitor


def test_monitor_counts_contact_steps_and_min_clearance() -> None:
    sc = scenario(2, [sphere("o", [5.0, 0.0], 1.0)])
    mon = Monitor(sc, [VehiclePlan("v", np.zeros(2), sc.goal, 0.5)])
    # x positions and their hand clearances |x - 5| - 1.5
    xs = [0.0, 3.0, 3.5, 4.0, 5.0, 6.5, 7.0, 9.0]
    for i, x in enumerate(xs):
        mon.step(0.1 * i, {"v": truth([x, 0.0], [1.0, 0.0])})
    clear = [abs(x - 5.0) - 1.5 for x in xs]          # 3.5 0.5 0 -0.5 -1.5 0 0.5 2.5
    s = mon.summary("external", 0.7)
    assert s["collisions"] == sum(c <= 0.0 for c in clear) == 4
    assert s["min_clearance_m"] == pytest.approx(-1.5)
    assert s["path_length_m"] == pytest.approx(9.0)
    assert s["max_speed_m_s"] == pytest.approx(1.0)


def test_monitor_capture_must_hold_to_the_end() -> None:
    sc = scenario(2)       # goal fixed at (10, 0); capture 0.5 m and 0.5 m/s
    mon = Monitor(sc, [VehiclePlan("v", np.zeros(2), sc.goal, 0.5)])
    seq = [([8.0, 0.0], [1.0, 0.0]),    # t0 far
           ([9.8, 0.0], [0.2, 0.0]),    # t1 captured
           ([9.8, 0.0], [0.8, 0.0]),    # t2 too fast: capture lost
           ([10.2, 0.1], [0.1, 0.1]),   # t3 captured
           ([10.1, 0.0], [0.0, 0.0])]   # t4 still captured
    for i, (p, v) in enumerate(seq):
        mon.step(float(i), {"v": truth(p, v)})
    s = mon.summary("yin2009", 4.0)
    assert s["captured"] is True
    assert s["time_to_capture_s"] == 3.0
    assert s["final_position_error_m"] == pytest.approx(0.1)
    assert s["final_velocity_error_m_s"] == pytest.approx(0.0)
    assert set(s) == {"scenario", "planner", "duration_s", "collisions", "min_clearance_m",
                      "captured", "time_to_capture_s", "final_position_error_m",
                      "final_velocity_error_m_s", "final_acceleration_error_m_s2",
                      "path_length_m", "max_speed_m_s"}
    mon.step(5.0, {"v": truth([12.0, 0.0])})
    assert mon.summary("yin2009", 5.0)["captured"] is False
    assert mon.summary("yin2009", 5.0)["time_to_capture_s"] is None


def test_monitor_multi_vehicle_counts_each_other_and_aggregates() -> None:
    sc = scenario(2)
    plans = [VehiclePlan("a", np.zeros(2), sc.goal, 0.5),
             VehiclePlan("b", np.array([0.0, 5.0]), sc.goal, 0.5)]
    mon = Monitor(sc, plans)
    mon.step(0.0, {"a": truth([0.0, 0.0]), "b": truth([0.0, 3.0])})   # gap 3 - 1 = 2
    mon.step(0.1, {"a": truth([0.0, 0.0]), "b": truth([0.0, 0.8])})   # gap -0.2: contact
    s = mon.summary("external", 0.1)
    assert s["vehicles"]["a"]["min_clearance_m"] == pytest.approx(-0.2)
    assert s["vehicles"]["b"]["collisions"] == 1
    assert s["collisions"] == 2
    assert s["min_clearance_m"] == pytest.approx(-0.2)
    off = Monitor(sc, plans, vehicle_clearance=False)
    off.step(0.1, {"a": truth([0.0, 0.0]), "b": truth([0.0, 0.8])})
    assert off.summary("external", 0.1)["collisions"] == 0


def test_trajectory_rows_follow_the_design_header() -> None:
    sc = scenario(2, [sphere("o", [5.0, 0.0], 1.0)])
    mon = Monitor(sc, [VehiclePlan("v", np.zeros(2), sc.goal, 0.5)])
    mon.step(0.0, {"v": truth([1.0, 2.0], [0.5, 0.0])})
    header = mon.trajectory_header()
    row = dict(zip(header, mon.trajectory_rows("v")[0], strict=True))
    assert header[:3] == ["t", "robot_x", "robot_y"] and header[-3:] == [
        "obs1_x", "obs1_y", "obs1_z"]
    assert (row["robot_x"], row["robot_y"], row["goal_x"], row["obs1_x"]) == (1.0, 2.0, 10.0, 5.0)
    assert row["min_clearance_m"] == pytest.approx(math.hypot(4.0, 2.0) - 1.5)
    assert math.isnan(row["force_x"])


# ------------------------------------------------------------------ sensor


def _kin(x: float) -> Kinematics:
    return Kinematics(np.array([x, 2.0]), np.array([1.0, 0.0]), np.zeros(2))


def test_sensor_is_deterministic_per_seed_and_per_track() -> None:
    cfg = SensorSettings(position_std_m=0.3, dropout_probability=0.2)

    def run(seed: int, keys: list[str]) -> list[tuple[str, float] | None]:
        sens = TrackSensor(cfg, 2, seed)
        out = []
        for k in range(50):
            for key in keys:
                m = sens.measure(key, key, "obstacle", _kin(k), 1000.0 + k)
                out.append(None if m is None else (key, float(m.pos_ned_m[0])))
        return out

    assert run(7, ["a"]) == run(7, ["a"])
    assert run(7, ["a"]) != run(8, ["a"])
    # Another track does not change track a's draws.
    assert run(7, ["a", "b"])[0::2] == run(7, ["a"])


def test_sensor_noise_dropout_and_latency_statistics() -> None:
    cfg = SensorSettings(position_std_m=0.2, velocity_std_m_s=0.1, dropout_probability=0.25,
                         latency_s=0.08)
    sens = TrackSensor(cfg, 2, seed=3, plane_z_ned_m=-5.0)
    n = 8000
    errs_p, errs_v, kept = [], [], 0
    for k in range(n):
        m = sens.measure("g", "goal", "goal", _kin(0.0), 100.0 + k)
        if m is None:
            continue
        kept += 1
        assert m.due_s - m.stamp_s == pytest.approx(0.08)
        assert m.pos_ned_m[2] == -5.0 and m.position_std_m == 0.2
        errs_p.append(m.pos_ned_m[:2] - [0.0, 2.0])
        errs_v.append(m.vel_ned_m_s[:2] - [1.0, 0.0])
    # binomial: sd of the kept fraction = sqrt(p q / n) = 0.0048; allow 4 sd
    assert abs(1.0 - kept / n - 0.25) < 4 * math.sqrt(0.25 * 0.75 / n)
    assert sens.dropped == n - kept and sens.samples == n
    # sample std of ~12000 normal draws: relative sd ~ 1/sqrt(2N) = 0.6 %; allow 5 %
    assert np.std(errs_p) == pytest.approx(0.2, rel=0.05)
    assert np.std(errs_v) == pytest.approx(0.1, rel=0.05)
    assert abs(np.mean(errs_p)) < 0.02
