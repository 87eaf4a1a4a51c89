"""Goal integrity: a goal measurement must be physically plausible from the last one used.

Issue 12 item 11: a goal published under a new id was used at once, and a 1 km jump of the
goal was followed after 0.45 s. :class:`GoalGate` holds back (counts, logs) every goal
measurement, whatever its id, that

- carries a velocity faster than ``goal.max_speed_m_s``, or
- lies further from the last goal measurement the companion used than
  ``goal.max_jump_m + goal.max_speed_m_s * |dt|`` (``dt`` between the two stamps).

The vehicle then keeps following the goal it had; if that one stops, the goal-stale
failsafe brakes and hands over the hold mode as usual. The reference is forgotten only
when no goal has been used for ``goal.reacquire_after_s`` (tick time; longer than
``failsafe.goal_stale_s`` by validation), by which time the companion has braked and
waits for an operator's engage: a relocated goal is never taken over in flight. The first
goal ever seen has nothing to be compared with and is used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import Field

from apf_mav.companion.sections import Strict
from apf_mav.estimation import Measurement

__all__ = ["GoalGate", "GoalSection"]


class GoalSection(Strict):
    """``[goal]``: the plausibility gate on goal measurements (see the module docstring).

    ``max_speed_m_s``: fastest the goal may move (and the largest velocity it may carry);
    ``max_jump_m``: position noise and step allowed on top of that motion;
    ``reacquire_after_s``: after this long with no goal used, a new one may be taken.
    """

    max_speed_m_s: Annotated[float, Field(gt=0.0, le=1000.0)] = 20.0
    max_jump_m: Annotated[float, Field(ge=0.0, le=100_000.0)] = 10.0
    reacquire_after_s: Annotated[float, Field(gt=0.0, le=600.0)] = 3.0


@dataclass(slots=True)
class _Reference:
    pos_ned_m: np.ndarray
    stamp_s: float
    used_s: float  # tick wall time it was last confirmed
    from_global: bool = False  # converted from WGS84 (moves with the local origin)


class GoalGate:
    """The gate for one vehicle's goal key."""

    def __init__(self, section: GoalSection) -> None:
        self.section = section
        self._ref: _Reference | None = None
        self.held_back = 0

    def check(self, m: Measurement, now_s: float) -> str | None:
        """None when ``m`` may be used, else why it is held back (``now_s``: the tick's wall
        time, UNIX s)."""
        s = self.section
        if m.vel_ned_m_s is not None:
            speed = float(np.linalg.norm(m.vel_ned_m_s))
            if speed > s.max_speed_m_s:
                return (f"goal {m.track_id!r} velocity {speed:.1f} m/s exceeds "
                        f"goal.max_speed_m_s = {s.max_speed_m_s:g}")
        ref = self._ref
        if ref is None or now_s - ref.used_s > s.reacquire_after_s:
            return None
        dt = abs(m.stamp_s - ref.stamp_s)
        allowed = s.max_jump_m + s.max_speed_m_s * dt
        jump = float(np.linalg.norm(m.pos_ned_m - ref.pos_ned_m))
        if not jump <= allowed:
            return (f"goal {m.track_id!r} is {jump:.1f} m from the goal in use, {dt:.2f} s "
                    f"apart (allowed {allowed:.1f} m = goal.max_jump_m + goal.max_speed_m_s "
                    "* dt)")
        return None

    def use(self, m: Measurement, now_s: float) -> None:
        """``m`` passed and was accepted by the track table: it is the new reference (when
        it is not older than the current one)."""
        ref = self._ref
        if ref is None or now_s - ref.used_s > self.section.reacquire_after_s \
                or m.stamp_s >= ref.stamp_s:
            self._ref = _Reference(np.array(m.pos_ned_m, dtype=float), float(m.stamp_s),
                                   now_s, m.from_global)
        else:
            ref.used_s = now_s

    def rebase_global(self, rotation: np.ndarray, translation: np.ndarray) -> None:
        """The local origin moved (``p' = R p + t``): a reference taken from a global goal
        moves with the frame, as its track does (a local one stays, as its track does)."""
        ref = self._ref
        if ref is not None and ref.from_global:
            ref.pos_ned_m = np.asarray(rotation, float) @ ref.pos_ned_m + translation

    def rebase(self, step_s: float) -> None:
        """A wall-clock step of ``step_s``: the reference's times move with it."""
        if self._ref is not None and math.isfinite(step_s):
            self._ref.stamp_s += step_s
            self._ref.used_s += step_s
