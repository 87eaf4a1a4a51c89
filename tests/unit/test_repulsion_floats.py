"""The repulsion's float path gives numpy's floats, bit for bit (issue 13's tick cost).

``repulsion_total`` (the implicit solve's force checks) runs a few repulsing rows on plain
floats; on every seeded case here it must equal ``repulsion_terms(...).total`` exactly:
exact and smooth switches, caps reached, obstacles the robot is inside, tiny and large
scales, accelerations large enough to be clipped (numpy's path then).
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest

pytestmark = pytest.mark.unit

R = importlib.import_module("apf_mav.core.repulsion")
F = importlib.import_module("apf_mav.core.repulsion_floats")


def test_the_float_total_is_numpys_bit_for_bit() -> None:
    rng = np.random.default_rng(2009)
    used = 0
    for _ in range(4000):
        n, m = int(rng.integers(2, 4)), int(rng.integers(1, 12))
        p = R.RepulsionParams(12.0, 15.0, 15.0, 4.0,
                              max_force=float(rng.choice([1e9, 20.0])),
                              switch_width_v_m_s=float(rng.choice([0.0, 0.3])),
                              switch_width_a_m_s2=float(rng.choice([0.0, 0.5])))
        scale = float(rng.choice([1e-5, 1.0, 1e3]))
        q, v = rng.uniform(-1, 1, n) * scale, rng.uniform(-2, 2, n)
        q_obs = rng.uniform(-3, 3, (m, n)) * scale
        v_obs, a_obs = rng.uniform(-2, 2, (m, n)), rng.uniform(-1, 1, (m, n))
        prep = R.prepare_repulsion(q, v, q_obs, v_obs, a_obs, 0.5, p, rng.random(m) < 0.1)
        a = rng.uniform(-2, 2, n) * float(rng.choice([1e-9, 1.0, 1e5, 1e101]))
        used += prep.few is not None
        want = R.repulsion_terms(prep, a).total
        got = R.repulsion_total(prep, a)
        assert np.array_equal(got, want), (got, want)
    if F._FLOATS_OK:  # numpy's summation order matched on this machine: the path ran
        assert used > 3000


def test_the_float_sums_follow_numpys_order() -> None:
    rng = np.random.default_rng(7)
    x, y = rng.normal(size=(200, 3)), rng.normal(size=(200, 3))
    if not F._FLOATS_OK:
        pytest.skip("numpy's einsum adds in another order on this machine: float path off")
    dots = np.einsum("ij,ij->i", x, y)
    norms = R.norm_rows(x)
    for k in range(200):
        assert F._dot(x[k].tolist(), y[k].tolist()) == dots[k]
        assert F._norm_floats(x[k].tolist()) == norms[k]
