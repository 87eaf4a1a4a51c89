"""The safety filter's fallback (no command keeps every row): nearest rows first."""

from __future__ import annotations

import numpy as np
import pytest

from apf_mav.core.geometry import obstacle_boundary
from apf_mav.core.safety import SafetyConfig, SafetyFilter
from apf_mav.core.safety_qp import LimitBalls, nearest_first, solve_rows

pytestmark = pytest.mark.unit


def test_nearest_row_is_kept_exactly_and_the_farther_one_gives_way() -> None:
    """Two rows no command keeps together (``u_x >= 1`` and ``u_x <= -1``): the row with
    the smaller gap holds exactly, whichever it is; the other is violated."""
    balls = LimitBalls.make(np.zeros(2), 0.1, 3.0, 4.0)
    normals = np.array([[1.0, 0.0], [-1.0, 0.0]])
    mu = np.array([1.0, 1.0])
    assert solve_rows(np.zeros(2), normals, mu, balls, None) is None
    for gap, sign in (([0.3, 2.0], 1.0), ([2.0, 0.3], -1.0)):
        u = nearest_first(np.zeros(2), normals, mu, np.array(gap), balls, 1e4)
        assert u is not None
        assert sign * u[0] >= 1.0 - 1e-7
        assert float(u @ u) <= 9.0 + 1e-9


def test_nearest_first_equals_the_plain_qp_when_every_row_can_be_kept() -> None:
    balls = LimitBalls.make(np.array([1.0, 0.0]), 0.1, 3.0, 4.0)
    normals = np.array([[1.0, 0.0], [0.0, 1.0], [-0.6, 0.8]])
    mu = np.array([0.5, -1.0, 0.2])
    u_nom = np.array([-2.0, -2.0])
    exact = solve_rows(u_nom, normals, mu, balls, None)
    got = nearest_first(u_nom, normals, mu, np.array([1.0, 0.5, 2.0]), balls, 1e4)
    assert exact is not None and got is not None
    np.testing.assert_allclose(got, exact, atol=1e-6)


# bench seed 2009, scenario 196 (family circle, khatib1986, filter on), at t = 3.9 s: the
# robot runs ahead of two spheres moving +y side by side (0.18 m apart: the robot cannot
# pass between them) toward a third coming head-on; the rows of the three cannot be kept
# together. The obstacles' own accelerations there are below 0.02 m/s^2 (dropped).
ROBOT_Q, ROBOT_V = np.array([1.4813, 3.7347]), np.array([0.1624, 2.1472])
OBS_P = np.array([[2.0559, 1.7565], [-0.429, 2.4418], [5.6166, 9.1731]])
OBS_V = np.array([[0.1161, 2.4764], [0.4916, 2.0987], [-2.2823, -1.732]])
OBS_R = np.array([1.1161, 1.2821, 0.4863])


def test_bench_pincer_of_three_spheres_is_flown_without_contact() -> None:
    """The bench's kinematic robot (``q += (v + u T) T``) under the filter alone, 3 s from
    that state: the fallback flies (the pincer is real) and no obstacle is touched. The
    equal-weight slack compromise it replaced traded the nearest sphere's row for the far
    one's and touched it (clearance -0.076 m)."""
    dt, r_rob = 0.1, 0.5
    f = SafetyFilter(SafetyConfig(), 2, 4.0, 4.0, r_rob)
    q, v = ROBOT_Q.copy(), ROBOT_V.copy()
    worst = np.inf
    for k in range(30):
        p = OBS_P + OBS_V * (k * dt)
        b = obstacle_boundary(q, p, OBS_R, None, r_rob)
        worst = min(worst, float(b.clearance_m.min()))
        rep = f.filter(q, v, np.zeros(2), dt, b.clearance_m, b.normals, OBS_V, np.zeros((3, 2)))
        assert np.linalg.norm(rep.acc_m_s2) <= 4.0 + 1e-9
        v = v + rep.acc_m_s2 * dt
        assert np.linalg.norm(v) <= 4.0 + 1e-6
        q = q + v * dt
    assert f.infeasible_ticks > 0
    assert worst > 0.0, f"clearance {worst:.3f} m"
