"""``apf-mav log info``: what one flight-log file holds, in a few lines (or JSON).

Duration and ticks, the channels and their message counts, the states the companion went
through (with the time in each), its failsafes (a BRAKE or PREEMPTED and the reason), the
smallest clearance the planner saw and when, and whether the goal was captured as the
companion saw it: its telemetry against its goal estimate, the position error below
``capture_radius_m`` and the velocity error below ``capture_speed_m_s`` (the scenario
defaults, 0.5 m and 0.5 m/s) from some tick to the end of the flight (its last ENGAGED
tick). The demo's ``summary.json`` judges the same criterion on the world's truth.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from apf_mav.log import files
from apf_mav.log.flight import FlightData

CAPTURE_RADIUS_M = 0.5
CAPTURE_SPEED_M_S = 0.5
FAILSAFE_STATES = ("BRAKE", "PREEMPTED")
ORDERLY = ("shutdown", "operator")  # a BRAKE for these is a stop, not a failsafe


def summarise(data: FlightData, capture_radius_m: float = CAPTURE_RADIUS_M,
              capture_speed_m_s: float = CAPTURE_SPEED_M_S) -> dict[str, Any]:
    """The summary as a JSON-ready dict."""
    seg = data.segment
    t = data.t()
    states: list[dict[str, Any]] = []
    failsafes: list[dict[str, Any]] = []
    for row, state in enumerate(data.state):
        if not states or states[-1]["state"] != state:
            if states:
                states[-1]["duration_s"] = _r(t[row] - states[-1]["t_s"])
            states.append({"state": state, "t_s": _r(t[row]), "tick": data.index[row],
                           "reason": data.reason[row]})
            reason = data.reason[row] or ""
            if state in FAILSAFE_STATES and not reason.startswith(ORDERLY):
                failsafes.append({"t_s": _r(t[row]), "tick": data.index[row],
                                  "state": state, "reason": data.reason[row]})
    if states:
        states[-1]["duration_s"] = _r(t[-1] - states[-1]["t_s"])
    clear = np.asarray(data.min_clearance, dtype=float)
    min_clear = None
    if np.isfinite(clear).any():
        row = int(np.nanargmin(np.where(np.isfinite(clear), clear, np.nan)))
        min_clear = {"m": _r(clear[row]), "t_s": _r(t[row]), "tick": data.index[row]}
    gaps = [f"{a + 1}..{b - 1}" for a, b in zip(data.index, data.index[1:], strict=False)
            if b != a + 1]
    return {
        "file": str(data.path),
        "vehicle": seg.start.get("vehicle"),
        "run_id": seg.start.get("run_id"),
        "segment": seg.segment,
        "other_segments": _siblings(data),
        "complete": seg.complete,
        "closed": None if seg.end is None else seg.end.get("reason"),
        "read_error": seg.error,
        "ticks": data.rows,
        "first_tick": data.index[0] if data.index else None,
        "last_tick": data.index[-1] if data.index else None,
        "dropped_ticks": gaps,
        "duration_s": _r(t[-1]) if data.rows else 0.0,
        "rate_hz": _r((data.rows - 1) / t[-1]) if data.rows > 1 and t[-1] > 0 else None,
        "channels": dict(sorted(data.counts.items())),
        "states": states,
        "failsafes": failsafes,
        "operator_commands": data.commands_in,
        "mavlink_commands": data.commands_out,
        "min_clearance": min_clear,
        "capture": _capture(data, capture_radius_m, capture_speed_m_s),
    }


def _r(x: float) -> float:
    return round(float(x), 3)


def _siblings(data: FlightData) -> list[int]:
    me = files.parse_name(data.path)
    if me is None:
        return []
    found = []
    for p in data.path.parent.glob(f"{files.PREFIX}{me[0]}_*_{me[1]}_*{files.SUFFIX}"):
        other = files.parse_name(p)
        if other is not None and other[1] == me[1] and other[2] != me[2]:
            found.append(other[2])
    return sorted(found)


def _capture(data: FlightData, radius: float, speed: float) -> dict[str, Any]:
    """Captured as the companion saw it, held to its last ENGAGED tick."""
    n = data.config.vehicle.ndim
    engaged = [r for r, s in enumerate(data.state) if s == "ENGAGED"]
    out: dict[str, Any] = {"captured": False, "capture_radius_m": radius,
                           "capture_speed_m_s": speed, "time_to_capture_s": None,
                           "final_position_error_m": None, "final_velocity_error_m_s": None}
    if not engaged:
        return out
    pos = np.asarray(data.pos, dtype=float)[:, :n]
    vel = np.asarray(data.vel, dtype=float)[:, :n]
    e_q = np.linalg.norm(pos - np.asarray(data.goal_pos, dtype=float), axis=1)
    e_v = np.linalg.norm(vel - np.asarray(data.goal_vel, dtype=float), axis=1)
    last = engaged[-1]
    out["final_position_error_m"] = _r(e_q[last]) if math.isfinite(e_q[last]) else None
    out["final_velocity_error_m_s"] = _r(e_v[last]) if math.isfinite(e_v[last]) else None
    inside = (e_q < radius) & (e_v < speed)
    since = None
    for r in range(engaged[0], last + 1):
        if not inside[r]:
            since = None
        elif since is None:
            since = r
    if since is not None:
        t = data.t()
        out["captured"] = True
        out["time_to_capture_s"] = _r(t[since] - t[engaged[0]])
    return out


def info_lines(s: dict[str, Any]) -> list[str]:
    """The summary for a terminal."""
    seg = f"segment {s['segment']}"
    if s["other_segments"]:
        seg += f" (others here: {', '.join(map(str, s['other_segments']))})"
    ended = (f"closed in order ({s['closed']})" if s["complete"] and s["closed"]
             else f"cut short: {s['read_error'] or 'no end record'}")
    lines = [f"{s['file']}",
             f"  vehicle {s['vehicle']}, run {s['run_id']}, {seg}, {ended}",
             f"  {s['ticks']} ticks ({s['first_tick']}..{s['last_tick']}) over "
             f"{s['duration_s']:.1f} s" + (f" at {s['rate_hz']:.1f} Hz" if s['rate_hz'] else "")
             + (f"; DROPPED ticks {', '.join(s['dropped_ticks'])}" if s["dropped_ticks"]
                else "; none dropped"),
             "  channels: " + ", ".join(f"{k} {v}" for k, v in s["channels"].items()),
             "  states: " + " -> ".join(
                 f"{x['state']} ({x['duration_s']:.1f} s)" for x in s["states"])]
    if s["failsafes"]:
        lines.append("  failsafes: " + "; ".join(
            f"t={f['t_s']:.1f}s {f['state']} ({f['reason'] or 'no reason'})"
            for f in s["failsafes"]))
    else:
        lines.append("  failsafes: none")
    lines.append(f"  commands: {s['operator_commands']} from the operator, "
                 f"{s['mavlink_commands']} MAVLink commands sent")
    mc = s["min_clearance"]
    lines.append("  min clearance: " + ("no obstacle in range of the field" if mc is None
                                        else f"{mc['m']:.2f} m at t={mc['t_s']:.1f} s "
                                             f"(tick {mc['tick']})"))
    c = s["capture"]
    if c["captured"]:
        lines.append(f"  captured: yes, {c['time_to_capture_s']:.1f} s after engaging "
                     f"(within {c['capture_radius_m']:g} m and {c['capture_speed_m_s']:g} "
                     "m/s of the goal estimate to the end of the flight)")
    else:
        err = c["final_position_error_m"]
        lines.append("  captured: no" + (f" (position error {err:.2f} m at the last engaged "
                                         "tick)" if err is not None else
                                         " (never engaged)"))
    return lines
