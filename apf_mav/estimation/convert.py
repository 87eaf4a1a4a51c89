"""Estimates -> the core planner's input types (``apf_mav.core.planner``).

The planner's types are built in exactly two places, :func:`_target` and
:func:`_obstacles` (so a rename of their fields is a one-line change each). From a
:class:`TrackSnapshot` (one per tick): :func:`newest_goal`, :func:`goal_target`,
:func:`snapshot_obstacles`. From the list API: :func:`to_target`, :func:`to_obstacles`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from apf_mav.core.planner import Obstacles, TargetState
from apf_mav.estimation.types import FloatArray, TrackEstimate, TrackSnapshot


def _target(pos: FloatArray, vel: FloatArray, acc: FloatArray) -> TargetState:
    return TargetState(pos_m=pos, vel_m_s=vel, acc_m_s2=acc)


def _obstacles(pos: FloatArray, vel: FloatArray, acc: FloatArray, radius_m: FloatArray,
               polygons: tuple[FloatArray | None, ...] | None,
               ids: tuple[str, ...],
               cooperative: npt.NDArray[np.bool_] | None = None) -> Obstacles:
    return Obstacles(pos_m=pos, vel_m_s=vel, acc_m_s2=acc, radius_m=radius_m, polygons=polygons,
                     ids=ids, cooperative=cooperative)


def _check_ndim(ndim: int) -> None:
    if ndim not in (2, 3):
        raise ValueError(f"ndim must be 2 or 3, got {ndim}")


# ------------------------------------------------------------------ snapshot
def newest_goal(snap: TrackSnapshot, source_key: str | None = None) -> int | None:
    """Row of the goal-role track with the newest update (optionally only those that came
    on ``source_key``), or None."""
    mask = snap.roles == "goal"
    if source_key is not None:
        mask &= snap.source_keys == source_key
    rows = np.flatnonzero(mask)
    if rows.size == 0:
        return None
    return int(rows[np.argmin(snap.age_s[rows])])


def goal_target(snap: TrackSnapshot, row: int, ndim: int) -> TargetState:
    """Row ``row`` of the snapshot as the planner's ``TargetState``, shape (ndim,)."""
    _check_ndim(ndim)
    return _target(snap.pos_ned_m[row, :ndim].copy(), snap.vel_ned_m_s[row, :ndim].copy(),
                   snap.acc_ned_m_s2[row, :ndim].copy())


def snapshot_obstacles(snap: TrackSnapshot, ndim: int,
                       mask: npt.NDArray[np.bool_] | None = None,
                       cooperative: npt.NDArray[np.bool_] | None = None) -> Obstacles:
    """The obstacle-role rows (further restricted by ``mask``) as the planner's ``Obstacles``.

    ``cooperative`` (one bool per snapshot row, e.g. the fleet's source keys) marks the
    rows that are vehicles running the same safety filter (``Obstacles.cooperative``).

    ``radius_m`` is the inflated radius (shape radius + k sigma); for a polygon the
    reference point is the estimated position, the vertices are the message's, and
    ``radius_m`` holds the k-sigma inflation (the planner ignores it where a polygon is
    given). ``ids`` are the track ids, in row order.
    """
    _check_ndim(ndim)
    keep = snap.roles == "obstacle"
    if mask is not None:
        keep &= mask
    rows = np.flatnonzero(keep)
    if rows.size == 0:
        return Obstacles.empty(ndim)
    polygons = None
    if snap.has_polygons:
        polys = snap.polygons[rows]
        if any(p is not None for p in polys.tolist()):
            polygons = tuple(polys.tolist())
    return _obstacles(snap.pos_ned_m[rows, :ndim], snap.vel_ned_m_s[rows, :ndim],
                      snap.acc_ned_m_s2[rows, :ndim], snap.radius_m[rows], polygons,
                      tuple(snap.ids[rows].tolist()),
                      None if cooperative is None else np.asarray(cooperative[rows], bool))


# ------------------------------------------------------------------ list API
def to_target(estimate: TrackEstimate, ndim: int) -> TargetState:
    """The goal's (pos, vel, acc) as the planner's ``TargetState``, shape (ndim,)."""
    _check_ndim(ndim)
    return _target(estimate.pos_ned_m[:ndim].copy(), estimate.vel_ned_m_s[:ndim].copy(),
                   estimate.acc_ned_m_s2[:ndim].copy())


def to_obstacles(estimates: Sequence[TrackEstimate], ndim: int) -> Obstacles:
    """The obstacle-role estimates as the planner's ``Obstacles`` (see
    :func:`snapshot_obstacles` for the fields). Goal-role estimates are skipped."""
    _check_ndim(ndim)
    obs = [e for e in estimates if e.role == "obstacle"]
    if not obs:
        return Obstacles.empty(ndim)
    polys = tuple(e.polygon for e in obs)
    return _obstacles(np.stack([e.pos_ned_m[:ndim] for e in obs]),
                      np.stack([e.vel_ned_m_s[:ndim] for e in obs]),
                      np.stack([e.acc_ned_m_s2[:ndim] for e in obs]),
                      np.array([e.radius_m for e in obs]),
                      polys if any(p is not None for p in polys) else None,
                      tuple(e.track_id for e in obs))
