"""Configuration of ``apf-mav sitl``: the file ``config/sitl.toml``.

Tables (every model refuses unknown keys by name, ``extra='forbid'``):

- ``[autopilot]``: the mock autopilot (:class:`sitl.autopilot_config.AutopilotConfig`).
- ``[world]``: the world simulator: scenario, vehicle name, Zenoh session, the track
  sensor (rate, noise, dropout, latency, seed), when the scenario clock starts, where the
  results go (:class:`WorldConfig`).
- ``[monitor]``: the referee: robot radius override, vehicle-to-vehicle clearance,
  trajectory file, planner label, progress logging (:class:`MonitorConfig`).
- ``[[vehicles]]`` (optional): several vehicles in one process, each with a ``name`` and
  an ``autopilot`` table merged over ``[autopilot]`` (typically only ``links`` and
  ``system_id`` differ). Without it, one vehicle named ``world.vehicle`` flies with
  ``[autopilot]``.

A scenario file may describe several vehicles in its ``[sitl]`` table
(:class:`ScenarioSitlExtras`)::

    [[sitl.vehicles]]
    name = "uav1"
    start = [0.0, 0.0]
    goal = { motion = "constant_acceleration", position = [20.0, 0.0], velocity = [0.5, 0.0] }
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from apf_mav.io.zenoh_io import ZenohSettings
from apf_mav.scenario import MotionSpec
from sitl.autopilot_config import AutopilotConfig

VehicleName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-]+$")]
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class WorldConfig(_Strict):
    """The world simulator (``[world]``).

    Attributes
    ----------
    scenario : str
        Scenario name (``config/scenarios/<name>.toml``) or path.
    vehicle : str
        The vehicle's name in the Zenoh keys (goal on ``<prefix>/<vehicle>/goal``) when
        there is no ``[[vehicles]]`` list.
    zenoh : ZenohSettings
        The world's Zenoh session (embedded peer; connect/listen endpoints; scouting).
    track_rate_hz : float
        Sensor rate: every track is sampled this often (Hz).
    position_std_m, velocity_std_m_s : float
        Gaussian measurement noise, 1 sigma per axis (2-D: north and east only); carried
        in each message as ``position_std`` / ``velocity_std``.
    publish_velocity : bool
        Whether messages carry a (noisy) velocity besides the position.
    dropout_probability : float
        Each sample of each track is lost independently with this probability.
    latency_ms : float
        Publication delay: a message stamped with its true measurement time is published
        this much later.
    seed : int
        Seed of the sensor noise and dropouts (per-track streams).
    rate_hz : float
        The monitor's rate: truth read, clearance/collision/capture evaluated, one
        trajectory row written this often (Hz).
    duration_s : float | None
        Scenario time at which the run ends (the world stops and ``apf-mav sitl``
        exits); None = the scenario's ``duration_s``, after which the world does what
        ``after_end`` says.
    after_end : {"hold", "loop", "stop"}
        After the scenario's end (no ``duration_s`` given): keep publishing the tracks
        held at their final state with zero velocity (default; ``apf-mav sitl`` runs
        until SIGINT/SIGTERM, like PX4's SITL), loop the scenario's motions, or stop.
    start_on : {"immediate", "armed", "key"}
        When the scenario clock starts (t = 0): at once; when every vehicle's truth says
        armed and in OFFBOARD (PX4) / GUIDED (ArduPilot); or when any sample arrives on
        ``<prefix>/world/start`` (or :meth:`sitl.world.World.trigger_start` is called).
    start_delay_s : float
        Extra wait between the start condition and t = 0.
    start_timeout_s : float | None
        Give up waiting for the start condition after this long (the run then ends with
        nothing captured); None = wait until stopped.
    publish_before_start : bool
        Before t = 0, publish the tracks held at their t = 0 position with zero velocity
        (so a companion sees its goal and can engage).
    plane_z_ned_m : float
        z (down, m) given to the tracks of a 2-D scenario; a multicopter flying at 5 m
        above home would use -5.
    status_rate_hz : float
        Rate of the world status on ``<prefix>/world/status`` (0 = off).
    out_dir : str | None
        Where ``summary.json`` and ``trajectory.csv`` go; None = write nothing.
    frame : {"local_ned", "global"}
        Publish the tracks in local NED (track message v1) or as WGS84 global tracks
        (v2) around the autopilot's home (``[autopilot.home]``, which is the mock's local
        origin), so a companion must place them with the origin it hears.
    altitude_ref : {"amsl", "relative_home"}
        The altitude reference of global tracks.
    """

    scenario: Annotated[str, Field(min_length=1)] = "yin2009_fig12"
    vehicle: VehicleName = "uav1"
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)
    track_rate_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 20.0
    position_std_m: Annotated[float, Field(ge=0.0, le=100.0)] = 0.05
    velocity_std_m_s: Annotated[float, Field(ge=0.0, le=100.0)] = 0.05
    publish_velocity: bool = True
    dropout_probability: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.0
    latency_ms: Annotated[float, Field(ge=0.0, le=10_000.0)] = 0.0
    seed: int = 0
    rate_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 50.0
    duration_s: Annotated[float, Field(gt=0.0, le=86_400.0)] | None = None
    after_end: Literal["hold", "loop", "stop"] = "hold"
    start_on: Literal["immediate", "armed", "key"] = "immediate"
    start_delay_s: Annotated[float, Field(ge=0.0, le=3600.0)] = 0.0
    start_timeout_s: Annotated[float, Field(gt=0.0)] | None = None
    publish_before_start: bool = True
    plane_z_ned_m: Annotated[float, Field(allow_inf_nan=False)] = 0.0
    status_rate_hz: Annotated[float, Field(ge=0.0, le=100.0)] = 1.0
    out_dir: str | None = None
    frame: Literal["local_ned", "global"] = "local_ned"
    altitude_ref: Literal["amsl", "relative_home"] = "amsl"


class MonitorConfig(_Strict):
    """The referee (``[monitor]``).

    Attributes
    ----------
    robot_radius_m : float | None
        Robot radius for clearance; None = the scenario's ``robot.radius_m`` (or the
        vehicle's own ``radius_m`` in ``[[sitl.vehicles]]``).
    vehicle_clearance : bool
        Count other vehicles as obstacles (their discs/spheres) in clearance and collisions.
    trajectory : bool
        Write the truth trajectory CSV (one row per monitor step).
    planner : str | None
        The ``planner`` field of ``summary.json``; None = the scenario's planner name,
        or ``"external"`` if the scenario names none.
    log_interval_s : float
        Progress log period of ``apf-mav sitl`` (s).
    """

    robot_radius_m: NonNeg | None = None
    vehicle_clearance: bool = True
    trajectory: bool = True
    planner: str | None = None
    log_interval_s: Annotated[float, Field(gt=0.0)] = 2.0


class VehicleEntry(_Strict):
    """One vehicle of a multi-vehicle run (``[[vehicles]]``)."""

    name: VehicleName
    autopilot: dict[str, Any] = Field(default_factory=dict)


class SitlConfig(_Strict):
    """The whole ``sitl.toml``."""

    autopilot: AutopilotConfig = Field(default_factory=AutopilotConfig)
    world: WorldConfig = Field(default_factory=WorldConfig)
    monitor: MonitorConfig = Field(default_factory=MonitorConfig)
    vehicles: list[VehicleEntry] = Field(default_factory=list)

    @model_validator(mode="after")
    def _check_vehicles(self) -> SitlConfig:
        names = [v.name for v in self.vehicles]
        if len(set(names)) != len(names):
            raise ValueError(f"vehicles: names must be unique, got {names}")
        self.vehicle_autopilots()  # validates each merged autopilot table
        return self

    def vehicle_autopilots(self) -> list[tuple[str, AutopilotConfig]]:
        """(name, autopilot config) per vehicle: ``[[vehicles]]`` entries merged over
        ``[autopilot]``, or the single ``world.vehicle`` with ``[autopilot]``."""
        if not self.vehicles:
            return [(self.world.vehicle, self.autopilot)]
        base = self.autopilot.model_dump()
        out = []
        for i, entry in enumerate(self.vehicles):
            merged = _deep_merge(base, entry.autopilot)
            try:
                cfg = AutopilotConfig.model_validate(merged)
            except ValidationError as exc:
                raise ValueError(f"vehicles[{i}] ({entry.name}).autopilot: "
                                 f"{_explain(exc)}") from None
            out.append((entry.name, cfg))
        return out


class ScenarioVehicle(_Strict):
    """One vehicle of a multi-vehicle scenario (``[[sitl.vehicles]]`` in a scenario)."""

    name: VehicleName
    start: list[float]
    goal: MotionSpec | None = None
    radius_m: NonNeg | None = None


class ScenarioSitlExtras(_Strict):
    """The ``[sitl]`` table of a scenario file."""

    vehicles: list[ScenarioVehicle] = Field(default_factory=list)


class SitlConfigError(ValueError):
    """A sitl config that cannot be used; the message names the file, key and reason."""


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _explain(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        parts.append(f"{loc}: {err['msg']}")
    return "; ".join(parts)


def load_sitl_config(path: str | Path) -> SitlConfig:
    """Read and validate a sitl TOML file.

    Raises
    ------
    SitlConfigError
        The file is missing, not TOML, or a key is unknown or out of range (each
        problem on its own line with its dotted path).
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SitlConfigError(f"{p}: no such config file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SitlConfigError(f"{p}: not valid TOML: {exc}") from None
    try:
        return SitlConfig.model_validate(data)
    except ValidationError as exc:
        lines = "\n".join(f"  {part}" for part in _explain(exc).split("; "))
        raise SitlConfigError(f"{p}: invalid sitl config:\n{lines}") from None
