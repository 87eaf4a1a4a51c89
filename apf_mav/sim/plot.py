"""``trajectory.png``: a run drawn like the paper's Figs. 7-17 (Yin et al. 2009).

The x-y plane (the paper's x1, x2): the goal's and the robot's trajectories, the robot's
position at every moving interval (dots, like the paper's discrete process), labelled
positions ``q<step>`` at marked times, obstacles drawn with their size at the marked
times and, at the step its repulsion first acts, its influence range (robot centre within
``R_obs + R_rob + rho_0``) dashed. The marked times are t = 0, the first step each
obstacle's repulsion is active (the paper's q3 at 0.9 s and q6 at 1.8 s in Fig. 12), each
change of the local-minimum mode, and the end. When everything fits, the axes
are the paper's x1 in [0, 50], x2 in [0, 30].

Matplotlib's Agg canvas on a bare ``Figure`` (no pyplot, no global state); nothing is
shown on screen.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from apf_mav.sim.runner import RunResult

PAPER_XLIM = (0.0, 50.0)
PAPER_YLIM = (0.0, 30.0)
OBSTACLE_COLOURS = ("tab:red", "tab:purple", "tab:brown", "tab:olive", "tab:cyan")


def marked_steps(result: RunResult) -> list[int]:
    """Row indices to mark: the start, each obstacle's first active step, each change of
    the local-minimum mode, the end; a step within two rows of a kept one is dropped."""
    last = len(result.rows) - 1
    wanted = [0, last]
    for k in range(result.active.shape[1]):
        hits = np.flatnonzero(result.active[:, k])
        if hits.size:
            wanted.append(int(hits[0]))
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


def _limits(result: RunResult) -> tuple[tuple[float, float], tuple[float, float]]:
    xs = [result.column("robot_x"), result.column("goal_x")]
    ys = [result.column("robot_y"), result.column("goal_y")]
    for k in range(1, len(result.scenario.obstacles) + 1):
        xs.append(result.column(f"obs{k}_x"))
        ys.append(result.column(f"obs{k}_y"))
    x, y = np.concatenate(xs), np.concatenate(ys)
    if x.min() >= PAPER_XLIM[0] and x.max() <= PAPER_XLIM[1] and y.min() >= PAPER_YLIM[0] \
            and y.max() <= PAPER_YLIM[1]:
        return PAPER_XLIM, PAPER_YLIM
    pad = 0.08 * max(float(np.ptp(x)), float(np.ptp(y)), 1.0)
    return (float(x.min()) - pad, float(x.max()) + pad), (float(y.min()) - pad,
                                                          float(y.max()) + pad)


def _draw_obstacles(ax: Axes, result: RunResult, steps: list[int]) -> None:
    from matplotlib.patches import Circle, Polygon

    from apf_mav.scenario import PolygonShape

    cfg = result.config
    rho0 = {"yin2009": cfg.rho_0, "khatib1986": cfg.khatib_rho_0,
            "ge_cui2002": cfg.gecui_rho_0}[result.config.name]
    t = result.column("t")
    encounters = encounter_steps(result)
    for k, obs in enumerate(result.scenario.obstacles, start=1):
        colour = OBSTACLE_COLOURS[(k - 1) % len(OBSTACLE_COLOURS)]
        ox, oy = result.column(f"obs{k}_x"), result.column(f"obs{k}_y")
        ax.plot(ox, oy, ":", color=colour, lw=1.0, label=f"trajectory of {obs.id}")
        for idx, s in enumerate(steps):
            centre = (float(ox[s]), float(oy[s]))
            if isinstance(obs.shape, PolygonShape):
                verts = np.asarray(obs.shape.vertices, float) + np.array(centre)
                ax.add_patch(Polygon(verts, closed=True, fc=colour, ec="k", alpha=0.35))
            else:
                ax.add_patch(Circle(centre, obs.radius_m, fc=colour, ec="k", alpha=0.35))
            ax.annotate(f"{obs.id} t={t[s]:.1f}s", centre, fontsize=6, color=colour,
                        xytext=(3, -9 - 8 * (idx % 2)), textcoords="offset points")
        first = encounters[k - 1]
        if first is not None:
            reach = obs.radius_m + cfg.robot_radius_m + rho0
            ax.add_patch(Circle((float(ox[first]), float(oy[first])), reach, fill=False,
                                ls="--", ec=colour, lw=0.8))
        ax.plot([], [], "--", color=colour, lw=0.8,
                label=f"{obs.id}: influence range rho_0 (robot centre) at first repulsion")


def plot_trajectory(result: RunResult, path: Path) -> None:
    """Draw ``result`` into the PNG file ``path`` (see the module docstring)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    steps = marked_steps(result)
    t = result.column("t")
    rx, ry = result.column("robot_x"), result.column("robot_y")
    gx, gy = result.column("goal_x"), result.column("goal_y")
    fig = Figure(figsize=(8.0, 5.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(gx, gy, "-", color="tab:green", lw=1.5, label="trajectory of the goal")
    ax.plot(rx, ry, "-", color="tab:blue", lw=1.2, label="trajectory of the robot")
    ax.plot(rx, ry, ".", color="tab:blue", ms=3)
    _draw_obstacles(ax, result, steps)
    for idx, s in enumerate(steps):
        ax.plot(rx[s], ry[s], "o", color="tab:blue", ms=5)
        ax.plot(gx[s], gy[s], "*", color="tab:green", ms=9)
        mode = "" if result.modes[s] == "field" else f" ({result.modes[s]})"
        ax.annotate(f"q{s} t={t[s]:.1f}s{mode}", (rx[s], ry[s]), fontsize=7,
                    xytext=(-6, 6 + 9 * (idx % 3)), textcoords="offset points",
                    color="tab:blue")
        if s in (0, len(t) - 1):
            ax.annotate(f"goal t={t[s]:.1f}s", (gx[s], gy[s]), fontsize=7,
                        xytext=(4, 4), textcoords="offset points", color="tab:green")
    xlim, ylim = _limits(result)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x1 (m)")
    ax.set_ylabel("x2 (m)")
    summary = result.summary
    ax.set_title(f"{summary['scenario']} ({summary['planner']}): robot and goal, t = 0 to "
                 f"{t[-1]:.1f} s, dt = {result.scenario.spec.dt_s:g} s", fontsize=9)
    ax.text(0.99, 0.98, f"at t = {t[-1]:.1f} s: position error "
            f"{summary['final_position_error_m']:.2f} m, velocity error "
            f"{summary['final_velocity_error_m_s']:.2f} m/s; collisions "
            f"{summary['collisions']}", transform=ax.transAxes, ha="right", va="top",
            fontsize=7)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    fig.savefig(path)
