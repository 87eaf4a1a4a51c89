"""The machinery of the planner's config sections: range-checked frozen dataclasses.

A section is a frozen dataclass deriving from :class:`Section` whose fields carry their
allowed range (``num``) or choices in their metadata; building one checks every field and
raises :class:`PlannerConfigError` naming the key path ``planner.<SECTION>.<key>``. The
sections themselves are in :mod:`apf_mav.core.params` and :mod:`apf_mav.core.reach_config`.
"""

from __future__ import annotations

import math
from dataclasses import field, fields
from typing import Any, ClassVar

__all__ = ["NONNEG", "POS", "PlannerConfigError", "Section", "num"]


class PlannerConfigError(ValueError):
    """A planner table that cannot be used. ``problems``: ``(key path, message)`` pairs,
    key paths like ``planner.yin2009.alpha_q`` (``planner`` for the table itself)."""

    def __init__(self, problems: list[tuple[str, str]]) -> None:
        self.problems = problems
        super().__init__("; ".join(msg for _, msg in problems))


POS = (0.0, math.inf, False, False)
NONNEG = (0.0, math.inf, True, False)


def num(default: float, bounds: tuple[float, float, bool, bool] | tuple[float, float]) -> Any:
    """A numeric field; two bounds are inclusive (the field's own ranges)."""
    rng = bounds if len(bounds) == 4 else (bounds[0], bounds[1], True, True)
    return field(default=default, metadata={"range": rng})


def _range_text(lo: float, hi: float, lo_inc: bool, hi_inc: bool) -> str:
    left = f"{lo:g} <=" if lo_inc else f"{lo:g} <"
    if math.isinf(hi):
        return f"{left} value (finite)"
    return f"{left} value {'<=' if hi_inc else '<'} {hi:g}"


class Section:
    """Checks every field of a section dataclass from its metadata; errors name the key
    path ``planner.<SECTION>.<key>``."""

    SECTION: ClassVar[str]

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            value, path = getattr(self, f.name), f"planner.{self.SECTION}.{f.name}"
            if "choices" in f.metadata:
                if value not in f.metadata["choices"]:
                    raise PlannerConfigError([(path, f"{path} must be one of "
                                               f"{', '.join(f.metadata['choices'])}; "
                                               f"got {value!r}")])
            elif isinstance(f.default, bool):
                if not isinstance(value, bool):
                    raise PlannerConfigError([(path, f"{path} must be true or false; "
                                               f"got {value!r}")])
            elif isinstance(f.default, int):
                _check_number(path, value, f.metadata["range"], integer=True)
            else:
                _check_number(path, value, f.metadata["range"], integer=False)


def _check_number(path: str, value: object, rng: tuple[float, float, bool, bool],
                  integer: bool) -> None:
    if integer and (isinstance(value, bool) or not isinstance(value, int)):
        raise PlannerConfigError([(path, f"{path} must be an integer; got {value!r}")])
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PlannerConfigError([(path, f"{path} must be a number; got {value!r}")])
    lo, hi, lo_inc, hi_inc = rng
    ok = (math.isfinite(value) and (value >= lo if lo_inc else value > lo)
          and (value <= hi if hi_inc else value < hi))
    if not ok:
        raise PlannerConfigError([(path, f"{path} = {value!r} is out of range: allowed "
                                   f"{_range_text(lo, hi, lo_inc, hi_inc)}")])
