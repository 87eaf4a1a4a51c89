"""One tick's (inputs, outputs) as the flight log's JSON messages (:mod:`.schemas`).

:class:`Encoder` runs on the log's writer thread, never on the tick's. It keeps what
spans ticks (the previous state, when the frame transform is due). The replay's inputs are
written exactly (:func:`exact`, :func:`vec3`, :func:`payload_fields`); :mod:`.decode`
reads them back into the very same :class:`~apf_mav.companion.tick.TickInputs`.
"""

from __future__ import annotations

import base64
import dataclasses
import enum
import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from apf_mav.companion.config import CompanionConfig
from apf_mav.companion.engagement import Action, State
from apf_mav.companion.sources import Received
from apf_mav.companion.tick import TickInputs, TickOutputs
from apf_mav.io.mavlink import Telemetry
from apf_mav.log import schemas as S
from apf_mav.log.common import (
    LOGGED_OBSTACLES,
    exact,
    logged_obstacles,
    obstacle_ids,
    shown,
    time_of,
    vec3,
)
from apf_mav.log.scene import Scene

Message = tuple[str, dict[str, Any]]

_WARN_STATES = (State.BRAKE, State.PREEMPTED)
LOG_INFO, LOG_WARNING, LOG_ERROR = 2, 3, 4  # foxglove.Log levels


def payload_fields(payload: bytes) -> dict[str, str]:
    """``{"text": ...}`` for UTF-8 (readable in Foxglove), else ``{"base64": ...}``."""
    try:
        return {"text": payload.decode("utf-8")}
    except UnicodeDecodeError:
        return {"base64": base64.b64encode(payload).decode("ascii")}


def samples(tick: int, received: Sequence[Received]) -> dict[str, Any]:
    return {"tick": tick, "samples": [{"key": k, "recv_wall_s": exact(t), **payload_fields(p)}
                                      for k, p, t in received]}


def telemetry_fields(tel: Telemetry) -> dict[str, Any]:
    """Every field of the snapshot; arrays as {x, y, z}, floats exact."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(tel):
        v = getattr(tel, f.name)
        if isinstance(v, np.ndarray):
            out[f.name] = vec3(v)
        elif isinstance(v, float):
            out[f.name] = exact(v)
        else:
            out[f.name] = v
    return out


def action_fields(a: Action) -> dict[str, Any]:
    return {"kind": a.kind, "mode": a.mode,
            "altitude_m": None if a.altitude_m is None else exact(a.altitude_m)}


def jsonable(value: Any) -> Any:
    """A report (dataclass, arrays, tuples, enums, numbers) as JSON values; non-finite
    floats become None."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, enum.Enum):
        return jsonable(value.value)
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return shown(float(value))
    return value if value is None or isinstance(value, str) else str(value)


def dumps(data: dict[str, Any]) -> bytes:
    """Compact JSON; a stray non-finite display value becomes null rather than invalid
    JSON (the exact fields carry theirs as strings already)."""
    try:
        return json.dumps(data, separators=(",", ":"), allow_nan=False).encode()
    except ValueError:
        return json.dumps(jsonable(data), separators=(",", ":"), allow_nan=False).encode()


def tick_config(cfg: CompanionConfig) -> dict[str, Any]:
    """What a replay needs of the config: every section but the link's and Zenoh's (which
    the tick does not read, and which may hold addresses and passwords), plus the Zenoh
    key prefix (the goal key)."""
    out = cfg.model_dump(mode="json", exclude={"mavlink", "zenoh"})
    out["zenoh"] = {"prefix": cfg.zenoh.prefix}
    return out


class Encoder:
    """Turns each tick into its messages (see :mod:`.schemas` for the channels)."""

    def __init__(self, cfg: CompanionConfig, scene_hz: float = 10.0) -> None:
        self.name = f"apf-mav/{cfg.vehicle.name}"
        self.scene = Scene(cfg, scene_hz) if scene_hz > 0 else None
        self._last_state: State | None = None

    def encode(self, inp: TickInputs, out: TickOutputs) -> list[Message]:
        k = inp.info.index
        msgs: list[Message] = [(S.TOPIC_TICK, self._tick(inp))]
        tel = inp.telemetry
        if tel is not None:
            msgs.append((S.TOPIC_TELEMETRY, {"tick": k, **telemetry_fields(tel)}))
        if inp.drained.tracks:
            msgs.append((S.TOPIC_TRACKS_IN, samples(k, inp.drained.tracks)))
        if inp.drained.commands:
            msgs.append((S.TOPIC_COMMANDS_IN, samples(k, inp.drained.commands)))
        d = out.decision
        actions = [action_fields(a) for a in d.actions]
        msgs.append((S.TOPIC_DECISION, {
            "tick": k, "state": d.state.value, "setpoint": d.setpoint.value,
            "reason": d.reason, "done": d.done, "actions": actions,
            "position_ok": out.position_ok, "heartbeat_ok": out.heartbeat_ok,
            "stop_setpoints": out.stop_setpoints}))
        sp = out.setpoint
        if sp is not None:
            msgs.append((S.TOPIC_SETPOINT, {
                "tick": k, "kind": d.setpoint.value, "vel_ned_m_s": vec3(sp.vel_ned_m_s),
                "acc_ned_m_s2": None if sp.acc_ned_m_s2 is None else vec3(sp.acc_ned_m_s2),
                "speed_m_s": float(np.linalg.norm(sp.vel_ned_m_s))}))
        if actions:
            msgs.append((S.TOPIC_COMMANDS_OUT, {"tick": k, "actions": actions}))
        vehicle = None if inp.telemetry is None else inp.telemetry.pos_ned_m
        msgs.append((S.TOPIC_ESTIMATES, self._estimates(k, out, vehicle)))
        if out.plan is not None:
            msgs.append((S.TOPIC_FIELD, self._field(k, out)))
            if out.plan.safety is not None:
                msgs.append((S.TOPIC_SAFETY, {"tick": k, **_as_dict(jsonable(out.plan.safety))}))
        msgs += self._events(inp, out)
        if self.scene is not None:
            msgs += self.scene.messages(inp, out)
        return msgs

    # ------------------------------------------------------------------ parts
    @staticmethod
    def _tick(inp: TickInputs) -> dict[str, Any]:
        i, c = inp.info, inp.clock
        return {"index": i.index, "deadline_s": exact(i.deadline_s),
                "started_s": exact(i.started_s), "skipped": i.skipped,
                "overruns_total": i.overruns_total, "skipped_total": i.skipped_total,
                "early": i.early, "mono_s": exact(c.mono_s), "wall_s": exact(c.wall_s),
                "autopilot_alive": inp.autopilot_alive, "shutdown": inp.shutdown,
                "telemetry": inp.telemetry is not None,
                "tracks_in": len(inp.drained.tracks),
                "commands_in": len(inp.drained.commands)}

    @staticmethod
    def _estimates(k: int, out: TickOutputs, vehicle_m: np.ndarray | None) -> dict[str, Any]:
        v = out.view
        goal = None if v.goal is None else {"pos_m": v.goal.pos_m.tolist(),
                                            "vel_m_s": v.goal.vel_m_s.tolist(),
                                            "acc_m_s2": v.goal.acc_m_s2.tolist()}
        o = v.obstacles
        ids = obstacle_ids(o.ids, len(o))
        polys = o.polygons or (None,) * len(o)
        pos, vel, acc, rad = o.pos_m, o.vel_m_s, o.acc_m_s2, o.radius_m
        if len(o) > LOGGED_OBSTACLES:  # the nearest only (the common case stays as cheap)
            keep = logged_obstacles(o.pos_m, vehicle_m)
            pos, vel, acc, rad = pos[keep], vel[keep], acc[keep], rad[keep]
            ids = [ids[j] for j in keep.tolist()]
            polys = tuple(polys[j] for j in keep.tolist())
        obstacles = [{"id": i, "pos_m": p, "vel_m_s": vv, "acc_m_s2": a, "radius_m": r,
                      "polygon": [] if poly is None else
                      [{"x": x, "y": y} for x, y in np.asarray(poly).tolist()]}
                     for i, p, vv, a, r, poly in zip(ids, pos.tolist(), vel.tolist(),
                                                     acc.tolist(), rad.tolist(), polys,
                                                     strict=True)]
        return {"tick": k, "t_s": exact(v.t_s), "goal": goal,
                "goal_pos_ned_m": None if v.goal_pos_ned_m is None else vec3(v.goal_pos_ned_m),
                "obstacles": obstacles, "goal_tracks": v.goal_tracks,
                "obstacle_tracks": v.obstacle_tracks, "fleet_tracks": v.fleet_tracks}

    @staticmethod
    def _field(k: int, out: TickOutputs) -> dict[str, Any]:
        plan = out.plan
        if plan is None:
            raise ValueError("no plan this tick")
        ids = obstacle_ids(out.view.obstacles.ids, len(out.view.obstacles))
        active = np.asarray(plan.active, dtype=bool).tolist()
        clearance = np.asarray(plan.clearance_m, dtype=np.float64).tolist()
        per = [{"id": i, "active": active[j] if j < len(active) else False,
                "clearance_m": shown(clearance[j]) if j < len(clearance) else None}
               for j, i in enumerate(ids)]
        return {"tick": k, "mode": plan.mode, "converged": bool(plan.converged),
                "repulsing": int(plan.repulsing),
                "min_clearance_m": shown(plan.min_clearance_m),
                "vel_cmd_m_s": plan.vel_cmd_m_s.tolist(),
                "acc_cmd_m_s2": plan.acc_cmd_m_s2.tolist(), "force_n": plan.force_n.tolist(),
                "robot_acc_m_s2": plan.robot_acc_m_s2.tolist(),
                "speed_cmd_m_s": float(np.linalg.norm(plan.vel_cmd_m_s)), "obstacles": per}

    def _events(self, inp: TickInputs, out: TickOutputs) -> list[Message]:
        k, d = inp.info.index, out.decision
        stamp = time_of(inp.clock.wall_s)
        lines: list[tuple[int, str]] = []
        msgs: list[Message] = []
        if d.state != self._last_state:
            prev = self._last_state.value if self._last_state else None
            msgs.append((S.TOPIC_STATE, {"tick": k, "from": prev, "to": d.state.value,
                                         "reason": d.reason}))
            lines.append((LOG_WARNING if d.state in _WARN_STATES else LOG_INFO,
                          f"state {prev or '-'} -> {d.state.value}"
                          + (f" ({d.reason})" if d.reason else "")))
            self._last_state = d.state
        for key, payload, _ in inp.drained.commands:
            lines.append((LOG_INFO, f"operator command on {key}: {payload[:80]!r}"))
        for a in d.actions:
            lines.append((LOG_INFO, f"MAVLink command: {a.kind}"
                          + (f" {a.mode}" if a.mode else "")
                          + (f" {a.altitude_m:g} m" if a.altitude_m is not None else "")))
        for level, text in lines:
            msgs.append((S.TOPIC_EVENTS, {"timestamp": stamp, "level": level,
                                          "message": f"tick {k}: {text}", "name": self.name,
                                          "file": "", "line": 0}))
        return msgs


def _as_dict(value: Any) -> dict[str, Any]:
    return value if isinstance(value, dict) else {"report": value}
