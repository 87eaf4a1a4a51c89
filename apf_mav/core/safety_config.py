"""``[planner.safety]``: the safety filter's settings (:mod:`apf_mav.core.safety`).

TOML keys (all optional)::

    [planner.safety]
    mode = "cbf"                     # "cbf" (the filter, default) | "off" (the paper's
                                     # planner alone: only to reproduce the paper)
    obstacle_accel_bound_m_s2 = 1.0  # A_o: no obstacle accelerates harder than this
    gain_1_s = 2.0                   # gamma: barrier decay rate, lambda = min(1, gamma dt)
    control_margin = 0.1             # a' = (1 - margin) a_max - A_o; a fraction in [0, 0.9]
    latency_s = 0.1                  # link + velocity-loop latency tau
    margin_m = 0.2                   # D_s: kept clear beyond the surfaces
    k_sigma = 2.0                    # + k sigma of each track's position estimate
    slack_weight = 1e4               # fallback: weight of a barrier row's violation
    squeeze = 0.25                   # several rows closing in: steer out while their
                                     # common margin is below squeeze * a_max (0: off)
    geofence = [[-50, -50], [50, -50], [50, 50], [-50, 50]]  # convex, x-y local NED m
    altitude_floor_m = 2.0           # 3-D only: altitude = -z (NED), metres
    altitude_ceiling_m = 60.0

Unknown keys are refused by name; each value is range-checked and a bad one is named
by its key path (``planner.safety.<key>``) with its allowed range
(:class:`SafetyConfigError`, a ``ValueError``). ``obstacle_accel_bound_m_s2 <
(1 - control_margin) max_accel_m_s2`` is checked where the vehicle's limit is known
(``PlannerConfig`` and :class:`~apf_mav.core.safety.SafetyFilter`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from apf_mav.core.geometry import validate_polygon

MODES = ("cbf", "off")
_PATH = "planner.safety"


class SafetyConfigError(ValueError):
    """A ``[planner.safety]`` value that cannot be used; ``key_path`` names it
    (``planner.safety.<key>``, or ``planner.safety`` for the table)."""

    def __init__(self, key_path: str, message: str) -> None:
        self.key_path = key_path
        super().__init__(message)

# key -> (low, high), inclusive
_RANGES: dict[str, tuple[float, float]] = {
    "obstacle_accel_bound_m_s2": (0.0, 100.0),
    "gain_1_s": (1e-3, 1e3),
    "control_margin": (0.0, 0.9),
    "latency_s": (0.0, 5.0),
    "margin_m": (0.0, 100.0),
    "k_sigma": (0.0, 10.0),
    "slack_weight": (1.0, 1e8),
    "squeeze": (0.0, 1.0),
}


def _number(key: str, value: object) -> float:
    path = f"{_PATH}.{key}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SafetyConfigError(path, f"{path} must be a number; got {value!r}")
    if not math.isfinite(value):
        raise SafetyConfigError(path, f"{path} must be finite; got {value!r}")
    return float(value)


def _geofence(value: object) -> tuple[tuple[float, float], ...]:
    try:
        verts = validate_polygon(value)
    except ValueError as exc:
        raise SafetyConfigError(f"{_PATH}.geofence", f"{_PATH}.geofence: {exc}") from None
    return tuple((float(x), float(y)) for x, y in verts)


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """The safety filter's settings; see the module docstring for keys and meanings.

    ``geofence`` is a tuple of (x, y) vertices of a convex polygon in local NED metres
    (empty: no geofence); the altitudes are metres above the local origin (``-z``),
    ``None`` when unset.
    """

    mode: str = "cbf"
    obstacle_accel_bound_m_s2: float = 1.0
    gain_1_s: float = 2.0
    control_margin: float = 0.1
    latency_s: float = 0.1
    margin_m: float = 0.2
    k_sigma: float = 2.0
    slack_weight: float = 1e4
    squeeze: float = 0.25
    geofence: tuple[tuple[float, float], ...] = ()
    altitude_floor_m: float | None = None
    altitude_ceiling_m: float | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise SafetyConfigError(f"{_PATH}.mode", f"{_PATH}.mode must be one of "
                                    f"{', '.join(MODES)}; got {self.mode!r}")
        for key, (lo, hi) in _RANGES.items():
            value = _number(key, getattr(self, key))
            if not lo <= value <= hi:
                raise SafetyConfigError(f"{_PATH}.{key}", f"{_PATH}.{key} = {value!r} is out "
                                        f"of range: allowed {lo:g} <= value <= {hi:g}")
        if self.geofence:
            _geofence(self.geofence)
        for key in ("altitude_floor_m", "altitude_ceiling_m"):
            value = getattr(self, key)
            if value is not None:
                _number(key, value)
        floor, ceiling = self.altitude_floor_m, self.altitude_ceiling_m
        if floor is not None and ceiling is not None and not floor < ceiling:
            raise SafetyConfigError(f"{_PATH}.altitude_floor_m",
                                    f"{_PATH}.altitude_floor_m ({floor}) must be below "
                                    f"{_PATH}.altitude_ceiling_m ({ceiling})")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> SafetyConfig:
        """Build from a ``[planner.safety]`` table, refusing unknown keys by name.

        Integers are accepted for floats; ``geofence`` is a list of ``[x, y]`` pairs.
        """
        known = [f.name for f in fields(cls)]
        unknown = sorted(str(k) for k in data if k not in known)
        if unknown:
            path = f"{_PATH}.{unknown[0]}"
            raise SafetyConfigError(path, f"unknown key {path}; known keys in [{_PATH}]: "
                                    f"{', '.join(known)}")
        values: dict[str, Any] = {}
        for key, value in data.items():
            if key == "geofence":
                value = _geofence(value)
            elif key in _RANGES or key.startswith("altitude_"):
                value = _number(key, value)
            values[str(key)] = value
        return cls(**values)

    def to_mapping(self) -> dict[str, Any]:
        """The key -> value mapping (round-trips through :meth:`from_mapping`); unset
        altitudes and an empty geofence are left out (TOML has no null)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None or (f.name == "geofence" and not value):
                continue
            out[f.name] = [list(v) for v in value] if f.name == "geofence" else value
        return out
