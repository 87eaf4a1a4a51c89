"""``apf-mav log plot``: a flight log drawn by the one plotter (:mod:`apf_mav.sim.plot`).

This module only turns the log into the plotter's columns: the flight's rows
(:func:`~apf_mav.log.flight.flight_rows`), the robot from telemetry, the goal and every
obstacle as the planner saw them (by track id, NaN where not seen), marks at the start,
each obstacle's first active repulsion, the smallest clearance and the end; and four
panels: distance to the goal, clearances (the field's minimum and each obstacle's),
horizontal speed (measured and commanded) and the safety filter's binding rows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from apf_mav.core.planner import Planner
from apf_mav.log.flight import FlightData, flight_rows
from apf_mav.sim.plot import Extent, Figure2D, ObstacleArt, Panel, draw

_MARK_SPACING_S = 0.5


def _marks(t: np.ndarray, wanted: list[int]) -> list[int]:
    kept: list[int] = []
    for r in wanted:
        if all(abs(t[r] - t[k]) > _MARK_SPACING_S for k in kept):
            kept.append(r)
    return sorted(kept)


def figure(data: FlightData) -> Figure2D:
    """The flight's :class:`~apf_mav.sim.plot.Figure2D` (``ValueError``: nothing to draw)."""
    rows = flight_rows(data)
    if rows.size == 0:
        raise ValueError(f"{data.path}: no tick with a usable position to draw")
    n = data.config.vehicle.ndim
    where = {int(r): i for i, r in enumerate(rows)}  # log row -> plot row
    wall = np.asarray(data.wall_s, dtype=float)[rows]
    t = wall - wall[0]
    pos = np.asarray(data.pos, dtype=float)[rows]
    vel = np.asarray(data.vel, dtype=float)[rows]
    goal = np.asarray(data.goal_pos, dtype=float).reshape(-1, n)[rows]
    goal_vel = np.asarray(data.goal_vel, dtype=float).reshape(-1, n)[rows]
    cols: dict[str, np.ndarray] = {"t": t, "robot_x": pos[:, 0], "robot_y": pos[:, 1],
                                   "goal_x": goal[:, 0], "goal_y": goal[:, 1]}
    pc = data.config.planner_config
    robot_r = pc.vehicle.robot_radius_m
    reach = robot_r + Planner(pc, n).influence_range_m
    art: list[ObstacleArt] = []
    clear_lines: list[tuple[str, np.ndarray]] = []
    min_clear = np.asarray(data.min_clearance, dtype=float)[rows]
    wanted = [0, len(rows) - 1]
    for ident, track in data.obstacles.items():
        ox = np.full(len(rows), np.nan)
        oy = np.full(len(rows), np.nan)
        for r, p in zip(track.rows, track.pos, strict=True):
            if r in where:
                ox[where[r]], oy[where[r]] = p[0], p[1]
        if not np.isfinite(ox).any():
            continue  # never seen during the flight
        k = len(art) + 1
        cols[f"obs{k}_x"], cols[f"obs{k}_y"] = ox, oy
        active = [where[r] for r in track.active_rows if r in where]
        first = active[0] if active else None
        radius = float(np.nanmedian(np.asarray(track.radius_m, dtype=float)))
        art.append(ObstacleArt(ident, radius, track.polygon, first,
                               None if track.polygon is not None else radius + reach))
        if first is not None:
            wanted.append(first)
        c = np.full(len(rows), np.nan)
        for r, v in track.clearance.items():
            if r in where:
                c[where[r]] = v
        if np.isfinite(c).any():
            clear_lines.append((f"{ident}", c))
    if np.isfinite(min_clear).any():
        wanted.append(int(np.nanargmin(np.where(np.isfinite(min_clear), min_clear, np.nan))))
    dist = np.linalg.norm(pos[:, :n] - goal, axis=1)
    rel = np.linalg.norm(vel[:, :n] - goal_vel, axis=1)
    speed = np.linalg.norm(vel[:, :n], axis=1)
    cmd = np.linalg.norm(np.asarray(data.setpoint_vel, dtype=float)[rows][:, :n], axis=1)
    safety = np.asarray(data.safety_rows, dtype=float)[rows]
    states = [data.state[r] for r in rows]
    events = [(i, s) for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    panels = [
        Panel("to the goal", [("distance (m)", dist), ("relative speed (m/s)", rel)]),
        Panel("clearance (m)", [("min (field)", min_clear), *clear_lines], zero_line=True),
        Panel("speed (m/s)", [("measured", speed), ("commanded", cmd)]),
        Panel("safety filter", [("binding rows", safety)] if np.isfinite(safety).any()
              else [], step=True, note="" if np.isfinite(safety).any()
              else "no safety filter report in this log ([planner.safety] off)"),
    ]
    seg = data.segment
    note = (f"{data.config.vehicle.name}: {len(rows)} ticks, run "
            f"{seg.start.get('run_id', '?')[:8]} segment {seg.segment}")
    return Figure2D(vehicles=[("robot", cols)], obstacles=art, marks=_marks(t, wanted),
                    title=f"flight log: robot, goal and obstacles as the companion saw "
                          f"them, t = 0 to {t[-1]:.1f} s (horizontal speeds)",
                    note=note, robot_radius_m=robot_r, step_labels=False, dots=False,
                    panels=panels, events=events)


def plot_log(data: FlightData, out: Path) -> Extent:
    """Draw the flight into the PNG ``out``; returns the plotted ranges."""
    return draw(figure(data), out)
