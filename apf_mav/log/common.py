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
