"""Field checkers of the track codec: JSON types, numbers in their physical ranges.

Each raises :class:`Reject` with the reason naming the field (``position[1]: ...``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from apf_mav.estimation import bounds as B
from apf_mav.estimation.types import FloatArray


class Reject(ValueError):
    """The reason a payload or track is rejected (internal to the codec)."""


# ------------------------------------------------------------ field checking
def json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int | float):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    return "object" if isinstance(value, dict) else type(value).__name__


def number(value: Any, where: str, lo: float, hi: float, unit: str) -> float:
    """A JSON number in [lo, hi] as a float, else a reason naming ``where`` and the range."""
    if type(value) is float and lo <= value <= hi:  # the usual case (inf fails the range)
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise Reject(f"{where}: expected a number, got {json_type(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise Reject(f"{where}: number too large") from None
    if not math.isfinite(number):
        raise Reject(f"{where}: number {number} is not finite")
    if not lo <= number <= hi:
        raise Reject(f"{where}: {number:g} {unit} is outside [{lo:g}, {hi:g}] {unit}")
    return number


def vector(value: Any, where: str, length: int, bound: float, unit: str) -> FloatArray:
    # fast path: the usual list of floats in range (inf fails the range test, and a JSON
    # parser never produces NaN); anything else takes the element-wise path for a reason
    if (type(value) is list and len(value) == length
            and all(type(v) is float for v in value)
            and -bound <= min(value) and max(value) <= bound):
        return np.array(value)
    if not isinstance(value, list):
        raise Reject(f"{where}: expected a list of {length} numbers, got {json_type(value)}")
    if len(value) != length:
        raise Reject(f"{where}: expected {length} numbers, got {len(value)}")
    return np.array([number(v, f"{where}[{i}]", -bound, bound, unit)
                     for i, v in enumerate(value)])


VECTOR_BOUNDS = {"position": (B.MAX_ABS_POSITION_M, "m"),
                  "velocity": (B.MAX_ABS_VELOCITY_M_S, "m/s"),
                  "acceleration": (B.MAX_ABS_ACCELERATION_M_S2, "m/s^2")}
STD_BOUNDS = {"position_std": (B.MAX_POSITION_STD_M, "m"),
               "velocity_std": (B.MAX_VELOCITY_STD_M_S, "m/s")}


def optional_vector(obj: dict[str, Any], name: str) -> FloatArray | None:
    value = obj.get(name)
    return None if value is None else vector(value, name, 3, *VECTOR_BOUNDS[name])


def optional_std(obj: dict[str, Any], name: str) -> float | None:
    value = obj.get(name)
    if value is None:
        return None
    hi, unit = STD_BOUNDS[name]
    return number(value, name, B.MIN_STD, hi, unit)


def choice(value: Any, where: str, noun: str, choices: Sequence[str]) -> str:
    if not isinstance(value, str):
        raise Reject(f"{where}: expected a string, got {json_type(value)}")
    if value not in choices:
        allowed = " or ".join(repr(c) for c in choices)
        raise Reject(f"{where}: unknown {noun} {value[:40]!r} (expected {allowed})")
    return value
