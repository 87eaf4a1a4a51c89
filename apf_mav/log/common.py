"""Small helpers shared by the flight log's writer side: exact floats, times, ids."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def exact(x: float) -> float | str:
    """A float that comes back bit for bit: itself (JSON writes the shortest repr that
    round-trips), or ``"nan"``/``"inf"``/``"-inf"``."""
    x = float(x)
    return x if math.isfinite(x) else str(x)


def shown(x: float | None) -> float | None:
    """A display value: finite, or None (``null``)."""
    return None if x is None or not math.isfinite(x) else float(x)


def vec3(a: np.ndarray) -> dict[str, float | str]:
    """A (3,) vector as ``{x, y, z}``, floats exact."""
    x, y, z = (exact(v) for v in np.asarray(a, dtype=np.float64).reshape(3))
    return {"x": x, "y": y, "z": z}


def obstacle_ids(ids: Sequence[str], m: int) -> list[str]:
    """The obstacles' ids, or ``#<row>`` where there are none."""
    return list(ids) if len(ids) == m else [f"#{j}" for j in range(m)]


def log_time_ns(wall_s: float) -> int:
    """The MCAP log time of a tick: its wall time in ns (clamped at 0)."""
    return max(0, round(wall_s * 1e9)) if math.isfinite(wall_s) else 0


def time_of(wall_s: float) -> dict[str, int]:
    """UNIX seconds as Foxglove's ``{sec, nsec}`` (clamped at 0)."""
    ns = log_time_ns(wall_s)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


#: a tick's log records at most this many obstacles (the nearest to the vehicle): a full
#: table of 1,000 tracks written at 50 Hz cost the loop its rate (issue 12's test 06)
LOGGED_OBSTACLES = 64


def logged_obstacles(pos_m: np.ndarray, vehicle_m: np.ndarray | None) -> np.ndarray:
    """The indices (in the view's order) of the obstacles a tick's log records: all of
    them up to :data:`LOGGED_OBSTACLES`, else the nearest to ``vehicle_m`` (the first
    ones when the vehicle's position is not known)."""
    n = len(pos_m)
    if n <= LOGGED_OBSTACLES:
        return np.arange(n)
    if vehicle_m is None:
        return np.arange(LOGGED_OBSTACLES)
    d = np.linalg.norm(pos_m - np.asarray(vehicle_m)[: pos_m.shape[1]], axis=1)
    return np.sort(np.argpartition(d, LOGGED_OBSTACLES)[:LOGGED_OBSTACLES])
