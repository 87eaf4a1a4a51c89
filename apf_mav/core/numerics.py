"""Numerics shared by the fields, the baselines and the geometry (numpy only).

Input checks for the public core API (``as_vector``, ``as_rows``, ``as_radius``: shape and
finiteness, named errors) and the overflow-safe helpers every force uses: relative vectors
clipped at ``MAX_RELATIVE`` keeping their direction, row norms that do not underflow, unit
rows, magnitude caps and the power-law force of eqs. (16)-(18). The planner checks its
inputs once (``apf_mav.core.types``) and then calls the trusted internals, which use only
the helpers below ``relative``; the checks run where data enters the public functions.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Relative vectors longer than this (in their own units) are shortened to it.
MAX_RELATIVE = 1e100
#: Default cap on the magnitude of every individual force term.
DEFAULT_MAX_FORCE = 1e9
#: Default attraction regularisation radius for exponents <= 1.
DEFAULT_REG_RADIUS = 1e-6
#: Default lower clamp of distances where they divide in the repulsion.
DEFAULT_MIN_DISTANCE_M = 1e-3


#: Accepted ranges of the parameters (inclusive). Bounded so that no intermediate
#: product of a gain, a clamped distance and a clipped relative vector can be 0 * inf.
GAIN_RANGE = (1e-12, 1e12)
EXPONENT_RANGE = (1e-6, 100.0)
DISTANCE_RANGE = (1e-9, 1e9)
MIN_DISTANCE_RANGE = (1e-12, 1.0)
REG_RADIUS_RANGE = (1e-15, 1.0)
MAX_FORCE_RANGE = (1e-9, 1e15)


def check_range(owner: object, names: tuple[str, ...], bounds: tuple[float, float]) -> None:
    """ValueError naming ``type(owner).name`` unless each is a finite number in bounds."""
    lo, hi = bounds
    for name in names:
        value = getattr(owner, name)
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if not (ok and math.isfinite(value) and lo <= value <= hi):
            raise ValueError(
                f"{type(owner).__name__}.{name} must be a finite number in [{lo:g}, {hi:g}], "
                f"got {value!r}"
            )


def as_vector(x: object, name: str, n: int | None = None) -> Array:
    """``x`` as a float64 array of shape (n,); ValueError naming ``name`` otherwise."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1 or arr.shape[0] == 0 or (n is not None and arr.shape[0] != n):
        want = f"({n},)" if n is not None else "(n,)"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr!r}")
    return arr


def as_rows(x: object, name: str, n: int, m: int | None = None) -> Array:
    """``x`` as a float64 array of shape (m, n); ValueError naming ``name`` otherwise."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, n)
    if arr.ndim != 2 or arr.shape[1] != n or (m is not None and arr.shape[0] != m):
        want = f"({m if m is not None else 'm'}, {n})"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def as_radius(x: object, name: str) -> float:
    """A finite float >= 0 (a radius), ValueError naming ``name`` otherwise."""
    r = float(x)  # type: ignore[arg-type]
    if not (math.isfinite(r) and r >= 0.0):
        raise ValueError(f"{name} must be a finite number >= 0, got {x!r}")
    return r


def relative(a: Array, b: Array) -> Array:
    """``a - b`` along the last axis, its norm clipped to ``MAX_RELATIVE``.

    Exact whenever the true norm is at most ``MAX_RELATIVE``; never overflows for finite
    inputs (the long case is formed from halves, which cannot overflow).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        d = np.subtract(a, b)
        if d.ndim == 1:  # fast path for one vector (the attraction's hot path)
            r = math.hypot(*d.tolist())
            if r <= MAX_RELATIVE:  # False for inf
                return d
        # fast path for rows: every norm is at most sqrt(n) max|d| (False for inf and NaN)
        if d.size == 0 or float(np.abs(d).max()) * math.sqrt(d.shape[-1]) <= MAX_RELATIVE:
            return d
        n = np.linalg.norm(d, axis=-1, keepdims=True)
    ok = np.isfinite(n) & (n <= MAX_RELATIVE)
    if np.all(ok):
        return d
    half = 0.5 * np.asarray(a) - 0.5 * np.asarray(b)
    scale = np.max(np.abs(half), axis=-1, keepdims=True)
    u = half / np.where(scale > 0.0, scale, 1.0)
    un = np.linalg.norm(u, axis=-1, keepdims=True)
    u = u / np.where(un > 0.0, un, 1.0)
    return np.where(ok, np.where(np.isfinite(d), d, 0.0), u * MAX_RELATIVE)


def norm_rows(d: Array) -> Array:
    """Euclidean norm along the last axis, scaled so that tiny vectors do not underflow."""
    d = np.asarray(d, dtype=np.float64)
    scale = np.abs(d).max(axis=-1, keepdims=True)
    safe = np.where(scale > 0.0, scale, 1.0)
    u = d / safe
    # np.linalg.norm's own formula (sqrt of the sum of squares), without its call overhead
    return np.asarray((scale * np.sqrt((u * u).sum(axis=-1, keepdims=True)))[..., 0])


def unit_rows(d: Array, r: Array) -> Array:
    """``d / r`` row-wise, 0 where ``r == 0``."""
    rr = np.asarray(r)[..., None]
    pos = rr > 0.0
    if pos.all():
        return d / rr
    return np.where(pos, d / np.where(pos, rr, 1.0), 0.0)


def cap(mag: Array | float, max_force: float) -> Array:
    """Magnitudes capped at ``max_force`` (inf becomes ``max_force``; NaN never arises)."""
    return np.minimum(np.asarray(mag, dtype=np.float64), max_force)


def power_force(d: Array, alpha: float, exponent: float, reg_radius: float,
                max_force: float) -> Array:
    """``-grad_x (alpha ||d||^exponent)`` for ``d = x - x_goal``, shape (n,).

    Eqs. (16)-(18): ``alpha * exponent * ||d||^(exponent-1)`` along ``-d``; 0 at ``d = 0``;
    linear ramp inside ``reg_radius`` when ``exponent <= 1``; magnitude capped.
    """
    r = math.hypot(*d.tolist())  # scaled internally: no overflow or underflow
    if r == 0.0:
        return np.zeros_like(d)
    log_mag = math.log(alpha) + math.log(exponent)
    if exponent <= 1.0 and r < reg_radius:
        log_mag += (exponent - 1.0) * math.log(reg_radius) + math.log(r) - math.log(reg_radius)
    else:
        log_mag += (exponent - 1.0) * math.log(r)
    mag = math.exp(min(log_mag, math.log(max_force)))
    return -mag * (d / r)


def power_potential(d: Array, alpha: float, exponent: float) -> float:
    """``alpha ||d||^exponent`` (unregularised; may be inf for huge arguments)."""
    r = float(norm_rows(d))
    if r == 0.0:
        return 0.0
    with np.errstate(over="ignore"):
        return float(alpha * np.power(r, exponent))


def check_obstacle_inputs(q: object, v: object, a: object, q_obs: object, v_obs: object,
                           a_obs: object) -> tuple[Array, ...]:
    """Robot (n,) and obstacle (m, n) kinematics as checked float arrays."""
    qq = as_vector(q, "q")
    n = qq.shape[0]
    qo = as_rows(q_obs, "q_obs", n)
    m = qo.shape[0]
    return (qq, as_vector(v, "v", n), as_vector(a, "a", n), qo,
            as_rows(v_obs, "v_obs", n, m), as_rows(a_obs, "a_obs", n, m))


def scaled_rows(mag: Array, direction: Array, max_force: float) -> Array:
    """Rows ``cap(mag) * direction`` (direction rows are unit or zero)."""
    return cap(mag, max_force)[:, None] * direction
