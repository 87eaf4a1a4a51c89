"""Estimates -> the core planner's input types (``apf_mav.core.planner``)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from apf_mav.core.planner import Obstacles, TargetState
from apf_mav.estimation.types import TrackEstimate


def _check_ndim(ndim: int) -> None:
    if ndim not in (2, 3):
        raise ValueError(f"ndim must be 2 or 3, got {ndim}")


def to_target(estimate: TrackEstimate, ndim: int) -> TargetState:
    """The goal's (pos, vel, acc) as the planner's ``TargetState``, shape (ndim,)."""
    _check_ndim(ndim)
    return TargetState(pos=estimate.pos_ned_m[:ndim].copy(),
                       vel=estimate.vel_ned_m_s[:ndim].copy(),
                       acc=estimate.acc_ned_m_s2[:ndim].copy())


def to_obstacles(estimates: Sequence[TrackEstimate], ndim: int) -> Obstacles:
    """The obstacle-role estimates as the planner's vectorised ``Obstacles``.

    Goal-role estimates are skipped. ``radius_m`` is the estimate's inflated radius
    (shape radius + k sigma). For a polygon the reference point is the estimated
    position, the vertices are the message's, and ``radius_m`` holds the k-sigma
    inflation (the planner ignores it where a polygon is given, so the daemon may add it
    to its clearance margin). ``ids`` are the track ids, in order.
    """
    _check_ndim(ndim)
    obs = [e for e in estimates if e.role == "obstacle"]
    if not obs:
        return Obstacles.empty(ndim)
    pos = np.stack([e.pos_ned_m[:ndim] for e in obs])
    vel = np.stack([e.vel_ned_m_s[:ndim] for e in obs])
    acc = np.stack([e.acc_ned_m_s2[:ndim] for e in obs])
    radius = np.array([e.radius_m for e in obs])
    polys = tuple(e.polygon for e in obs)
    polygons = polys if any(p is not None for p in polys) else None
    return Obstacles(pos=pos, vel=vel, acc=acc, radius_m=radius, polygons=polygons,
                     ids=tuple(e.track_id for e in obs))
