"""``trajectory.png``: the one plotter, drawn like the paper's Figs. 7-17 (Yin et al. 2009).

Both the offline runner (``apf-mav scenario run``: a :class:`~apf_mav.sim.runner.RunResult`)
and the real-time demo (``apf-mav demo``: the world's ``trajectory.csv`` per vehicle) have
DESIGN.md's trajectory columns, so both are drawn by :func:`draw` from named columns:

The x-y plane (the paper's x1, x2): the goal's and the robot's trajectories, the robot's
position at every moving interval (dots, like the paper's discrete process; offline only),
labelled positions at marked times, obstacles drawn with their size at the marked times
and, at the step its repulsion first acts, its influence range (robot centre within
``R_obs + R_rob + rho_0``) dashed. Offline, the marked times are t = 0, the first step each
obstacle's repulsion is active (the paper's q3 at 0.9 s and q6 at 1.8 s in Fig. 12), each
change of the local-minimum mode, and the end; in the demo (which cannot see the
companion's repulsion), t = 0, the moment of the smallest clearance (with the robot's disc)
and the end. When everything fits, the axes are the paper's x1 in [0, 50], x2 in [0, 30].

Below the x-y plane, optional time-series panels (:class:`Panel`) share the time axis,
with the state changes as vertical lines: ``apf-mav log plot`` draws a flight log's
distance to the goal, clearances, speed and safety-filter activity that way
(:mod:`apf_mav.log.plot` only turns the log into columns). Values may be NaN where a row
has none (a track not yet seen): nothing is drawn there.

Matplotlib's Agg canvas on a bare ``Figure`` (no pyplot, no global state); nothing is
shown on screen. :func:`draw` returns the axes' ranges (:class:`Extent`).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from apf_mav.scenario import Scenario
    from apf_mav.sim.runner import RunResult

PAPER_XLIM = (0.0, 50.0)
PAPER_YLIM = (0.0, 30.0)
OBSTACLE_COLOURS = ("tab:red", "tab:purple", "tab:brown", "tab:olive", "tab:cyan")
VEHICLE_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:pink", "tab:gray")
Columns = Mapping[str, np.ndarray]


@dataclass(frozen=True, slots=True)
class ObstacleArt:
    """How to draw obstacle ``k`` (columns ``obs<k>_x``, ``obs<k>_y``)."""

    label: str
    radius_m: float
    vertices: np.ndarray | None = None  # convex polygon relative to the centre
    first_active: int | None = None  # row of the first active repulsion
    reach_m: float | None = None  # influence range of the robot centre (dashed)


@dataclass(frozen=True, slots=True)
class Panel:
    """A time series below the x-y plane: ``lines`` of (label, values per row)."""

    ylabel: str
    lines: Sequence[tuple[str, np.ndarray]]
    zero_line: bool = False
    step: bool = False  # draw as steps (counts)
    note: str = ""  # a line of text in the panel (e.g. why it is empty)


@dataclass(frozen=True, slots=True)
class Extent:
    """What :func:`draw` drew: the x-y axes' limits and the time range of the rows."""

    xlim: tuple[float, float]
    ylim: tuple[float, float]
    t_range: tuple[float, float]


@dataclass(frozen=True, slots=True)
class Figure2D:
    """Everything :func:`draw` draws. ``vehicles``: (name, columns) per robot, the
    obstacles' columns are read from the first."""

    vehicles: Sequence[tuple[str, Columns]]
    obstacles: Sequence[ObstacleArt]
    marks: Sequence[int]
    title: str
    note: str = ""
    robot_radius_m: float = 0.0
    disc_rows: Sequence[int] = ()  # rows where the robot's disc is drawn
    modes: Sequence[str] | None = None  # per row; a non-"field" mode is labelled
    step_labels: bool = True  # label marks "q<row>" (rows are planner steps)
    dots: bool = True  # a dot per row (the discrete process)
    panels: Sequence[Panel] = ()  # time series below the plane
    events: Sequence[tuple[int, str]] = ()  # (row, label): vertical lines in the panels


# ------------------------------------------------------------------ from the offline runner
def marked_steps(result: RunResult) -> list[int]:
    """Row indices to mark: the start, each obstacle's first active step, each change of
    the local-minimum mode, the end; a step within two rows of a kept one is dropped."""
    last = len(result.rows) - 1
    wanted = [0, last]
    wanted += [n for n in encounter_steps(result) if n is not None]
    wanted += [n for n in range(1, last + 1) if result.modes[n] != result.modes[n - 1]]
    kept: list[int] = []
    for n in wanted:
        if all(abs(n - k) > 2 for k in kept):
            kept.append(n)
    return sorted(kept)


def encounter_steps(result: RunResult) -> list[int | None]:
    """Per obstacle, the first step its repulsion is active (None when never)."""
    out: list[int | None] = []
    for k in range(result.active.shape[1]):
        hits = np.flatnonzero(result.active[:, k])
        out.append(int(hits[0]) if hits.size else None)
    return out


def _influence_m(result: RunResult) -> float:
    """The planner's influence distance rho_0 (the field the run used)."""
    return result.config.influence_range_m


def _obstacle_art(scenario: Scenario, first: Sequence[int | None] = (),
                  reach_extra_m: float | None = None) -> list[ObstacleArt]:
    from apf_mav.scenario import PolygonShape

    out = []
    for k, obs in enumerate(scenario.obstacles):
        verts = (np.asarray(obs.shape.vertices, float) if isinstance(obs.shape, PolygonShape)
                 else None)
        f = first[k] if k < len(first) else None
        out.append(ObstacleArt(obs.id, obs.radius_m, verts, f,
                               None if reach_extra_m is None else obs.radius_m + reach_extra_m))
    return out


def plot_trajectory(result: RunResult, path: Path) -> None:
    """Draw an offline run into the PNG file ``path`` (see the module docstring)."""
    cols = {name: result.column(name) for name in result.columns}
    t = cols["t"]
    s = result.summary
    draw(Figure2D(
        vehicles=[("robot", cols)],
        obstacles=_obstacle_art(result.scenario, encounter_steps(result),
                                result.config.vehicle.robot_radius_m + _influence_m(result)),
        marks=marked_steps(result), modes=result.modes,
        title=f"{s['scenario']} ({s['planner']}): robot and goal, t = 0 to {t[-1]:.1f} s, "
              f"dt = {result.scenario.spec.dt_s:g} s",
        note=f"at t = {t[-1]:.1f} s: position error {s['final_position_error_m']:.2f} m, "
             f"velocity error {s['final_velocity_error_m_s']:.2f} m/s; collisions "
             f"{s['collisions']}"), path)


# ------------------------------------------------------------------ from trajectory.csv
def read_columns(path: Path) -> dict[str, np.ndarray]:
    """A trajectory CSV as float columns by header name (empty dict for no rows)."""
    with open(path, encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def plot_world_csv(out: Path, names: Sequence[str], scenario: Scenario | None = None,
                   title: str = "demo") -> Path:
    """``out/trajectory.png`` from the world's ``trajectory.csv`` (one vehicle) or
    ``trajectory_<name>.csv`` (several); obstacle sizes from ``scenario``. Returns the
    PNG's path; ``ValueError`` when no CSV has a row."""
    vehicles = []
    for name in names:
        path = out / ("trajectory.csv" if len(names) == 1 else f"trajectory_{name}.csv")
        cols = read_columns(path)
        if cols:
            vehicles.append((name, cols))
    if not vehicles:
        raise ValueError(f"no trajectory rows in {out}")
    first = vehicles[0][1]
    clearance = first.get("min_clearance_m")
    last = len(first["t"]) - 1
    marks = [0, last]
    if clearance is not None and np.isfinite(clearance).any():
        i_min = int(np.nanargmin(np.where(np.isfinite(clearance), clearance, np.nan)))
        marks = sorted({0, i_min, last})
        disc_rows: list[int] = [i_min]
    else:
        disc_rows = []
    target = out / "trajectory.png"
    draw(Figure2D(
        vehicles=vehicles, obstacles=_obstacle_art(scenario) if scenario else [],
        marks=marks, disc_rows=disc_rows, step_labels=False, dots=False,
        robot_radius_m=scenario.spec.robot.radius_m if scenario else 0.0,
        title=f"{title}: real processes over Zenoh and MAVLink, t = 0 to "
              f"{first['t'][-1]:.1f} s"), target)
    return target


# ------------------------------------------------------------------ drawing
def _limits(fig: Figure2D) -> tuple[tuple[float, float], tuple[float, float]]:
    xs, ys = [], []
    for _, cols in fig.vehicles:
        xs += [cols["robot_x"], cols["goal_x"]]
        ys += [cols["robot_y"], cols["goal_y"]]
    cols = fig.vehicles[0][1]
    for k in range(1, len(fig.obstacles) + 1):
        xs.append(cols[f"obs{k}_x"])
        ys.append(cols[f"obs{k}_y"])
    x, y = np.concatenate(xs), np.concatenate(ys)
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    if not (x.size and y.size):
        return PAPER_XLIM, PAPER_YLIM
    if x.min() >= PAPER_XLIM[0] and x.max() <= PAPER_XLIM[1] and y.min() >= PAPER_YLIM[0] \
            and y.max() <= PAPER_YLIM[1]:
        return PAPER_XLIM, PAPER_YLIM
    pad = 0.08 * max(float(np.ptp(x)), float(np.ptp(y)), 1.0)
    return (float(x.min()) - pad, float(x.max()) + pad), (float(y.min()) - pad,
                                                          float(y.max()) + pad)


def _draw_obstacles(ax: Axes, fig: Figure2D) -> None:
    from matplotlib.patches import Circle, Polygon

    cols = fig.vehicles[0][1]
    t = cols["t"]
    for k, obs in enumerate(fig.obstacles, start=1):
        colour = OBSTACLE_COLOURS[(k - 1) % len(OBSTACLE_COLOURS)]
        ox, oy = cols[f"obs{k}_x"], cols[f"obs{k}_y"]
        ax.plot(ox, oy, ":", color=colour, lw=1.0, label=f"trajectory of {obs.label}")
        for idx, s in enumerate(fig.marks):
            centre = (float(ox[s]), float(oy[s]))
            if not (math.isfinite(centre[0]) and math.isfinite(centre[1])):
                continue  # not seen at that mark
            if obs.vertices is not None:
                ax.add_patch(Polygon(obs.vertices + np.array(centre), closed=True, fc=colour,
                                     ec="k", alpha=0.35))
            else:
                ax.add_patch(Circle(centre, obs.radius_m, fc=colour, ec="k", alpha=0.35))
            ax.annotate(f"{obs.label} t={t[s]:.1f}s", centre, fontsize=6, color=colour,
                        xytext=(3, -9 - 8 * (idx % 2)), textcoords="offset points")
        if obs.first_active is not None and obs.reach_m is not None \
                and math.isfinite(float(ox[obs.first_active])):
            s = obs.first_active
            ax.add_patch(Circle((float(ox[s]), float(oy[s])), obs.reach_m, fill=False,
                                ls="--", ec=colour, lw=0.8))
            ax.plot([], [], "--", color=colour, lw=0.8,
                    label=f"{obs.label}: influence range rho_0 (robot centre) at first "
                          "repulsion")


def _draw_vehicle(ax: Axes, fig: Figure2D, name: str, cols: Columns, colour: str,
                  single: bool) -> None:
    from matplotlib.patches import Circle

    t, rx, ry = cols["t"], cols["robot_x"], cols["robot_y"]
    gx, gy = cols["goal_x"], cols["goal_y"]
    who = "" if single else f" {name}"
    goal_colour = "tab:green" if single else colour
    ax.plot(gx, gy, "-" if single else "--", color=goal_colour, lw=1.5, alpha=1 if single
            else 0.6, label=f"trajectory of the goal{who}")
    ax.plot(rx, ry, "-", color=colour, lw=1.2, label=f"trajectory of the robot{who}")
    if fig.dots:
        ax.plot(rx, ry, ".", color=colour, ms=3)
    for idx, s in enumerate(fig.marks):
        ax.plot(rx[s], ry[s], "o", color=colour, ms=5)
        ax.plot(gx[s], gy[s], "*", color=goal_colour, ms=9)
        if not (math.isfinite(rx[s]) and math.isfinite(ry[s])):
            continue
        mode = "" if fig.modes is None or fig.modes[s] == "field" else f" ({fig.modes[s]})"
        label = f"q{s} t={t[s]:.1f}s{mode}" if fig.step_labels else f"t={t[s]:.1f}s"
        ax.annotate(label, (rx[s], ry[s]), fontsize=7, xytext=(-6, 6 + 9 * (idx % 3)),
                    textcoords="offset points", color=colour)
        moved = math.hypot(gx[-1] - gx[0], gy[-1] - gy[0]) > 0.5
        if (s == 0 or (s == len(t) - 1 and moved)) and math.isfinite(gx[s]) \
                and math.isfinite(gy[s]):  # a goal that stays: one label
            ax.annotate(f"goal t={t[s]:.1f}s", (gx[s], gy[s]), fontsize=7, xytext=(4, 4),
                        textcoords="offset points", color=goal_colour)
    for s in fig.disc_rows:
        if fig.robot_radius_m > 0 and s < len(t):
            ax.add_patch(Circle((rx[s], ry[s]), fig.robot_radius_m, color=colour, alpha=0.5))


def _draw_panels(axes: Sequence[Axes], fig: Figure2D) -> None:
    t = fig.vehicles[0][1]["t"]
    for ax, panel in zip(axes, fig.panels, strict=True):
        for label, values in panel.lines:
            if panel.step:
                ax.step(t, values, where="post", lw=1.0, label=label)
            else:
                ax.plot(t, values, lw=1.0, label=label)
        if panel.zero_line:
            ax.axhline(0.0, color="k", lw=0.6)
        for row, _ in fig.events:
            ax.axvline(float(t[row]), color="0.5", lw=0.5, ls=":")
        if panel.note:
            ax.text(0.5, 0.5, panel.note, transform=ax.transAxes, ha="center", va="center",
                    fontsize=7, color="0.4")
        ax.set_ylabel(panel.ylabel, fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3, alpha=0.5)
        if panel.lines:
            ax.legend(loc="upper right", fontsize=6, framealpha=0.8, ncol=3)
    if axes:
        top = axes[0]
        for row, label in fig.events:
            top.annotate(label, (float(t[row]), 1.0), xycoords=("data", "axes fraction"),
                         fontsize=5, rotation=90, va="top", ha="right", color="0.3")
        axes[-1].set_xlabel("t (s)")


def draw(fig: Figure2D, path: Path) -> Extent:
    """Draw ``fig`` into the PNG file ``path``; returns the ranges drawn."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = len(fig.panels)
    figure = Figure(figsize=(8.0, 5.2 + 1.6 * n), dpi=120)
    FigureCanvasAgg(figure)
    grid = figure.add_gridspec(1 + n, 1, height_ratios=[5.2] + [1.6] * n)
    ax = figure.add_subplot(grid[0])
    panel_axes: list[Axes] = []
    for i in range(n):
        panel_axes.append(figure.add_subplot(grid[1 + i],
                                             sharex=panel_axes[0] if panel_axes else None))
    single = len(fig.vehicles) == 1
    for i, (name, cols) in enumerate(fig.vehicles):
        _draw_vehicle(ax, fig, name, cols, VEHICLE_COLOURS[i % len(VEHICLE_COLOURS)], single)
    _draw_obstacles(ax, fig)
    xlim, ylim = _limits(fig)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x1 = north (m)")
    ax.set_ylabel("x2 = east (m)")
    ax.set_title(fig.title, fontsize=9)
    if fig.note:
        ax.text(0.99, 0.98, fig.note, transform=ax.transAxes, ha="right", va="top",
                fontsize=7)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.8)
    _draw_panels(panel_axes, fig)
    figure.tight_layout()
    figure.savefig(path)
    t = fig.vehicles[0][1]["t"]
    return Extent((float(xlim[0]), float(xlim[1])), (float(ylim[0]), float(ylim[1])),
                  (float(t[0]), float(t[-1])) if len(t) else (0.0, 0.0))
