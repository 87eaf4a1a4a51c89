"""Track estimation: validated measurements -> constant-acceleration Kalman tracks.

Public names: :class:`Measurement`, :class:`TrackSnapshot` (one per tick, stacked arrays),
:class:`TrackEstimate` (the list API), :class:`EstimationConfig`, :class:`TrackTable`, and
the planner converters :func:`newest_goal`, :func:`goal_target`,
:func:`snapshot_obstacles` (from a snapshot) and :func:`to_target`, :func:`to_obstacles`
(from estimates). No filterpy or scipy import at run time (the tests compare with both).
"""

from apf_mav.estimation.config import EstimationConfig
from apf_mav.estimation.convert import (
    goal_target,
    newest_goal,
    snapshot_obstacles,
    to_obstacles,
    to_target,
)
from apf_mav.estimation.table import COUNTER_NAMES, OUTCOME_COUNTERS, TrackTable
from apf_mav.estimation.types import Measurement, TrackEstimate, TrackSnapshot

__all__ = ["COUNTER_NAMES", "OUTCOME_COUNTERS", "EstimationConfig", "Measurement",
           "TrackEstimate", "TrackSnapshot", "TrackTable", "goal_target", "newest_goal",
           "snapshot_obstacles", "to_obstacles", "to_target"]
