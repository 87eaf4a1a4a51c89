"""A flight log's ticks as columns: what ``log info`` summarises and ``log plot`` draws.

One row per tick, in order: time, state, the robot (telemetry), the goal and each
obstacle as the planner saw them (NaN where absent), the field's clearances, the
setpoint, the safety filter's activity. Obstacles are kept by track id.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from apf_mav.companion.config import CompanionConfig
from apf_mav.log import schemas as S
from apf_mav.log.reader import LoggedTick, Segment, logged_config, logged_ticks

NAN = math.nan


@dataclass(slots=True)
class ObstacleTrack:
    """One obstacle id over the rows it was seen in."""

    rows: list[int] = field(default_factory=list)
    pos: list[list[float]] = field(default_factory=list)
    radius_m: list[float] = field(default_factory=list)
    polygon: np.ndarray | None = None
    active_rows: list[int] = field(default_factory=list)
    clearance: dict[int, float] = field(default_factory=dict)


@dataclass(slots=True)
class FlightData:
    """The columns (``rows`` long) and what was counted while reading."""

    path: Path
    segment: Segment
    config: CompanionConfig
    index: list[int] = field(default_factory=list)
    wall_s: list[float] = field(default_factory=list)
    state: list[str] = field(default_factory=list)
    reason: list[str | None] = field(default_factory=list)
    pos: list[list[float]] = field(default_factory=list)  # NED, NaN without telemetry
    vel: list[list[float]] = field(default_factory=list)
    goal_pos: list[list[float]] = field(default_factory=list)  # plan dims, NaN: no goal
    goal_vel: list[list[float]] = field(default_factory=list)
    min_clearance: list[float] = field(default_factory=list)
    setpoint_vel: list[list[float]] = field(default_factory=list)  # NED, NaN: none sent
    mode: list[str | None] = field(default_factory=list)
    safety_rows: list[float] = field(default_factory=list)  # binding rows, NaN: no report
    safety_infeasible: list[bool] = field(default_factory=list)
    obstacles: dict[str, ObstacleTrack] = field(default_factory=dict)
    counts: Counter[str] = field(default_factory=Counter)
    commands_in: int = 0
    commands_out: int = 0

    @property
    def rows(self) -> int:
        return len(self.index)

    def t(self) -> np.ndarray:
        w = np.asarray(self.wall_s, dtype=float)
        return w - w[0] if w.size else w


def _vec(d: Any) -> list[float]:
    if not isinstance(d, dict):
        return [NAN, NAN, NAN]
    return [_num(d.get(k)) for k in ("x", "y", "z")]


def _num(v: Any) -> float:
    try:
        return float(v) if v is not None else NAN
    except (TypeError, ValueError):
        return NAN


def _pad(v: Any, n: int) -> list[float]:
    vals = [_num(x) for x in (v or [])][:n]
    return vals + [NAN] * (n - len(vals))


def read_flight(path: Path) -> FlightData:
    """Every tick of ``path`` as columns (:class:`~.reader.LogFormatError` on a file that
    is not a flight log)."""
    seg = Segment(path)
    ticks = logged_ticks(path, seg)
    first = next(ticks, None)
    data = FlightData(path, seg, logged_config(path, seg))
    if first is not None:
        _add(data, first)
        for t in ticks:
            _add(data, t)
    return data


def _add(data: FlightData, t: LoggedTick) -> None:
    n = data.config.vehicle.ndim
    row = data.rows
    for topic in t.one:
        data.counts[topic] += 1
    for topic, msgs in t.many.items():
        data.counts[topic] += len(msgs)
    tick = t.one.get(S.TOPIC_TICK, {})
    data.index.append(t.index)
    data.wall_s.append(_num(tick.get("wall_s")))
    dec = t.one.get(S.TOPIC_DECISION, {})
    data.state.append(str(dec.get("state", "?")))
    data.reason.append(dec.get("reason"))
    data.commands_out += len(dec.get("actions") or [])
    cmds = t.one.get(S.TOPIC_COMMANDS_IN)
    data.commands_in += len(cmds["samples"]) if cmds else 0
    tel = t.one.get(S.TOPIC_TELEMETRY)
    ok = tel is not None and bool(dec.get("position_ok", True))
    data.pos.append(_vec(tel.get("pos_ned_m")) if ok and tel else [NAN] * 3)
    data.vel.append(_vec(tel.get("vel_ned_m_s")) if ok and tel else [NAN] * 3)
    est = t.one.get(S.TOPIC_ESTIMATES, {})
    goal = est.get("goal")
    data.goal_pos.append(_pad(goal.get("pos_m"), n) if goal else [NAN] * n)
    data.goal_vel.append(_pad(goal.get("vel_m_s"), n) if goal else [NAN] * n)
    for o in est.get("obstacles") or []:
        track = data.obstacles.setdefault(str(o.get("id")), ObstacleTrack())
        track.rows.append(row)
        track.pos.append(_pad(o.get("pos_m"), n))
        track.radius_m.append(_num(o.get("radius_m")))
        poly = o.get("polygon") or []
        if poly and track.polygon is None:
            track.polygon = np.array([[_num(p.get("x")), _num(p.get("y"))] for p in poly])
    fld = t.one.get(S.TOPIC_FIELD)
    data.min_clearance.append(_num(fld.get("min_clearance_m")) if fld else NAN)
    data.mode.append(fld.get("mode") if fld else None)
    for o in (fld or {}).get("obstacles") or []:
        track = data.obstacles.setdefault(str(o.get("id")), ObstacleTrack())
        if o.get("active"):
            track.active_rows.append(row)
        track.clearance[row] = _num(o.get("clearance_m"))
    sp = t.one.get(S.TOPIC_SETPOINT)
    data.setpoint_vel.append(_vec(sp.get("vel_ned_m_s")) if sp else [NAN] * 3)
    saf = t.one.get(S.TOPIC_SAFETY)
    if saf is None:
        data.safety_rows.append(NAN)
        data.safety_infeasible.append(False)
    else:
        binding = len(saf.get("active_rows") or []) + len(saf.get("boundaries_active") or [])
        data.safety_rows.append(float(binding))
        data.safety_infeasible.append(bool(saf.get("infeasible")))


FLYING = ("ENGAGED", "BRAKE", "HANDOVER")


def flight_rows(data: FlightData) -> np.ndarray:
    """The rows to draw: from the first ENGAGED tick to the last tick the companion flew
    the vehicle (ENGAGED, BRAKE, HANDOVER) with a usable position; every row with one if
    it never engaged."""
    pos_ok = np.isfinite(np.asarray(data.pos, dtype=float).reshape(-1, 3)[:, 0])
    states = np.asarray(data.state)
    engaged = np.flatnonzero(states == "ENGAGED")
    if engaged.size:
        flying = np.isin(states, FLYING) & pos_ok
        last = int(np.flatnonzero(flying)[-1])
        rows = np.arange(int(engaged[0]), last + 1)
        return rows[pos_ok[rows]]
    return np.flatnonzero(pos_ok)
