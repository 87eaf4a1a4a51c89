"""The companion's configuration: ``config/companion.toml``, typed, frozen and validated.

Every table refuses unknown keys by name (pydantic ``extra='forbid'``) and every number is
range checked; :func:`apf_mav.companion.preflight.load_config` reports *all* problems at
once, each with its dotted key path and the allowed range (``planner.vehicle.mass:
planner.vehicle.mass = -1.0 is out of range: allowed 0 < value (finite)``). The file is
documented field by field in ``config/companion.toml``.

Secrets never need to sit in the file. Any string value may reference the environment:
``"${NAME}"`` is replaced by ``$NAME`` (an error naming the key if it is unset) and
``"${NAME:-fallback}"`` by ``$NAME`` or the fallback; a value that comes out empty is
treated as absent (the key takes its default). So the shipped config says
``signing_key_file = "${APF_MAV_SIGNING_KEY_FILE:-}"``: unsigned unless the environment
(e.g. the systemd unit's ``EnvironmentFile``) names a key file.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from apf_mav.companion.authority import (
    CommandAuthority,
    CommandsSection,
    command_authority,
    commands_problems,
    operator_acl,
)
from apf_mav.companion.goal_gate import GoalSection
from apf_mav.companion.interop_sections import GeodeticSection, YawSection
from apf_mav.companion.sections import (
    EngageSection,
    FailsafeSection,
    LogSection,
    LoopSection,
    StatusSection,
    Strict,
    VehicleSection,
)
from apf_mav.core.params import PlannerConfig, PlannerConfigError
from apf_mav.estimation.config import EstimationConfig
from apf_mav.io.mavlink import LinkSettings
from apf_mav.io.ros2.config import Ros2Settings
from apf_mav.io.zenoh_settings import ZenohSettings

__all__ = ["CommandsSection", "CompanionConfig", "ConfigError", "EngageSection",
           "FailsafeSection", "GoalSection", "LogSection", "LoopSection", "StatusSection",
           "VehicleSection", "config_from_dict", "read_toml"]


class CompanionConfig(Strict):
    """The whole ``companion.toml``. ``planner`` is validated by the core's
    :meth:`PlannerConfig.from_mapping` (errors carry the ``planner.<section>.<key>`` path)
    and kept as the validated :class:`PlannerConfig` in :attr:`planner_config`.

    ``[[commands.operators]]`` (and no hand-written ``[zenoh.access_control]``) becomes the
    session's access control here (:func:`~apf_mav.companion.authority.operator_acl`), so
    :attr:`zenoh` is what the companion opens."""

    vehicle: VehicleSection
    mavlink: LinkSettings = Field(default_factory=lambda: LinkSettings.model_validate({}))
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)
    planner: dict[str, Any] = Field(default_factory=dict)
    estimation: EstimationConfig = Field(default_factory=EstimationConfig)
    loop: LoopSection = Field(default_factory=LoopSection)
    engage: EngageSection = Field(default_factory=EngageSection)
    failsafe: FailsafeSection = Field(default_factory=FailsafeSection)
    status: StatusSection = Field(default_factory=StatusSection)
    log: LogSection = Field(default_factory=LogSection)
    commands: CommandsSection = Field(default_factory=CommandsSection)
    goal: GoalSection = Field(default_factory=GoalSection)
    geodetic: GeodeticSection = Field(default_factory=GeodeticSection)
    yaw: YawSection = Field(default_factory=YawSection)
    ros2: Ros2Settings = Field(default_factory=Ros2Settings)

    @field_validator("planner")
    @classmethod
    def _check_planner(cls, v: dict[str, Any]) -> dict[str, Any]:
        PlannerConfig.from_mapping(v)  # raises ValueError naming the key
        return v

    @model_validator(mode="after")
    def _check_relations(self) -> CompanionConfig:
        if self.estimation.ndim < self.vehicle.ndim:
            raise ValueError(f"estimation.ndim ({self.estimation.ndim}) must be at least "
                             f"vehicle.ndim ({self.vehicle.ndim})")
        period = 1.0 / self.loop.rate_hz
        if self.failsafe.goal_stale_s < period:
            raise ValueError(f"failsafe.goal_stale_s ({self.failsafe.goal_stale_s:g} s) must "
                             f"be at least one loop period ({period:g} s)")
        if self.goal.reacquire_after_s <= self.failsafe.goal_stale_s + period:
            raise ValueError(
                f"goal.reacquire_after_s: {self.goal.reacquire_after_s:g} s must be longer "
                f"than failsafe.goal_stale_s + one loop period "
                f"({self.failsafe.goal_stale_s + period:g} s), so the companion has braked "
                "before another goal may be taken")
        for loc, msg in commands_problems(self.commands, self.zenoh):
            raise ValueError(f"{loc}: {msg}")
        if self.commands.operators:
            if self.zenoh.access_control is not None:
                raise ValueError("commands.operators: name the operators here or write your "
                                 "own zenoh.access_control, not both (with your own, let "
                                 "only the operators' subjects put on the command key)")
            acl = operator_acl(self.zenoh.prefix, self.vehicle.name, self.commands.operators,
                               self.status.fleet_subscribe)
            return self.model_copy(update={"zenoh": self.zenoh.model_copy(
                update={"access_control": acl})})
        return self

    @property
    def planner_config(self) -> PlannerConfig:
        return PlannerConfig.from_mapping(self.planner)

    @property
    def command_authority(self) -> CommandAuthority:
        """Who may send operator commands (:mod:`apf_mav.companion.authority`)."""
        key = f"{self.zenoh.prefix}/{self.vehicle.name}/command"
        return command_authority(self.commands, self.zenoh, key)


class ConfigError(ValueError):
    """A config that cannot be used. ``problems`` lists ``(key.path, message)``."""

    def __init__(self, source: str, problems: list[tuple[str, str]]) -> None:
        self.source = source
        self.problems = problems
        lines = "\n".join(f"  {loc}: {msg}" for loc, msg in problems)
        super().__init__(f"{source}: invalid companion config:\n{lines}")


_ENV_RE = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(:-([^}]*))?\}")


def interpolate_env(data: Any, env: dict[str, str] | None = None,
                    path: str = "") -> tuple[Any, list[tuple[str, str]]]:
    """Replace ``${NAME}`` / ``${NAME:-fallback}`` in every string value.

    Returns the new data and the problems (key path, message) for unset variables. String
    values that come out empty are dropped from their table so the key takes its default.
    """
    env = dict(os.environ) if env is None else env
    problems: list[tuple[str, str]] = []
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for key, value in data.items():
            sub = f"{path}.{key}" if path else str(key)
            new, errs = interpolate_env(value, env, sub)
            problems += errs
            if not (isinstance(value, str) and isinstance(new, str) and new == ""
                    and _ENV_RE.search(value)):
                out[key] = new
        return out, problems
    if isinstance(data, list):
        items = []
        for i, value in enumerate(data):
            new, errs = interpolate_env(value, env, f"{path}[{i}]")
            problems += errs
            items.append(new)
        return items, problems
    if isinstance(data, str):
        def repl(m: re.Match[str]) -> str:
            name, has_default, fallback = m.group(1), m.group(2), m.group(3)
            if name in env:
                return env[name]
            if has_default is not None:
                return fallback or ""
            problems.append((path, f"environment variable {name} is not set (write "
                                   f"${{{name}:-}} to make it optional)"))
            return ""
        return _ENV_RE.sub(repl, data), problems
    return data, problems


_SECTIONS: dict[str, type[BaseModel]] = {
    "vehicle": VehicleSection, "loop": LoopSection, "engage": EngageSection,
    "failsafe": FailsafeSection, "status": StatusSection, "log": LogSection,
    "mavlink": LinkSettings, "zenoh": ZenohSettings, "estimation": EstimationConfig,
    "commands": CommandsSection, "goal": GoalSection,
    "geodetic": GeodeticSection, "yaw": YawSection, "ros2": Ros2Settings,
}
_KEYED = re.compile(r"^([a-z_][a-z_0-9]*(?:\.[a-z_][a-z_0-9]*)+): (.*)$", re.DOTALL)


def _problems(exc: ValidationError) -> list[tuple[str, str]]:
    out = []
    for err in exc.errors():
        loc = [str(p) for p in err["loc"]]
        msg = err["msg"].removeprefix("Value error, ")
        planner_error = err.get("ctx", {}).get("error")
        if loc == ["planner"] and isinstance(planner_error, PlannerConfigError):
            out += planner_error.problems  # each with its key path, planner.<section>.<key>
            continue
        keyed = _KEYED.match(msg)
        if not loc and keyed:  # a relation between sections names its own key
            out.append((keyed.group(1), keyed.group(2)))
            continue
        if len(loc) == 1 and loc[0] in _SECTIONS:
            first = re.match(r"([a-z_0-9]+)\b", msg)
            if first and first.group(1) in _SECTIONS[loc[0]].model_fields:
                loc.append(first.group(1))
        if err["type"] == "extra_forbidden":
            msg = "unknown key (not allowed here; check the spelling)"
        elif "input" in err and err["type"] not in ("missing",) and not isinstance(
                err["input"], dict | list) and repr(err["input"]) not in msg:
            msg = f"{msg}, got {err['input']!r}"
        out.append((".".join(loc) or "(top level)", msg))
    return out


def config_from_dict(data: dict[str, Any], source: str = "<config>",
                     env: dict[str, str] | None = None) -> CompanionConfig:
    """Validate a parsed config (environment interpolation first).

    Raises
    ------
    ConfigError
        Listing every problem with its key path.
    """
    data, problems = interpolate_env(data, env)
    booleans = bool_problems(CompanionConfig, data)
    problems += booleans
    try:
        cfg = CompanionConfig.model_validate(data)
    except ValidationError as exc:  # one message per key: ours for a boolean
        named = {loc for loc, _ in booleans}
        problems += [p for p in _problems(exc) if p[0] not in named]
        raise ConfigError(source, problems) from None
    if problems:
        raise ConfigError(source, problems)
    return cfg


def read_toml(path: str | Path, kind: str = "config") -> dict[str, Any]:
    """A TOML file as a dict; :class:`ConfigError` saying what the file is instead (missing,
    a directory, unreadable, UTF-16, binary, not TOML), never a traceback."""
    p = Path(path)
    fix = f"give the path of a UTF-8 TOML {kind} file"
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(str(p), [("(file)", f"no such {kind} file ({fix})")]) from None
    except IsADirectoryError:
        raise ConfigError(str(p), [("(file)", f"is a directory ({fix})")]) from None
    except OSError as exc:
        raise ConfigError(str(p), [("(file)", f"cannot read it: {exc.strerror} (check its "
                                              "permissions)")]) from None
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ConfigError(str(p), [("(file)", "is UTF-16 text; save it as UTF-8")])
    try:
        text = raw.removeprefix(b"\xef\xbb\xbf").decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(str(p), [("(file)", f"is not UTF-8 text (byte {exc.start}); {fix}")]) \
            from None
    if "\x00" in text:
        raise ConfigError(str(p), [("(file)", f"contains NUL bytes (a binary file?); {fix}")])
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(p), [("(file)", f"not valid TOML: {exc}")]) from None


def _number_kinds(annotation: Any) -> tuple[bool, bool, type[BaseModel] | None]:
    """(takes int/float, takes bool, nested model) of a field's annotation."""
    args = [annotation]
    numeric = boolean = False
    nested: type[BaseModel] | None = None
    while args:
        a = args.pop()
        origin = typing.get_origin(a)
        if origin is typing.Annotated:
            args.append(typing.get_args(a)[0])
        elif origin in (typing.Union, types.UnionType):
            args.extend(typing.get_args(a))
        elif a is bool:
            boolean = True
        elif a in (int, float):
            numeric = True
        elif isinstance(a, type) and issubclass(a, BaseModel):
            nested = a
    return numeric, boolean, nested


def bool_problems(model: type[BaseModel], data: Any, where: str = "") -> list[tuple[str, str]]:
    """``true``/``false`` where a number goes (pydantic would read ``target_sysid = true`` as
    1): every such key, with its path."""
    if not isinstance(data, dict):
        return []
    out: list[tuple[str, str]] = []
    for name, field in model.model_fields.items():
        if name not in data:
            continue
        value, loc = data[name], f"{where}.{name}" if where else name
        numeric, boolean, nested = _number_kinds(field.annotation)
        if isinstance(value, bool) and numeric and not boolean:
            out.append((loc, f"expected a number, got {str(value).lower()} (a boolean)"))
        elif nested is not None:
            items = value if isinstance(value, list) else [value]
            for i, item in enumerate(items):
                sub = f"{loc}[{i}]" if isinstance(value, list) else loc
                out += bool_problems(nested, item, sub)
    return out


def loop_period_s(cfg: CompanionConfig) -> float:
    return 1.0 / cfg.loop.rate_hz


def summary_lines(cfg: CompanionConfig) -> list[str]:
    """A short human summary (``apf-mav config check`` prints it)."""
    pc = cfg.planner_config
    signing = "signed" if cfg.mavlink.signing_configured else "unsigned"
    return [
        f"vehicle   {cfg.vehicle.name}: {cfg.vehicle.dialect} {cfg.vehicle.type}, "
        f"plans in {cfg.vehicle.ndim}-D",
        f"mavlink   {cfg.mavlink.backend} {cfg.mavlink.url} -> autopilot "
        f"{cfg.mavlink.target_sysid}/{cfg.mavlink.target_compid} ({signing})",
        f"zenoh     {_zenoh_summary(cfg.zenoh)}",
        f"planner   {pc.model}, max speed {pc.vehicle.max_speed_m_s:g} m/s, robot radius "
        f"{pc.vehicle.robot_radius_m:g} m",
        f"loop      {cfg.loop.rate_hz:g} Hz (period {1000 * loop_period_s(cfg):.1f} ms), "
        f"accel feed-forward {'on' if cfg.loop.accel_feedforward else 'off'}",
        f"engage    {cfg.engage.mode}, take-off altitude {cfg.engage.takeoff_altitude_m:g} m",
        f"failsafe  goal stale {cfg.failsafe.goal_stale_s:g} s, telemetry stale "
        f"{cfg.failsafe.telemetry_stale_s:g} s, brake {cfg.failsafe.brake_s:g} s then "
        f"{cfg.failsafe.after_brake}",
        f"log       {_log_summary(cfg)}",
        f"goal      held back beyond {cfg.goal.max_speed_m_s:g} m/s or a "
        f"{cfg.goal.max_jump_m:g} m jump; a new goal after {cfg.goal.reacquire_after_s:g} s "
        "without one",
        _commands_summary(cfg),
    ]


def _log_summary(cfg: CompanionConfig) -> str:
    lg = cfg.log
    if not lg.enabled:
        return "off"
    return (f"MCAP into {lg.resolved_dir()}, files up to {lg.max_file_mb:g} MB, at most "
            f"{lg.max_files} files and {lg.max_total_mb:g} MB, keeps {lg.min_free_mb:g} MB free")


def _commands_summary(cfg: CompanionConfig) -> str:
    auth = cfg.command_authority
    if auth.accepts:
        return f"commands  accepted from {auth.detail}"
    return f"commands  REFUSED (every one, counted): {auth.detail}"


def _zenoh_summary(z: ZenohSettings) -> str:
    parts = []
    for attr in ("mode", "connect", "listen", "multicast_scouting", "prefix",
                 "max_message_size"):
        value = getattr(z, attr, None)
        if value is not None and not (isinstance(value, float) and math.isnan(value)):
            parts.append(f"{attr}={value}")
    return ", ".join(parts)
