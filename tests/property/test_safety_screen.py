"""The filter's two shortcuts change nothing: the screen leaves out only obstacles whose
rows cannot bind (``mu* <= -a_max``: no admissible command violates them), and the rows
computed in plain floats (``scalar_rows``) equal the vectorised ``thresholds``.

Random robot and obstacle states (speeds, estimated accelerations, sigmas, latency,
ticks, gains, 2-D and 3-D, a geofence or not): the filter's output with both shortcuts is
the output of the vectorised rows over every obstacle, to solver precision.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_mav.core.geometry import obstacle_boundary
from apf_mav.core.safety import SafetyConfig, SafetyFilter
from apf_mav.core.safety_rows import scalar_rows, screen_distance, thresholds

pytestmark = pytest.mark.property

SETTINGS = settings(max_examples=200, deadline=None, derandomize=True)
A_MAX, V_MAX, R_ROB = 4.0, 4.0, 0.5


@st.composite
def ticks(draw: st.DrawFn) -> dict:
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    ndim = draw(st.sampled_from([2, 3]))
    m = draw(st.integers(2, 60))
    spread = draw(st.sampled_from([5.0, 20.0, 60.0]))
    pos = rng.uniform(-spread, spread, (m, ndim))
    vel = rng.normal(size=(m, ndim)) * rng.uniform(0.0, 3.0, (m, 1))
    acc = rng.normal(size=(m, ndim)) * rng.uniform(0.0, 2.0, (m, 1))
    radii = rng.uniform(0.2, 1.5, m)
    v = rng.normal(size=ndim) * rng.uniform(0.0, V_MAX)
    v *= min(1.0, V_MAX / max(float(np.linalg.norm(v)), 1e-12))
    fence = draw(st.booleans())
    cfg = SafetyConfig(latency_s=draw(st.sampled_from([0.0, 0.1, 0.3])),
                       gain_1_s=draw(st.sampled_from([0.5, 2.0, 10.0])),
                       geofence=((-80.0, -80.0), (80.0, -80.0), (80.0, 80.0),
                                 (-80.0, 80.0)) if fence else ())
    b = obstacle_boundary(np.zeros(ndim), pos, radii, None, R_ROB)
    sigma = rng.uniform(0.0, 0.3, m) if draw(st.booleans()) else None
    return {"cfg": cfg, "ndim": ndim, "v": v, "dt": draw(st.sampled_from([0.05, 0.1, 0.3])),
            "u0": rng.normal(size=ndim) * 3.0, "d": b.clearance_m, "nrm": b.normals,
            "vel": vel, "acc": acc, "sigma": sigma}


def reference(f: SafetyFilter, s: dict) -> object:
    """The filter on the vectorised rows of every obstacle (no screen, no floats path)."""
    rows = f._build.rows(np.zeros(s["ndim"]), s["v"], s["dt"], s["d"], s["nrm"], s["vel"],
                         s["acc"], s["sigma"], screen=False)
    return f._filter(s["v"], s["u0"], s["dt"], rows)


@SETTINGS
@given(ticks())
def test_the_shortcuts_give_the_full_filter_answer(s: dict) -> None:
    f = SafetyFilter(s["cfg"], s["ndim"], V_MAX, A_MAX, R_ROB)
    fast = f.filter(np.zeros(s["ndim"]), s["v"], s["u0"], s["dt"], s["d"], s["nrm"],
                    s["vel"], s["acc"], s["sigma"])
    full = reference(f, s)
    assert fast.stage == full.stage
    np.testing.assert_allclose(fast.acc_m_s2, full.acc_m_s2, atol=1e-6)
    assert fast.active_rows == full.active_rows and fast.infeasible == full.infeasible


@SETTINGS
@given(ticks())
def test_screened_rows_cannot_bind(s: dict) -> None:
    """Every obstacle beyond the screen has every stage's row at or below -a_max."""
    f = SafetyFilter(s["cfg"], s["ndim"], V_MAX, A_MAX, R_ROB)
    c = s["cfg"]
    speed = float(np.linalg.norm(s["v"])) + float(np.linalg.norm(s["vel"], axis=1).max())
    dist = c.margin_m + (0.0 if s["sigma"] is None else c.k_sigma * float(s["sigma"].max()))
    brake = (1.0 - c.control_margin) * A_MAX
    far = screen_distance(speed, dist, 0.5 * (c.obstacle_accel_bound_m_s2 + brake), brake,
                          A_MAX, R_ROB, c.latency_s, s["dt"], min(1.0, c.gain_1_s * s["dt"]))
    rows = f._build.rows(np.zeros(s["ndim"]), s["v"], s["dt"], s["d"], s["nrm"], s["vel"],
                         s["acc"], s["sigma"], screen=False)
    beyond = np.flatnonzero(s["d"][: rows.obstacles] > far)
    for i in range(4):
        assert np.all(rows.stage(i)[beyond] <= -A_MAX + 1e-9)


def test_scalar_rows_equal_the_vectorised_thresholds() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        k = int(rng.integers(1, 7))
        gap = rng.uniform(-0.5, 6.0, k)
        rate_t, rate_w = rng.uniform(-4.0, 3.0, k), rng.uniform(-6.0, 0.0, k)
        dist, acc = rng.uniform(0.0, 0.5, k), rng.uniform(0.0, 2.0, k)
        curv = rng.uniform(0.0, 0.02, k)
        tau, dt, lam = float(rng.uniform(0.0, 0.4)), float(rng.choice([0.05, 0.1])), 0.2
        th = thresholds(gap, np.stack([rate_t, rate_w]), dist, acc, curv, 3.6, 4.0, tau, dt,
                        lam)
        dec, inv = th.decay(), th.invariant()
        h, stages = scalar_rows(gap.tolist(), rate_t.tolist(), rate_w.tolist(),
                                dist.tolist(), acc.tolist(), curv.tolist(), 3.6, 4.0, tau,
                                dt, lam)
        np.testing.assert_allclose(h, th.h[0], rtol=1e-12, atol=1e-12)
        want = [np.maximum(dec[0], dec[1]), np.maximum(inv[0], inv[1]), dec[0], inv[0]]
        for got, exp in zip(stages, want, strict=True):
            finite = np.isfinite(exp)
            assert np.array_equal(np.isfinite(got), finite)
            np.testing.assert_allclose(np.array(got)[finite], exp[finite], rtol=1e-10,
                                       atol=1e-10)
    assert math.isfinite(screen_distance(7.0, 0.2, 1.0, 3.6, 4.0, 0.5, 0.1, 0.05, 0.1))
