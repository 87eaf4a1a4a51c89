"""Planner configuration: every parameter of the field, the scheme and the limits.

One frozen dataclass, :class:`PlannerConfig`, built from a scenario's ``[planner]`` table or
the companion's config with :meth:`PlannerConfig.from_mapping`. Unknown keys are refused by
name, values are range-checked in ``__post_init__``; the error says which key and what range
is allowed.

TOML keys (all optional; the defaults are the paper's Fig. 12 parameters, Yin et al. 2009)::

    [planner]
    name = "yin2009"               # yin2009 | ge_cui2002 | khatib1986
    mass = 10.0                    # m_r, eq. (5); force / mass = acceleration
    robot_radius_m = 0.7           # R_rob; the runner takes it from [robot] radius_m
    max_speed_m_s = 5.0            # |v_cmd| limit
    max_accel_m_s2 = 3.0           # |acc_cmd| limit
    acceleration_scheme = "implicit"  # "explicit": a = F_last / m (eq. 5, Fig. 1);
                                   # "implicit": solve a = F(a) / m within the tick
    implicit_tol_m_s2 = 1e-9       # residual |a - F(a)/m| accepted as converged
    implicit_max_iter = 50
    # Yin 2009, eqs. (8), (16)-(18) and (19)-(33)
    alpha_q = 3.0
    alpha_v = 5.0
    alpha_a = 4.0
    i = 2.0
    j = 2.0
    k = 2.0
    eta_1 = 12.0
    eta_2 = 15.0
    eta_3 = 15.0
    rho_0 = 4.0                    # influence distance, metres (surface to surface)
    # Khatib 1986, eqs. (1)-(4)
    khatib_xi = 1.0
    khatib_eta = 10.0
    khatib_rho_0 = 4.0
    # Ge & Cui 2002: velocity potential eq. (10) and braking-distance repulsion
    gecui_alpha_p = 2.0
    gecui_alpha_v = 4.0
    gecui_m = 2.0                  # position exponent
    gecui_n = 2.0                  # velocity exponent
    gecui_eta = 12.0
    gecui_rho_0 = 4.0
    gecui_a_max = 3.0              # braking deceleration in rho_m = v_ro^2 / (2 a_max)
    # local minimum, section 2.4 (see apf_mav.core.local_minimum)
    lm_enabled = true
    lm_window_s = 3.0              # no progress over this long ...
    lm_progress_m = 0.5            # ... (goal distance fell by less than this) is a trap
    lm_goal_radius_m = 1.0         # within this of the goal nothing is a trap
    lm_wait_s = 3.0                # then keep following the field this long (waiting)
    lm_standoff_m = 1.0            # escape: detour point this far outside robot + obstacle
    lm_escape_timeout_s = 30.0     # give up an escape after this long, back to the field

The groups may also be written as nested tables, without their prefix:
``[planner.local_minimum]`` (``lm_``), ``[planner.khatib1986]`` (``khatib_``),
``[planner.ge_cui2002]`` (``gecui_``), ``[planner.implicit]`` (``implicit_``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

PLANNER_NAMES = ("yin2009", "ge_cui2002", "khatib1986")
SCHEMES = ("explicit", "implicit")

_NESTED_PREFIX = {
    "local_minimum": "lm_",
    "khatib1986": "khatib_",
    "ge_cui2002": "gecui_",
    "implicit": "implicit_",
}

# field -> (low, high, low_inclusive, high_inclusive) for the numeric range checks
_POS = (0.0, math.inf, False, False)
_NONNEG = (0.0, math.inf, True, False)
_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "mass": _POS, "robot_radius_m": _NONNEG, "max_speed_m_s": _POS, "max_accel_m_s2": _POS,
    "implicit_tol_m_s2": _POS, "implicit_max_iter": (1, 10_000, True, True),
    "alpha_q": _POS, "alpha_v": _POS, "alpha_a": _POS,
    "i": _POS, "j": _POS, "k": _POS,
    "eta_1": _POS, "eta_2": _POS, "eta_3": _POS, "rho_0": _POS,
    "khatib_xi": _POS, "khatib_eta": _POS, "khatib_rho_0": _POS,
    "gecui_alpha_p": _POS, "gecui_alpha_v": _POS, "gecui_m": _POS, "gecui_n": _POS,
    "gecui_eta": _POS, "gecui_rho_0": _POS, "gecui_a_max": _POS,
    "lm_window_s": _POS, "lm_progress_m": _NONNEG, "lm_goal_radius_m": _NONNEG,
    "lm_wait_s": _NONNEG, "lm_standoff_m": _NONNEG, "lm_escape_timeout_s": _POS,
}


def _range_text(lo: float, hi: float, lo_inc: bool, hi_inc: bool) -> str:
    left = f"{lo:g} <=" if lo_inc else f"{lo:g} <"
    if math.isinf(hi):
        return f"{left} value (finite)"
    right = f"<= {hi:g}" if hi_inc else f"< {hi:g}"
    return f"{left} value {right}"


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """Every planner parameter, with the paper's Fig. 12 values as defaults.

    Units are SI: metres, seconds, kilograms (the paper's mass is unitless; force / mass is
    an acceleration in m/s^2). See the module docstring for the TOML keys.
    """

    name: str = "yin2009"
    mass: float = 10.0
    robot_radius_m: float = 0.7
    max_speed_m_s: float = 5.0
    max_accel_m_s2: float = 3.0
    acceleration_scheme: str = "implicit"
    implicit_tol_m_s2: float = 1e-9
    implicit_max_iter: int = 50
    alpha_q: float = 3.0
    alpha_v: float = 5.0
    alpha_a: float = 4.0
    i: float = 2.0
    j: float = 2.0
    k: float = 2.0
    eta_1: float = 12.0
    eta_2: float = 15.0
    eta_3: float = 15.0
    rho_0: float = 4.0
    khatib_xi: float = 1.0
    khatib_eta: float = 10.0
    khatib_rho_0: float = 4.0
    gecui_alpha_p: float = 2.0
    gecui_alpha_v: float = 4.0
    gecui_m: float = 2.0
    gecui_n: float = 2.0
    gecui_eta: float = 12.0
    gecui_rho_0: float = 4.0
    gecui_a_max: float = 3.0
    lm_enabled: bool = True
    lm_window_s: float = 3.0
    lm_progress_m: float = 0.5
    lm_goal_radius_m: float = 1.0
    lm_wait_s: float = 3.0
    lm_standoff_m: float = 1.0
    lm_escape_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        if self.name not in PLANNER_NAMES:
            raise ValueError(f"planner name must be one of {', '.join(PLANNER_NAMES)}; "
                             f"got {self.name!r}")
        if self.acceleration_scheme not in SCHEMES:
            raise ValueError(f"acceleration_scheme must be one of {', '.join(SCHEMES)}; "
                             f"got {self.acceleration_scheme!r}")
        if not isinstance(self.lm_enabled, bool):
            raise ValueError(f"lm_enabled must be true or false; got {self.lm_enabled!r}")
        if isinstance(self.implicit_max_iter, bool) or not isinstance(
                self.implicit_max_iter, int):
            raise ValueError("implicit_max_iter must be an integer; "
                             f"got {self.implicit_max_iter!r}")
        for key, (lo, hi, lo_inc, hi_inc) in _RANGES.items():
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{key} must be a number; got {value!r}")
            ok = (math.isfinite(value)
                  and (value >= lo if lo_inc else value > lo)
                  and (value <= hi if hi_inc else value < hi))
            if not ok:
                raise ValueError(f"{key} = {value!r} is out of range: allowed "
                                 f"{_range_text(lo, hi, lo_inc, hi_inc)}")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> PlannerConfig:
        """Build from a mapping (a TOML ``[planner]`` table), refusing unknown keys.

        Nested group tables (``local_minimum``, ``khatib1986``, ``ge_cui2002``,
        ``implicit``) are flattened with their prefix. Integers are accepted for floats.

        Raises
        ------
        ValueError
            On an unknown key (named, with the known ones listed), a key given twice
            (flat and nested) or a value out of range.
        """
        flat = _flatten(data)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(flat) - known)
        if unknown:
            raise ValueError(f"unknown planner key(s): {', '.join(unknown)}; known keys: "
                             f"{', '.join(sorted(known))}")
        values: dict[str, Any] = {}
        for key, value in flat.items():
            if key in _RANGES and key != "implicit_max_iter" and isinstance(value, int) \
                    and not isinstance(value, bool):
                value = float(value)
            values[key] = value
        return cls(**values)

    def to_mapping(self) -> dict[str, Any]:
        """The flat key -> value mapping (round-trips through :meth:`from_mapping`)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _flatten(data: Mapping[str, Any]) -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in data.items():
        if key in _NESTED_PREFIX and isinstance(value, Mapping):
            prefix = _NESTED_PREFIX[key]
            for sub, subvalue in value.items():
                name = prefix + str(sub)
                if name in flat:
                    raise ValueError(f"planner key {name} given twice (flat and in [{key}])")
                flat[name] = subvalue
            continue
        if key in flat:
            raise ValueError(f"planner key {key} given twice (flat and nested)")
        flat[str(key)] = value
    return flat
