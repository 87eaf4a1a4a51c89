"""Shared by the property tests of the fields: central finite differences, the check that
a force is minus the gradient of its potential, and hypothesis strategies for vectors."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

Array = np.ndarray
RTOL, ATOL = 1e-5, 1e-7


def fd_grad(f: Callable[[Array], float], x: Array) -> Array:
    """Central finite-difference gradient of the scalar ``f`` at ``x``."""
    g = np.zeros_like(x)
    for i in range(x.size):
        h = 1e-6 * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        g[i] = (f(xp) - f(xm)) / (xp[i] - xm[i])
    return g


def assert_close(force: Array, neg: Array) -> None:
    """``force`` equals ``neg`` (minus a gradient) within RTOL/ATOL, scaled by its size."""
    tol = RTOL * np.abs(neg) + ATOL * (1.0 + float(np.max(np.abs(neg))))
    err = np.abs(np.asarray(force) - neg)
    assert np.all(err <= tol), f"force {force} vs -grad {neg} (err {err}, tol {tol})"


def assert_is_neg_grad(force: Array, f: Callable[[Array], float], x: Array) -> None:
    assert_close(force, -fd_grad(f, x))


def vec(ndim: int, bound: float = 10.0) -> st.SearchStrategy[Array]:
    return hnp.arrays(np.float64, ndim, elements=st.floats(-bound, bound))


@st.composite
def unit(draw: st.DrawFn, ndim: int) -> Array:
    """A unit vector (the first axis when the draw is too short to normalise)."""
    w = draw(hnp.arrays(np.float64, ndim, elements=st.floats(-1.0, 1.0)))
    n = float(np.linalg.norm(w))
    return np.eye(ndim)[0] if n < 0.1 else w / n


@st.composite
def perpendicular(draw: st.DrawFn, e: Array, bound: float) -> Array:
    """A vector perpendicular to the unit vector ``e``."""
    w = draw(vec(e.size, bound))
    return w - float(w @ e) * e
