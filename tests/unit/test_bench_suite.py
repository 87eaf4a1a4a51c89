"""The benchmark's suite: families, the filter-assumption labels, the naive yardstick."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.bench import generator
from apf_mav.bench.assumptions import (
    FILTER_ASSUMPTIONS,
    FilterAssumptions,
    check_scenario,
    motion_bounds,
)
from apf_mav.bench.families import FAMILY_NAMES
from apf_mav.core.safety_config import SafetyConfig
from apf_mav.scenario import PolygonShape, Scenario

pytestmark = pytest.mark.unit


def scenario(obstacles: list[dict]) -> Scenario:
    return Scenario.from_dict({
        "name": "label", "ndim": 2, "duration_s": 20.0, "dt_s": 0.1,
        "robot": {"position": [0.0, 0.0], "radius_m": 0.5},
        "goal": {"motion": "constant_acceleration", "position": [10.0, 0.0]},
        "obstacles": obstacles})


def ca(pos: list[float], vel: list[float] | None = None, acc: list[float] | None = None,
       r: float = 0.5, ident: str = "o") -> dict:
    out: dict = {"id": ident, "motion": "constant_acceleration", "position": pos,
                 "shape": {"type": "sphere", "radius": r}}
    if vel is not None:
        out["velocity"] = vel
    if acc is not None:
        out["acceleration"] = acc
    return out


def generated(seed: int, index: int) -> tuple[dict, Scenario]:
    raw = generator.generate_scenario(seed, index)
    return raw, Scenario.from_dict(generator.strip_private(raw, {"model": "yin2009"}))


# ------------------------------------------------------------------------ assumptions


def test_assumption_bounds_are_the_filters_own_defaults() -> None:
    a, cfg = FILTER_ASSUMPTIONS, SafetyConfig()
    assert a.obstacle_accel_bound_m_s2 == cfg.obstacle_accel_bound_m_s2
    assert a.safety_margin_m == cfg.margin_m and a.latency_s == cfg.latency_s
    assert a.braking_accel_m_s2 == pytest.approx((1.0 - cfg.control_margin)
                                                 * a.robot_max_accel_m_s2)
    assert 0.0 < a.obstacle_accel_bound_m_s2 < a.braking_accel_m_s2
    with pytest.raises(ValueError, match="A_o < "):
        FilterAssumptions(4.0, 0.2, 0.1, 0.0, robot_max_accel_m_s2=4.0)
    # the barrier is the filter's: at rest, far and still: positive; inside D: negative
    assert a.barrier(5.0, 0.0) > 0.0 > a.barrier(0.1, 0.0)


def test_motion_bounds_hand_values() -> None:
    s = scenario([
        ca([10.0, 10.0], [1.0, 0.0], [0.1, 0.0], ident="a"),
        {"id": "b", "motion": "circle", "center": [0.0, 20.0], "radius_m": 2.0,
         "angular_rate_rad_s": -0.5},
        {"id": "c", "motion": "waypoints", "waypoints": [[20.0, 0.0], [20.0, 10.0]],
         "speed_m_s": 1.0, "loop": True},
        {"id": "d", "motion": "waypoints", "waypoints": [[20.0, 0.0], [20.0, 100.0]],
         "speed_m_s": 1.0}])
    bounds = [motion_bounds(o.motion.spec, 20.0) for o in s.obstacles]
    assert bounds[0] == pytest.approx((1.0 + 0.1 * 20.0, 0.1))      # |v0 + a T|, |a|
    assert bounds[1] == pytest.approx((1.0, 0.5))                   # r w, r w^2
    assert bounds[2] == (1.0, math.inf)                              # reverses at 10 m
    assert bounds[3] == (1.0, 0.0)                                   # 100 m leg not ended


def test_labels_fast_accel_and_spawn() -> None:
    holds = check_scenario(scenario([ca([8.0, 5.0], [0.0, -1.0])]))
    assert holds.holds and holds.violations == ()
    fast = check_scenario(scenario([ca([8.0, 30.0], [0.0, -4.0])]))      # = the speed limit
    assert fast.violations == ("fast",) and fast.obstacles == (("o", ("fast",)),)
    # a tight circle: speed r w = 1.5 m/s, centripetal r w^2 = 2.25 > A_o
    accel = check_scenario(scenario([{"id": "o", "motion": "circle", "center": [8.0, 5.0],
                                      "radius_m": 1.0, "angular_rate_rad_s": 1.5}]))
    assert accel.violations == ("accel",)
    # spawned inside the margin: clearance 2.1 - 1.5 - 0.5 = 0.1 < D = 0.2 ...
    near = check_scenario(scenario([ca([2.1, 0.0], r=1.5)]))
    assert near.violations == ("spawn",)
    # ... or outside it but closing faster than the robot can brake: the filter's own
    # barrier at the start, by hand: clearance 0.5, closing 1.5 m/s
    a = FILTER_ASSUMPTIONS
    a_tot, tau = a.robot_max_accel_m_s2 + a.obstacle_accel_bound_m_s2, a.latency_s
    s_lat = 0.5 - 1.5 * tau - 0.5 * a_tot * tau ** 2 - a.safety_margin_m
    h = math.sqrt(2.0 * (a.braking_accel_m_s2 - a.obstacle_accel_bound_m_s2) * s_lat) \
        - 1.5 - a_tot * tau
    assert h < 0.0 and a.barrier(0.5, -1.5) == pytest.approx(h)
    closing = check_scenario(scenario([ca([2.0, 0.0], [-1.5, 0.0], r=1.0)]))
    assert closing.violations == ("spawn",)
    receding = check_scenario(scenario([ca([2.0, 0.0], [1.5, 0.0], r=1.0)]))
    assert receding.holds
    # two chasers: a pincer (one obstacle at a time is what the filter guarantees)
    chase = {"motion": "chaser", "max_speed_m_s": 2.0, "max_accel_m_s2": 0.5,
             "chase_s": 5.0, "shape": {"type": "sphere", "radius": 0.5}}
    one = check_scenario(scenario([{"id": "c1", "position": [9.0, 0.0], **chase}]))
    assert one.holds
    two = check_scenario(scenario([{"id": "c1", "position": [9.0, 0.0], **chase},
                                   {"id": "c2", "position": [-9.0, 0.0], **chase},
                                   ca([0.0, 9.0], ident="still")]))
    assert two.violations == ("pincer",)
    assert two.obstacles == (("c1", ("pincer",)), ("c2", ("pincer",)))


def test_the_families_label_as_designed() -> None:
    for k in range(3 * len(FAMILY_NAMES)):
        raw, scen = generated(2009, k)
        label = check_scenario(scen)
        fam = raw["_family"]
        if fam == "fast_crosser":
            assert "fast" in label.violations
        elif fam == "patrol":
            assert label.violations == ("accel",)
        elif fam == "chaser" and len(scen.obstacles) > 1:
            assert label.violations == ("pincer",)
        else:
            assert label.holds, (fam, label)


# ------------------------------------------------------------------------- families


def test_reported_and_tuning_suites_differ() -> None:
    assert generator.REPORTED_SEED != generator.TUNING_SEED
    rep = {repr(generator.strip_private(generator.generate_scenario(generator.REPORTED_SEED, k),
                                        {})["obstacles"]) for k in range(28)}
    tun = {repr(generator.strip_private(generator.generate_scenario(generator.TUNING_SEED, k),
                                        {})["obstacles"]) for k in range(28)}
    assert not rep & tun


def _by_family(name: str, count: int = 6) -> list[tuple[dict, Scenario]]:
    first = FAMILY_NAMES.index(name)
    return [generated(2009, first + j * len(FAMILY_NAMES)) for j in range(count)]


def _pos0(scen: Scenario, k: int) -> np.ndarray:
    return scen.obstacles[k].motion.at(0.0).pos


def test_static_blocks_walls_and_cups_stand_between_robot_and_goal() -> None:
    for fam in ("static_block", "wall", "cup"):
        for _, scen in _by_family(fam):
            g = scen.goal.at(0.0).pos
            for k, obs in enumerate(scen.obstacles):
                assert not np.any(obs.motion.at(10.0).vel)          # they never move
                # in front of the robot, before the goal, along the line robot -> goal
                along = float(_pos0(scen, k) @ g) / float(g @ g)
                assert 0.0 < along < 1.0, fam
    for _, scen in _by_family("cup"):
        assert len(scen.obstacles) == 3
        assert all(isinstance(o.shape, PolygonShape) for o in scen.obstacles)
        # non-convex as a whole: the middle of the opening is outside every wall, but the
        # robot's straight line meets the bottom wall
        from apf_mav.outcome import clearance_rows

        g = scen.goal.at(0.0).pos
        line = np.linspace(0.0, 1.0, 200)[:, None] * g[None, :]
        pos = np.broadcast_to(np.array([_pos0(scen, k) for k in range(3)]), (200, 3, 2))
        c = clearance_rows(line, 0.0, pos, scen.shapes())
        assert np.any(c[:, 0] < 0.0)


def test_crowds_are_slow_and_many_inside_a_corridor() -> None:
    for _, scen in _by_family("crowd"):
        walls = [o for o in scen.obstacles if isinstance(o.shape, PolygonShape)]
        walkers = [o for o in scen.obstacles if not isinstance(o.shape, PolygonShape)]
        assert len(walls) == 2 and 8 <= len(walkers) <= 20
        for w in walkers:
            speed, acc = motion_bounds(w.motion.spec, 25.0)
            assert speed <= 1.0 + 1e-9 and acc <= FILTER_ASSUMPTIONS.obstacle_accel_bound_m_s2


def test_goal_behind_sits_close_behind_the_obstacle() -> None:
    from apf_mav.outcome import clearance_rows

    for _, scen in _by_family("goal_behind"):
        g = scen.goal.at(0.0).pos
        gap = clearance_rows(g, 0.0, _pos0(scen, 0)[None, None, :], scen.shapes())[0, 0]
        assert 1.3 - 1e-6 <= gap <= 2.5 + 0.31          # plus the lateral offset
        # and it is behind: the obstacle is nearer the robot than the goal is
        assert np.linalg.norm(_pos0(scen, 0)) < np.linalg.norm(g)


def test_chasers_and_the_fast_crosser() -> None:
    for _, scen in _by_family("chaser"):
        assert scen.reactive
        for o in scen.obstacles:
            speed, acc = motion_bounds(o.motion.spec, 25.0)
            assert speed < FILTER_ASSUMPTIONS.robot_max_speed_m_s
            assert acc <= FILTER_ASSUMPTIONS.obstacle_accel_bound_m_s2
    for raw, scen in _by_family("fast_crosser"):
        speed, _ = motion_bounds(scen.obstacles[0].motion.spec, 25.0)
        assert 5.0 <= speed <= 7.0 and raw["obstacles"][0]["_kind"] == "fast_crosser"


def test_weaving_and_braking_goals() -> None:
    for _, scen in _by_family("weave"):
        acc = [scen.goal.at(t).acc for t in np.arange(0.0, 25.0, 0.5)]
        lateral = {round(float(np.linalg.norm(a)), 6) for a in acc}
        assert len(lateral) == 1 and 0.3 <= lateral.pop() <= 1.2      # |a| constant ...
        assert len({tuple(np.sign(a).tolist()) for a in acc}) == 2     # ... switching sign
    for _, scen in _by_family("accel_brake"):
        assert np.linalg.norm(scen.goal.at(0.0).vel) == 0.0
        assert np.linalg.norm(scen.goal.at(24.0).vel) == pytest.approx(0.0, abs=1e-3)
        assert max(np.linalg.norm(scen.goal.at(t).vel) for t in np.arange(0, 25, 0.25)) > 0.7


# --------------------------------------------------------------------------- yardstick


def test_naive_field_closed_form_head_on() -> None:
    from apf_mav.bench.naive import yin_field

    # robot at 0 moving +x at 1 m/s towards a still sphere (r 1) centred at 3: the gap to
    # the surface is 2 - 0.5 = 1.5 <= rho_0; v_ro = 1 > 0; a_ro = 0 (no e_ro component)
    q, v, a = np.zeros(3), np.array([1.0, 0.0, 0.0]), np.zeros(3)
    goal = np.array([[10.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    obs = np.array([[[3.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    f = yin_field(q, v, a, goal, obs, np.array([1.0]))
    # attraction 2*3*10 + 2*5*(-1) = 50; repulsion -(12 / 1.5^2 + 15) (v_perp = 0, a_ro = 0)
    assert f == pytest.approx([50.0 - 12.0 / 2.25 - 15.0, 0.0, 0.0])
    # receding (v_ro < 0): no repulsion at all, eq. (19)'s third case
    f = yin_field(q, -v, a, goal, obs, np.array([1.0]))
    assert f == pytest.approx([60.0 + 10.0, 0.0, 0.0])


def test_naive_tick_sends_a_valid_setpoint() -> None:
    from pymavlink.dialects.v20 import common as mavlink2

    from apf_mav.bench.naive import NaiveTick

    tick = NaiveTick(5)
    parser = mavlink2.MAVLink(None)
    for k in range(3):
        msg = parser.parse_char(tick(k))
        assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
        assert all(math.isfinite(x) for x in (msg.vx, msg.vy, msg.vz, msg.afx))
        assert math.hypot(msg.vx, msg.vy, msg.vz) <= 5.0 + 1e-6
