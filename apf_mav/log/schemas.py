"""The flight log's channels: topics, schema names and their JSON Schemas.

Every channel is JSON (message encoding ``json``, schema encoding ``jsonschema``), so
Foxglove plots any numeric field directly (``/apf/telemetry.pos_ned_m.x``). The 3-D scene
uses Foxglove's well-known schemas by name (``foxglove.SceneUpdate``,
``foxglove.PoseInFrame``, ``foxglove.FrameTransform``; the events are ``foxglove.Log``);
the schemas written here describe exactly the fields the log fills.

Floats that must come back bit for bit (the replay's inputs: ``/apf/tick``,
``/apf/telemetry``, ``/apf/tracks_in``, ``/apf/commands_in``) are JSON numbers written
with Python's shortest round-trip repr; a non-finite one (a broken link's telemetry, which
the tick refuses) is the string ``"nan"``, ``"inf"`` or ``"-inf"``. Display values that
are not finite (``min_clearance_m`` without obstacles) are ``null``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

LOG_SCHEMA = "apf-mav/flightlog/1"
META_START = "apf-mav"  # MCAP metadata record written when a file is opened
META_END = "apf-mav.end"  # ... and when it is closed (absent: the file was cut short)
FRAME_NED = "ned"  # local NED, metres (the vehicle's origin)
FRAME_ENU = "enu"  # z up: Foxglove's 3-D view looks right from here

Schema = dict[str, Any]
NULLABLE = "x-nullable"  # our mark (JSON Schema ignores unknown keywords)

NUM: Schema = {"type": "number"}
INT: Schema = {"type": "integer"}
STR: Schema = {"type": "string"}
BOOL: Schema = {"type": "boolean"}


def nullable(s: Schema) -> Schema:
    """``s``, whose value may also be ``null``. Foxglove's JSON Schema reader knows one
    ``type`` per field (no ``anyOf``, no type lists, no ``null``), and a JSON null in a
    message is just an absent value to it."""
    return {**s, "description": "null when absent", NULLABLE: True}


def obj(props: dict[str, Schema], title: str | None = None, desc: str = "") -> Schema:
    out: Schema = {"type": "object", "properties": props,
                   "required": [k for k, v in props.items() if not v.get(NULLABLE)]}
    if title:
        out["title"] = title
    if desc:
        out["description"] = desc
    return out


def arr(items: Schema) -> Schema:
    return {"type": "array", "items": items}


VEC3 = obj({"x": NUM, "y": NUM, "z": NUM})
NVEC = arr(NUM)  # a plan's n-vector (2-D: north, east)
TIME = obj({"sec": INT, "nsec": INT}, "time")
QUAT = obj({"x": NUM, "y": NUM, "z": NUM, "w": NUM})
POSE = obj({"position": VEC3, "orientation": QUAT})
COLOR = obj({"r": NUM, "g": NUM, "b": NUM, "a": NUM})
ACTION = obj({"kind": STR, "mode": nullable(STR), "altitude_m": nullable(NUM)})
SAMPLE: Schema = {"type": "object", "required": ["key", "recv_wall_s"], "properties": {
    "key": STR, "recv_wall_s": NUM,
    "text": {"type": "string", "description": "the payload, when it is UTF-8"},
    "base64": {"type": "string", "description": "the payload's bytes, otherwise"}}}

TICK = obj({
    "index": INT, "deadline_s": NUM, "started_s": NUM, "skipped": INT,
    "overruns_total": INT, "skipped_total": INT, "early": BOOL, "mono_s": NUM,
    "wall_s": NUM, "autopilot_alive": BOOL, "shutdown": BOOL, "telemetry": BOOL, "tracks_in": INT,
    "commands_in": INT}, "apf_mav.Tick",
    "the tick's inputs besides telemetry and samples (TickInfo, ClockReading, flags)")



def _field_schema(annotation: str) -> Schema:
    base = annotation.replace(" | None", "").strip()
    if base in ("np.ndarray", "ndarray"):
        out = VEC3
    else:
        out = {"float": NUM, "int": INT, "bool": BOOL}.get(base, STR)
    return nullable(out) if "None" in annotation else out


def _telemetry_schema() -> Schema:
    from apf_mav.io.mavlink import Telemetry

    props = {"tick": INT}
    props.update({f.name: _field_schema(str(f.type)) for f in fields(Telemetry)})
    return obj(props, "apf_mav.Telemetry", "the link's Telemetry snapshot the tick read, "
               "every field (vectors in local NED; null where the link had no value)")


TELEMETRY = _telemetry_schema()

SAMPLES = obj({"tick": INT, "samples": arr(SAMPLE)}, "apf_mav.Samples",
              "raw samples drained this tick: key, payload, receive time (UNIX s)")

DECISION = obj({
    "tick": INT, "state": STR, "setpoint": STR, "reason": nullable(STR), "done": BOOL,
    "actions": arr(ACTION), "position_ok": BOOL, "heartbeat_ok": nullable(BOOL),
    "stop_setpoints": BOOL}, "apf_mav.Decision", "what the engagement machine decided")

SETPOINT = obj({"tick": INT, "kind": STR, "vel_ned_m_s": VEC3,
                "acc_ned_m_s2": nullable(VEC3), "speed_m_s": NUM}, "apf_mav.Setpoint",
               "the velocity setpoint sent (local NED) with its feed-forward")

POINT2 = obj({"x": NUM, "y": NUM})
ESTIMATE_OBSTACLE = obj({"id": STR, "pos_m": NVEC, "vel_m_s": NVEC, "acc_m_s2": NVEC,
                         "radius_m": NUM, "polygon": arr(POINT2)})
ESTIMATES = obj({
    "tick": INT, "t_s": NUM,
    "goal": nullable(obj({"pos_m": NVEC, "vel_m_s": NVEC, "acc_m_s2": NVEC})),
    "goal_pos_ned_m": nullable(VEC3), "obstacles": arr(ESTIMATE_OBSTACLE),
    "goal_tracks": INT, "obstacle_tracks": INT, "fleet_tracks": INT},
    "apf_mav.Estimates", "the goal and obstacles as the planner saw them (track table, "
    "predicted to t_s)")

FIELD = obj({
    "tick": INT, "mode": STR, "converged": BOOL, "repulsing": INT,
    "min_clearance_m": nullable(NUM), "vel_cmd_m_s": NVEC, "acc_cmd_m_s2": NVEC,
    "force_n": NVEC, "robot_acc_m_s2": NVEC, "speed_cmd_m_s": NUM,
    "obstacles": arr(obj({"id": STR, "active": BOOL, "clearance_m": NUM}))},
    "apf_mav.Field", "the planner's step flown this tick, with each obstacle's clearance "
    "and whether its repulsion acts")

SAFETY = obj({
    "tick": INT, "acc_m_s2": NVEC, "active_rows": arr(INT), "infeasible": BOOL,
    "fallback": BOOL, "min_barrier": nullable(NUM), "boundaries_active": arr(STR),
    "stage": STR, "modified": BOOL, "rows": INT, "infeasible_ticks": INT, "ticks": INT},
    "apf_mav.Safety", "the safety filter's report (PlanStep.safety); fields as the "
    "filter gives them")

COMMANDS_OUT = obj({"tick": INT, "actions": arr(ACTION)}, "apf_mav.Commands",
                   "MAVLink commands the tick sent (non-blocking)")

STATE = obj({"tick": INT, "from": nullable(STR), "to": STR, "reason": nullable(STR)},
            "apf_mav.StateChange", "a change of the engagement state")

LOG = obj({"timestamp": TIME, "level": INT, "message": STR, "name": STR, "file": STR,
           "line": INT}, "foxglove.Log")

POSE_IN_FRAME = obj({"timestamp": TIME, "frame_id": STR, "pose": POSE},
                    "foxglove.PoseInFrame")

FRAME_TRANSFORM = obj({"timestamp": TIME, "parent_frame_id": STR, "child_frame_id": STR,
                       "translation": VEC3, "rotation": QUAT}, "foxglove.FrameTransform")

_SPHERE = obj({"pose": POSE, "size": VEC3, "color": COLOR})
_ARROW = obj({"pose": POSE, "shaft_length": NUM, "shaft_diameter": NUM, "head_length": NUM,
              "head_diameter": NUM, "color": COLOR})
_LINE = obj({"type": INT, "pose": POSE, "thickness": NUM, "scale_invariant": BOOL,
             "points": arr(VEC3), "color": COLOR, "colors": arr(COLOR), "indices": arr(INT)})
_TEXT = obj({"pose": POSE, "billboard": BOOL, "font_size": NUM, "scale_invariant": BOOL,
             "color": COLOR, "text": STR})
_UNUSED = arr({"type": "object", "properties": {}})
ENTITY = obj({
    "timestamp": TIME, "frame_id": STR, "id": STR, "lifetime": TIME, "frame_locked": BOOL,
    "metadata": arr(obj({"key": STR, "value": STR})), "arrows": arr(_ARROW),
    "cubes": _UNUSED, "spheres": arr(_SPHERE), "cylinders": _UNUSED, "lines": arr(_LINE),
    "triangles": _UNUSED, "texts": arr(_TEXT), "models": _UNUSED}, "foxglove.SceneEntity")
SCENE_UPDATE = obj({"deletions": arr(obj({"timestamp": TIME, "type": INT, "id": STR})),
                    "entities": arr(ENTITY)}, "foxglove.SceneUpdate")


@dataclass(frozen=True, slots=True)
class Channel:
    topic: str
    schema: Schema

    @property
    def schema_name(self) -> str:
        return str(self.schema["title"])


# the replay's inputs
TOPIC_TICK = "/apf/tick"
TOPIC_TELEMETRY = "/apf/telemetry"
TOPIC_TRACKS_IN = "/apf/tracks_in"
TOPIC_COMMANDS_IN = "/apf/commands_in"
# what the tick decided and sent
TOPIC_DECISION = "/apf/decision"
TOPIC_SETPOINT = "/apf/setpoint"
TOPIC_COMMANDS_OUT = "/apf/commands_out"
TOPIC_STATE = "/apf/state"
TOPIC_EVENTS = "/apf/events"
# what the planner saw and did
TOPIC_ESTIMATES = "/apf/estimates"
TOPIC_FIELD = "/apf/field"
TOPIC_SAFETY = "/apf/safety"
# Foxglove's 3-D panel
TOPIC_SCENE = "/viz/scene"
TOPIC_ROBOT = "/viz/robot"
TOPIC_GOAL = "/viz/goal"
TOPIC_TF = "/viz/tf"

CHANNELS: tuple[Channel, ...] = (
    Channel(TOPIC_TICK, TICK), Channel(TOPIC_TELEMETRY, TELEMETRY),
    Channel(TOPIC_TRACKS_IN, SAMPLES), Channel(TOPIC_COMMANDS_IN, SAMPLES),
    Channel(TOPIC_DECISION, DECISION), Channel(TOPIC_SETPOINT, SETPOINT),
    Channel(TOPIC_COMMANDS_OUT, COMMANDS_OUT), Channel(TOPIC_STATE, STATE),
    Channel(TOPIC_EVENTS, LOG), Channel(TOPIC_ESTIMATES, ESTIMATES),
    Channel(TOPIC_FIELD, FIELD), Channel(TOPIC_SAFETY, SAFETY),
    Channel(TOPIC_SCENE, SCENE_UPDATE), Channel(TOPIC_ROBOT, POSE_IN_FRAME),
    Channel(TOPIC_GOAL, POSE_IN_FRAME), Channel(TOPIC_TF, FRAME_TRANSFORM),
)
SCENE_TOPICS = (TOPIC_SCENE, TOPIC_ROBOT, TOPIC_GOAL, TOPIC_TF)
