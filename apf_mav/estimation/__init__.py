"""Track estimation: validated measurements -> constant-acceleration Kalman tracks.

Public names: :class:`Measurement`, :class:`TrackEstimate`, :class:`EstimationConfig`,
:class:`TrackTable`, and the planner converters :func:`to_target`, :func:`to_obstacles`.
"""

from apf_mav.estimation.config import EstimationConfig
from apf_mav.estimation.convert import to_obstacles, to_target
from apf_mav.estimation.table import COUNTER_NAMES, TrackTable
from apf_mav.estimation.types import Measurement, TrackEstimate

__all__ = ["COUNTER_NAMES", "EstimationConfig", "Measurement", "TrackEstimate", "TrackTable",
           "to_obstacles", "to_target"]
